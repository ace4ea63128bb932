//! Reading a row of this dialect back into values (the columns' forms are
//! `store::rows`).

use cograph_core::graph::{Edge, NodeId};
use cograph_core::merge::{Alignment, AlignmentDecision, AlignmentKind, Transform};
use sqlx::Row;

use super::DbRow;
use crate::store::StoreError;
use crate::store::rows::{StoredDecision, StoredNode, robot_name, stored_feature};

fn id(row: &DbRow, col: &str) -> Result<NodeId, StoreError> {
    let v: i64 = row.try_get(col)?;
    NodeId::try_from(v).map_err(|_| StoreError::Corrupt(format!("{col} {v}")))
}

/// A `node_versions` row.
pub(super) fn stored_node(row: &DbRow) -> Result<StoredNode, StoreError> {
    let f = |c: &str| row.try_get::<f64, _>(c).map(|x| x as f32);
    let blob: Vec<u8> = row.try_get("feature")?;
    let code: Option<Vec<u8>> = row.try_get("code")?;
    let code: Option<Vec<i8>> = code.map(|c| c.into_iter().map(|b| b as i8).collect());
    Ok(StoredNode {
        id: id(row, "node")?,
        position: [f("x")?, f("y")?, f("z")?],
        size: [f("sx")?, f("sy")?, f("sz")?],
        label: row.try_get("label")?,
        feature: stored_feature(code.as_deref(), blob, row.try_get("raw_scale")?)?,
        code,
    })
}

/// An `edge_versions` row's edge.
pub(super) fn edge(row: &DbRow) -> Result<Edge, StoreError> {
    Edge::new(id(row, "a")?, id(row, "b")?).map_err(|_| StoreError::Corrupt("edge".into()))
}

/// A row of `decision_columns!()` from `alignments`.
pub(super) fn decision(row: &DbRow) -> Result<StoredDecision, StoreError> {
    let f = |c: &str| row.try_get::<f64, _>(c).map(|x| x as f32);
    let count = |c: &str| row.try_get::<i64, _>(c).map(|x| x.max(0) as usize);
    let kind: String = row.try_get("kind")?;
    let kind = AlignmentKind::parse(&kind)
        .ok_or_else(|| StoreError::Corrupt(format!("alignment kind {kind:?}")))?;
    let via = row
        .try_get::<Option<String>, _>("via")?
        .map(robot_name)
        .transpose()?;
    Ok(StoredDecision {
        ingest_order: row.try_get("ingest_order")?,
        decision: AlignmentDecision {
            robot: robot_name(row.try_get("robot")?)?,
            robot_version: row.try_get::<i64, _>("robot_version")?.max(0) as u64,
            alignment: Alignment {
                transform: Transform {
                    yaw: f("yaw")?,
                    translation: [f("tx")?, f("ty")?, f("tz")?],
                },
                matched_pairs: count("matched_pairs")?,
                inliers: count("inliers")?,
                runner_up: count("runner_up")?,
                conflicts: count("conflicts")?,
            },
            kind,
            via,
        },
        decided_at: row.try_get("decided_at")?,
    })
}

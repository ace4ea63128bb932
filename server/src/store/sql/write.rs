//! Storing a batch of deltas (`write_batch`): each delta's row, the node
//! and edge rows it starts and ends, its decisions, and with it its timeline
//! rows and the steps of saved maps due, all in one transaction.

use std::collections::HashSet;

use cograph_core::graph::NodeId;
use sqlx::{QueryBuilder, Row};

use super::{Backend, Db, dialect, snapshot, timeline};
use crate::store::{DeltaWrite, SaveAfter, SaveStep, StoreError, now};

impl Backend {
    /// Stores `writes` in one transaction, in order, then the steps of
    /// saved maps in `saves`: all or none. One commit (and, with
    /// `Durability::Full`, one fsync) for the whole batch; each delta's
    /// ingest order.
    pub async fn write_batch(
        &self,
        writes: &[DeltaWrite<'_>],
        saves: &[SaveStep<'_>],
    ) -> Result<Vec<i64>, StoreError> {
        let at = now();
        let mut tx = self.pool.begin().await?;
        // First: a writer that lost its lease stores nothing.
        self.fence(&mut tx).await?;
        let mut stored = Vec::with_capacity(writes.len());
        // Each statement is a round trip (to SQLite's thread, or to
        // PostgreSQL): the node versions the deltas end, the versions they
        // open and their changes go for a whole round of deltas at once.
        for round in rounds(writes) {
            let mut orders = Vec::with_capacity(round.len());
            for w in round {
                orders.push(open_delta(&mut tx, w, &at).await?);
            }
            close_nodes(&mut tx, round).await?;
            insert_nodes(&mut tx, round).await?;
            insert_edges(&mut tx, round).await?;
            let changes: Vec<(i64, &[u8])> = round
                .iter()
                .zip(&orders)
                .filter_map(|(w, &order)| w.map_change.map(|c| (order, c)))
                .collect();
            timeline::insert_changes(&mut tx, &changes).await?;
            for (w, &order) in round.iter().zip(&orders) {
                insert_decisions(&mut tx, w, order, &at).await?;
                if let Some(view) = w.map_view {
                    timeline::insert_view(&mut tx, order, view).await?;
                }
            }
            stored.extend(orders);
        }
        for s in saves {
            let order = match s.after {
                SaveAfter::Stored(order) => order,
                SaveAfter::InBatch(i) => *stored.get(i).ok_or_else(|| {
                    StoreError::Corrupt(format!(
                        "a save after delta {i} of a batch of {}",
                        writes.len()
                    ))
                })?,
            };
            snapshot::step(&mut tx, order, s).await?;
        }
        if let Some(notify) = dialect::NOTIFY {
            sqlx::query(notify).execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(stored)
    }

    /// Stores `s` (a step of a save after a stored delta) in a transaction
    /// of its own.
    pub async fn write_save_step(&self, s: &SaveStep<'_>) -> Result<(), StoreError> {
        let SaveAfter::Stored(order) = s.after else {
            return Err(StoreError::Corrupt(
                "a save step after no stored delta".into(),
            ));
        };
        let mut tx = self.pool.begin().await?;
        self.fence(&mut tx).await?;
        snapshot::step(&mut tx, order, s).await?;
        tx.commit().await?;
        Ok(())
    }
}

// The batch cut into runs of consecutive deltas in which no robot comes
// twice: in a round, every delta's old versions are closed before any new
// one is opened, which is right only when no delta closes a version that
// another delta of the round opens (the same robot's).
fn rounds<'a, 'w>(writes: &'a [DeltaWrite<'w>]) -> Vec<&'a [DeltaWrite<'w>]> {
    let mut out = Vec::new();
    let mut start = 0;
    let mut seen = HashSet::new();
    for (i, w) in writes.iter().enumerate() {
        if !seen.insert(w.delta.robot.as_str()) {
            out.push(&writes[start..i]);
            start = i;
            seen.clear();
            seen.insert(w.delta.robot.as_str());
        }
    }
    if start < writes.len() {
        out.push(&writes[start..]);
    }
    out
}

// A delta's row (and its robot's, with its first delta), and the edge
// versions it ends; its ingest order.
async fn open_delta(
    tx: &mut sqlx::Transaction<'_, Db>,
    w: &DeltaWrite<'_>,
    at: &str,
) -> Result<i64, StoreError> {
    let d = w.delta;
    let robot = d.robot.as_str();
    let v = d.seq as i64;
    // A robot's row is made with its first delta (seq 1: the writer takes a
    // robot's deltas in order from 1, and no row is ever deleted), so a later
    // delta spends no statement on it.
    if d.seq <= 1 {
        sqlx::query("INSERT INTO robots (name, created_at) VALUES ($1, $2) ON CONFLICT DO NOTHING")
            .bind(robot)
            .bind(at)
            .execute(&mut **tx)
            .await?;
    }
    let order: i64 = sqlx::query(
        "INSERT INTO deltas (robot, seq, content_hash, codec, heading, explored, bytes, receipt, received_at, tier_counts)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10) RETURNING ingest_order",
    )
    .bind(robot)
    .bind(v)
    .bind(&w.content_hash[..])
    .bind(d.codec.as_ref().map(|c| c.id.as_str()))
    .bind(d.heading.map(f64::from))
    .bind(crate::store::rows::pack_cells(&d.explored))
    .bind(w.bytes as i64)
    .bind(&w.receipt)
    .bind(at)
    .bind(crate::store::rows::tier_counts_json(w.tier_counts))
    .fetch_one(&mut **tx)
    .await?
    .try_get(0)?;
    for chunk in crate::store::statement_chunks(w.closed_edges) {
        let mut q = QueryBuilder::<Db>::new("UPDATE edge_versions SET to_version = ");
        q.push_bind(v)
            .push(" WHERE robot = ")
            .push_bind(robot)
            .push(" AND to_version IS NULL AND (a, b) IN (VALUES ");
        let mut pairs = q.separated(", ");
        for e in chunk {
            pairs
                .push("(")
                .push_bind_unseparated(e.low() as i64)
                .push_unseparated(", ")
                .push_bind_unseparated(e.high() as i64)
                .push_unseparated(")");
        }
        q.push(")");
        q.build().execute(&mut **tx).await?;
    }
    Ok(order)
}

// Ends the node versions the round's deltas remove or update (all a delta
// sends but its unchanged nodes), a few statements for all: each row of
// `t` names a robot's open version by its node, and the version that ends
// it. The open versions' index finds each (the plan SQLite gives: a search
// of `node_versions_open` per row of `t`).
async fn close_nodes(
    tx: &mut sqlx::Transaction<'_, Db>,
    round: &[DeltaWrite<'_>],
) -> Result<(), StoreError> {
    let ends: Vec<(&str, i64, i64)> = round
        .iter()
        .flat_map(|w| {
            let d = w.delta;
            let (robot, v) = (d.robot.as_str(), d.seq as i64);
            d.removed_nodes
                .iter()
                .chain(d.nodes.iter().map(|n| &n.id).filter(move |id| !kept(w, id)))
                .map(move |&id| (robot, id as i64, v))
        })
        .collect();
    for chunk in crate::store::statement_chunks(&ends) {
        let mut q = QueryBuilder::<Db>::new("WITH t (robot, node, v) AS (");
        q.push_values(chunk, |mut b, (robot, node, v)| {
            b.push_bind(*robot).push_bind(*node).push_bind(*v);
        });
        q.push(
            ") UPDATE node_versions SET to_version = t.v FROM t
             WHERE node_versions.robot = t.robot AND node_versions.node = t.node
             AND node_versions.to_version IS NULL",
        );
        q.build().execute(&mut **tx).await?;
    }
    Ok(())
}

// A node the delta sent exactly as its graph held it: its version goes on.
fn kept(w: &DeltaWrite<'_>, id: &NodeId) -> bool {
    w.unchanged.binary_search(id).is_ok()
}

// A node version's columns, as a row of the insert.
struct NodeRow<'a> {
    robot: &'a str,
    version: i64,
    node: &'a cograph_core::graph::Node,
    code: Option<Vec<u8>>,
    feature: Vec<u8>,
    raw_scale: Option<f64>,
}

// The node versions the round's deltas open, a few statements for all.
async fn insert_nodes(
    tx: &mut sqlx::Transaction<'_, Db>,
    round: &[DeltaWrite<'_>],
) -> Result<(), StoreError> {
    let mut rows = Vec::new();
    for w in round {
        let d = w.delta;
        for (n, code) in d.nodes.iter().zip(w.codes).filter(|(n, _)| !kept(w, &n.id)) {
            if n.feature.code().is_some() {
                return Err(StoreError::Corrupt(format!(
                    "node {} reached the store coded",
                    n.id
                )));
            }
            let code = code
                .as_ref()
                .map(|c| c.iter().map(|&b| b as u8).collect::<Vec<u8>>());
            // A coded node's feature is its code decoded: the code alone is
            // kept (3 bytes, not 1.5 KB), and decoded again on replay.
            let (feature, raw_scale) = match &code {
                Some(_) => (Vec::new(), None),
                None => crate::store::rows::feature_blob(&n.feature).unwrap_or_default(),
            };
            rows.push(NodeRow {
                robot: d.robot.as_str(),
                version: d.seq as i64,
                node: n,
                code,
                feature,
                raw_scale,
            });
        }
    }
    for chunk in crate::store::statement_chunks(&rows) {
        let mut q = QueryBuilder::<Db>::new(
            "INSERT INTO node_versions (robot, node, from_version, x, y, z, sx, sy, sz, label, code, feature, raw_scale) ",
        );
        q.push_values(chunk, |mut b, r| {
            let n = r.node;
            b.push_bind(r.robot)
                .push_bind(n.id as i64)
                .push_bind(r.version)
                .push_bind(n.position[0] as f64)
                .push_bind(n.position[1] as f64)
                .push_bind(n.position[2] as f64)
                .push_bind(n.size[0] as f64)
                .push_bind(n.size[1] as f64)
                .push_bind(n.size[2] as f64)
                .push_bind(n.label.as_str())
                .push_bind(r.code.as_deref())
                .push_bind(r.feature.as_slice())
                .push_bind(r.raw_scale);
        });
        q.build().execute(&mut **tx).await?;
    }
    Ok(())
}

// The edge versions the round's deltas open, a statement for all.
async fn insert_edges(
    tx: &mut sqlx::Transaction<'_, Db>,
    round: &[DeltaWrite<'_>],
) -> Result<(), StoreError> {
    let rows: Vec<(&str, i64, &cograph_core::graph::Edge)> = round
        .iter()
        .flat_map(|w| {
            let (robot, v) = (w.delta.robot.as_str(), w.delta.seq as i64);
            w.opened_edges.iter().map(move |e| (robot, v, e))
        })
        .collect();
    for chunk in crate::store::statement_chunks(&rows) {
        let mut q =
            QueryBuilder::<Db>::new("INSERT INTO edge_versions (robot, a, b, from_version) ");
        q.push_values(chunk, |mut b, (robot, v, e)| {
            b.push_bind(*robot)
                .push_bind(e.low() as i64)
                .push_bind(e.high() as i64)
                .push_bind(*v);
        });
        q.build().execute(&mut **tx).await?;
    }
    Ok(())
}

// The alignment decisions a delta's merge made.
async fn insert_decisions(
    tx: &mut sqlx::Transaction<'_, Db>,
    w: &DeltaWrite<'_>,
    order: i64,
    at: &str,
) -> Result<(), StoreError> {
    for dec in w.decisions {
        let t = dec.alignment.transform;
        sqlx::query(
            "INSERT INTO alignments (ingest_order, robot, robot_version, yaw, tx, ty, tz, matched_pairs, inliers, runner_up, conflicts, kind, via, decided_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
        )
        .bind(order)
        .bind(dec.robot.as_str())
        .bind(dec.robot_version as i64)
        .bind(t.yaw as f64)
        .bind(t.translation[0] as f64)
        .bind(t.translation[1] as f64)
        .bind(t.translation[2] as f64)
        .bind(dec.alignment.matched_pairs as i64)
        .bind(dec.alignment.inliers as i64)
        .bind(dec.alignment.runner_up as i64)
        .bind(dec.alignment.conflicts as i64)
        .bind(dec.kind.as_str())
        .bind(dec.via.as_ref().map(|v| v.as_str()))
        .bind(at)
        .execute(&mut **tx)
        .await?;
    }
    Ok(())
}

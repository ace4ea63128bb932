//! [`ChunkBuilder`]: a chunk of stored deltas put back together from their
//! rows (the deltas, the node and edge versions they started and ended, the
//! decisions taken while they were applied), for [`super::Store::load_chunk`].

use std::collections::{BTreeMap, HashSet};

use cograph_core::graph::{Feature, GraphDelta, Node, NodeId, RobotName};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

use super::{StoreError, StoredDelta, rows};

/// The deltas of one chunk, filled in row by row.
#[derive(Default)]
pub(super) struct ChunkBuilder {
    out: Vec<StoredDelta>,
    // (robot, version) → index into `out`.
    at: BTreeMap<(String, i64), usize>,
    // ingest order → index into `out`.
    by_order: BTreeMap<i64, usize>,
    // Per (robot, version), the nodes whose row ends there.
    ended: BTreeMap<(String, i64), Vec<NodeId>>,
}

impl ChunkBuilder {
    /// A `deltas` row.
    pub fn delta(&mut self, row: &SqliteRow) -> Result<(), StoreError> {
        let robot: String = row.try_get("robot")?;
        let seq: i64 = row.try_get("seq")?;
        let name = RobotName::new(robot.clone())
            .map_err(|_| StoreError::Corrupt(format!("robot name {robot:?}")))?;
        let mut delta = GraphDelta::new(name, seq as u64);
        delta.heading = row.try_get::<Option<f64>, _>("heading")?.map(|h| h as f32);
        delta.explored = rows::unpack_cells(row.try_get("explored")?)?;
        self.at.insert((robot, seq), self.out.len());
        self.by_order
            .insert(row.try_get("ingest_order")?, self.out.len());
        self.out.push(StoredDelta {
            delta,
            bytes: row.try_get::<i64, _>("bytes")? as u64,
            codec: row.try_get("codec")?,
            decisions: Vec::new(),
            received_at: {
                let t: String = row.try_get("received_at")?;
                humantime::parse_rfc3339_weak(&t)
                    .map_err(|_| StoreError::Corrupt(format!("received_at {t:?}")))?
            },
        });
        Ok(())
    }

    // The delta that (robot, version) names.
    fn of(&mut self, robot: String, version: i64) -> Result<&mut GraphDelta, StoreError> {
        let &i = self
            .at
            .get(&(robot, version))
            .ok_or_else(|| StoreError::Corrupt("a version row of an unknown delta".into()))?;
        Ok(&mut self.out[i].delta)
    }

    /// A node row that one of the chunk's deltas started.
    pub fn node(&mut self, row: &SqliteRow) -> Result<(), StoreError> {
        let n = rows::stored_node(row)?;
        let delta = self.of(row.try_get("robot")?, row.try_get("from_version")?)?;
        let feature = match n.code {
            Some(code) if n.feature.is_empty() => Feature::Code(code),
            _ => Feature::Dense(n.feature),
        };
        delta.nodes.push(Node {
            id: n.id,
            position: n.position,
            size: n.size,
            label: n.label,
            feature,
        });
        Ok(())
    }

    /// A node row that one of the chunk's deltas ended.
    pub fn ended_node(&mut self, row: &SqliteRow) -> Result<(), StoreError> {
        let node: i64 = row.try_get("node")?;
        let id =
            NodeId::try_from(node).map_err(|_| StoreError::Corrupt(format!("node id {node}")))?;
        self.ended
            .entry((row.try_get("robot")?, row.try_get("to_version")?))
            .or_default()
            .push(id);
        Ok(())
    }

    /// The edge rows the chunk's deltas started (`added`) and ended (`removed`).
    pub fn edges(&mut self, added: &[SqliteRow], removed: &[SqliteRow]) -> Result<(), StoreError> {
        for row in added {
            let e = rows::edge(row)?;
            self.of(row.try_get("robot")?, row.try_get("from_version")?)?
                .added_edges
                .push(e);
        }
        for row in removed {
            let e = rows::edge(row)?;
            self.of(row.try_get("robot")?, row.try_get("to_version")?)?
                .removed_edges
                .push(e);
        }
        Ok(())
    }

    /// An `alignments` row.
    pub fn decision(&mut self, row: &SqliteRow) -> Result<(), StoreError> {
        let order: i64 = row.try_get("ingest_order")?;
        let &i = self
            .by_order
            .get(&order)
            .ok_or_else(|| StoreError::Corrupt("alignment of an unknown delta".into()))?;
        self.out[i].decisions.push(rows::decision(row)?.decision);
        Ok(())
    }

    /// The deltas; a node whose row ended at a version and did not start
    /// again there was removed by that delta.
    pub fn finish(mut self) -> Vec<StoredDelta> {
        for (key, ids) in std::mem::take(&mut self.ended) {
            let Some(&i) = self.at.get(&key) else {
                continue;
            };
            let d = &mut self.out[i].delta;
            let restarted: HashSet<NodeId> = d.nodes.iter().map(|n| n.id).collect();
            d.removed_nodes
                .extend(ids.into_iter().filter(|id| !restarted.contains(id)));
        }
        self.out
    }
}

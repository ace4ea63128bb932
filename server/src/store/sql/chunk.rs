//! [`History`]: the stored deltas read back in order a chunk at a time, each
//! chunk put back together from its rows by a [`ChunkBuilder`] (the deltas,
//! the node and edge versions they started and ended, the decisions taken
//! while they were applied).

use std::collections::{BTreeMap, HashSet};

use cograph_core::graph::{GraphDelta, Node, NodeId, RobotName};
use sqlx::{Connection, Row};

use super::{Conn, DbRow, dialect, rows};
use crate::store::{StoreError, StoredDelta, time_bound};

/// The deltas of one chunk, filled in row by row.
#[derive(Default)]
struct ChunkBuilder {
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
    pub fn delta(&mut self, row: &DbRow) -> Result<(), StoreError> {
        let robot: String = row.try_get("robot")?;
        let seq: i64 = row.try_get("seq")?;
        let name = RobotName::new(robot.clone())
            .map_err(|_| StoreError::Corrupt(format!("robot name {robot:?}")))?;
        let mut delta = GraphDelta::new(name, seq as u64);
        delta.heading = row.try_get::<Option<f64>, _>("heading")?.map(|h| h as f32);
        delta.explored = crate::store::rows::unpack_cells(row.try_get("explored")?)?;
        self.at.insert((robot, seq), self.out.len());
        self.by_order
            .insert(row.try_get("ingest_order")?, self.out.len());
        self.out.push(StoredDelta {
            order: row.try_get("ingest_order")?,
            delta,
            bytes: row.try_get::<i64, _>("bytes")? as u64,
            codec: row.try_get("codec")?,
            decisions: Vec::new(),
            received_at: {
                let t: String = row.try_get("received_at")?;
                humantime::parse_rfc3339_weak(&t)
                    .map_err(|_| StoreError::Corrupt(format!("received_at {t:?}")))?
            },
            content_hash: row
                .try_get::<Vec<u8>, _>("content_hash")?
                .try_into()
                .map_err(|_| StoreError::Corrupt("content hash".into()))?,
            tier_counts: crate::store::rows::tier_counts_from_json(row.try_get("tier_counts")?)?,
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
    pub fn node(&mut self, row: &DbRow) -> Result<(), StoreError> {
        let n = rows::stored_node(row)?;
        let delta = self.of(row.try_get("robot")?, row.try_get("from_version")?)?;
        let feature = n.feature;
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
    pub fn ended_node(&mut self, row: &DbRow) -> Result<(), StoreError> {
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
    pub fn edges(&mut self, added: &[DbRow], removed: &[DbRow]) -> Result<(), StoreError> {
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
    pub fn decision(&mut self, row: &DbRow) -> Result<(), StoreError> {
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

/// The latest `received_at` of the deltas up to `order`: what a row of
/// `table` (`snapshots` or `map_views`: rows keyed by the delta they follow,
/// each with its `received_by`) made at `order` holds, so it serves a look
/// back to any time from then on. It goes on from the row before (from the
/// first delta when there is none), so the clock going back cannot lower it.
pub(super) async fn received_by(
    conn: &mut Conn,
    table: &'static str,
    order: i64,
) -> Result<String, StoreError> {
    let before = sqlx::query(sqlx::AssertSqlSafe(format!(
        "SELECT ingest_order, received_by FROM {table}
         WHERE ingest_order < $1 ORDER BY ingest_order DESC LIMIT 1"
    )))
    .bind(order)
    .fetch_optional(&mut *conn)
    .await?;
    let (after, by) = match before {
        Some(r) => (
            r.try_get::<i64, _>("ingest_order")?,
            r.try_get::<String, _>("received_by")?,
        ),
        None => (0, String::new()),
    };
    let latest: Option<String> = sqlx::query_scalar(
        "SELECT MAX(received_at) FROM deltas WHERE ingest_order > $1 AND ingest_order <= $2",
    )
    .bind(after)
    .bind(order)
    .fetch_one(&mut *conn)
    .await?;
    Ok(by.max(latest.unwrap_or_default()))
}

/// The stored history, read in order a chunk at a time on a connection of
/// its own ([`crate::store::Store::history`]).
pub struct History {
    conn: Conn,
    // Ingest order of the last delta read (where it starts after, before the
    // first chunk).
    after: i64,
    limit: usize,
    // The time bound in the stored form ("~" sorts after every time).
    until: String,
    // A delta received after the bound was met: the history ends before it.
    ended: bool,
}

// The rows of a query built by `next_chunk` from its constant table and
// column names, for the ingest orders `range` (every delta in it within
// the history).
async fn fetch(conn: &mut Conn, range: (i64, i64), sql: String) -> Result<Vec<DbRow>, sqlx::Error> {
    sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(range.0)
        .bind(range.1)
        .fetch_all(conn)
        .await
}

impl History {
    pub(in crate::store) fn new(
        conn: Conn,
        limit: usize,
        until: Option<std::time::SystemTime>,
        after: i64,
    ) -> Self {
        Self {
            conn,
            after,
            limit: limit.max(1),
            until: time_bound(until),
            ended: false,
        }
    }

    /// The next (at most `limit`) deltas; None when there are no more. The
    /// history up to a time is the deltas stored before the first one
    /// received after it: with a clock that went back, a later delta
    /// stamped earlier is not taken out of its order (its robot's deltas
    /// before it would be missing).
    pub async fn next_chunk(&mut self) -> Result<Option<Vec<StoredDelta>>, StoreError> {
        if self.ended {
            return Ok(None);
        }
        let (after, limit, until) = (self.after, self.limit, self.until.as_str());
        let mut deltas = sqlx::query(
            "SELECT ingest_order, robot, seq, codec, heading, explored, bytes, received_at, content_hash, tier_counts FROM deltas
             WHERE ingest_order > $1 ORDER BY ingest_order LIMIT $2",
        )
        .bind(after)
        .bind(limit as i64)
        .fetch_all(&mut self.conn)
        .await?;
        let mut within = Vec::with_capacity(deltas.len());
        for row in &deltas {
            within.push(row.try_get::<String, _>("received_at")?.as_str() <= until);
        }
        if let Some(cut) = within.iter().position(|w| !w) {
            deltas.truncate(cut);
            self.ended = true;
        }
        let (Some(first), Some(last)) = (deltas.first(), deltas.last()) else {
            return Ok(None);
        };
        let range = (
            first.try_get::<i64, _>("ingest_order")?,
            last.try_get::<i64, _>("ingest_order")?,
        );
        self.after = range.1;
        let mut chunk = ChunkBuilder::default();
        for row in &deltas {
            chunk.delta(row)?;
        }
        // The rows that the chunk's deltas started, and those they ended,
        // each found through the index on that version (named: without
        // statistics the planner took a primary key's robot prefix and read
        // all of a robot's rows for every delta). Node rows started at a
        // version are found by their primary key, which leads with
        // (robot, from_version).
        let joined = |rows: &str, on: &str, cols: &str| {
            let index = match (rows, on) {
                ("node_versions", "from_version") => String::new(),
                (_, "from_version") => dialect::indexed_by(&format!("{rows}_by_version")),
                _ => dialect::indexed_by(&format!("{rows}_by_end")),
            };
            format!(
                "SELECT {cols} FROM deltas d JOIN {rows} v{index}
                 ON v.robot = d.robot AND v.{on} = d.seq
                 WHERE d.ingest_order BETWEEN $1 AND $2"
            )
        };
        const NODE: &str = "v.robot, v.node, v.from_version, v.to_version, v.x, v.y, v.z, v.sx, v.sy, v.sz, v.label, v.code, v.feature, v.raw_scale";
        let started = fetch(
            &mut self.conn,
            range,
            joined("node_versions", "from_version", NODE)
                + " ORDER BY v.robot, v.from_version, v.node",
        )
        .await?;
        for row in &started {
            chunk.node(row)?;
        }
        let ended = fetch(
            &mut self.conn,
            range,
            joined(
                "node_versions",
                "to_version",
                "v.robot, v.node, v.to_version",
            ) + " ORDER BY v.robot, v.from_version, v.node",
        )
        .await?;
        for row in &ended {
            chunk.ended_node(row)?;
        }
        const EDGE: &str = "v.robot, v.a, v.b, v.from_version, v.to_version";
        let added = fetch(
            &mut self.conn,
            range,
            joined("edge_versions", "from_version", EDGE)
                + " ORDER BY v.robot, v.from_version, v.a, v.b",
        )
        .await?;
        let removed = fetch(
            &mut self.conn,
            range,
            joined("edge_versions", "to_version", EDGE)
                + " ORDER BY v.robot, v.from_version, v.a, v.b",
        )
        .await?;
        chunk.edges(&added, &removed)?;
        let decisions = sqlx::query(concat!(
            "SELECT ",
            decision_columns!(),
            " FROM alignments WHERE ingest_order BETWEEN $1 AND $2 ORDER BY id"
        ))
        .bind(range.0)
        .bind(range.1)
        .fetch_all(&mut self.conn)
        .await?;
        for row in &decisions {
            chunk.decision(row)?;
        }
        Ok(Some(chunk.finish()))
    }

    /// Closes its connection.
    pub async fn close(self) -> Result<(), StoreError> {
        self.conn.close().await?;
        Ok(())
    }
}

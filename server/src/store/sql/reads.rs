//! Reading what is stored back: a retry's receipt, the map's history, a
//! robot's decisions and its graph at a version.

use cograph_core::graph::RobotName;
use sqlx::Row;

use super::{Backend, rows};
use crate::store::{StoreError, StoredDecision, StoredGraph};

impl Backend {
    /// The latest stored version (seq) of `robot`; 0 when none is stored.
    pub async fn latest_version(&self, robot: &RobotName) -> Result<u64, StoreError> {
        let v: Option<i64> = sqlx::query_scalar("SELECT max(seq) FROM deltas WHERE robot = $1")
            .bind(robot.as_str())
            .fetch_one(&self.pool)
            .await?;
        Ok(v.unwrap_or(0).max(0) as u64)
    }

    /// The stored hash and answer of `robot`'s delta `seq`.
    pub async fn receipt(
        &self,
        robot: &RobotName,
        seq: u64,
    ) -> Result<Option<([u8; 32], String)>, StoreError> {
        let row =
            sqlx::query("SELECT content_hash, receipt FROM deltas WHERE robot = $1 AND seq = $2")
                .bind(robot.as_str())
                .bind(seq as i64)
                .fetch_optional(&self.pool)
                .await?;
        let Some(row) = row else { return Ok(None) };
        let hash: Vec<u8> = row.try_get("content_hash")?;
        let hash: [u8; 32] = hash
            .try_into()
            .map_err(|_| StoreError::Corrupt("content hash".into()))?;
        Ok(Some((hash, row.try_get("receipt")?)))
    }

    /// Every stored delta as (robot, seq, received_at), in the order
    /// stored: the global map's recorded changes.
    pub async fn map_history(&self) -> Result<Vec<(String, u64, String)>, StoreError> {
        let rows = sqlx::query("SELECT robot, seq, received_at FROM deltas ORDER BY ingest_order")
            .fetch_all(&self.pool)
            .await?;
        rows.iter()
            .map(|r| {
                Ok((
                    r.try_get("robot")?,
                    r.try_get::<i64, _>("seq")? as u64,
                    r.try_get("received_at")?,
                ))
            })
            .collect()
    }

    /// Every alignment decision about `robot`, oldest first.
    pub async fn alignment_history(
        &self,
        robot: &RobotName,
    ) -> Result<Vec<StoredDecision>, StoreError> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            decision_columns!(),
            " FROM alignments WHERE robot = $1 ORDER BY id"
        ))
        .bind(robot.as_str())
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(rows::decision).collect()
    }

    /// `robot`'s graph as it was at `version`.
    pub async fn graph_at(
        &self,
        robot: &RobotName,
        version: u64,
    ) -> Result<StoredGraph, StoreError> {
        let v = version as i64;
        let nodes = sqlx::query(
            "SELECT robot, node, from_version, to_version, x, y, z, sx, sy, sz, label, code, feature, raw_scale FROM node_versions
             WHERE robot = $1 AND from_version <= $2 AND (to_version IS NULL OR to_version > $3) ORDER BY node",
        )
        .bind(robot.as_str())
        .bind(v)
        .bind(v)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(rows::stored_node)
        .collect::<Result<Vec<_>, _>>()?;
        let edges = sqlx::query(
            "SELECT a, b FROM edge_versions
             WHERE robot = $1 AND from_version <= $2 AND (to_version IS NULL OR to_version > $3) ORDER BY a, b",
        )
        .bind(robot.as_str())
        .bind(v)
        .bind(v)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(|r| rows::edge(r).map(|e| (e.low(), e.high())))
        .collect::<Result<Vec<_>, _>>()?;
        Ok(StoredGraph { nodes, edges })
    }
}

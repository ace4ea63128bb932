//! The compacted history's base (`history_base`), read in either dialect;
//! the compaction itself is the SQLite store's (`sqlite/compact.rs`).

use sqlx::Row;

use super::{Backend, Conn};
use crate::store::{HistoryBase, StoreError};

// The base, read on `conn`.
pub(super) async fn base_on(conn: &mut Conn) -> Result<Option<HistoryBase>, StoreError> {
    let row = sqlx::query(
        "SELECT ingest_order, digest, received_by, sweeping_from FROM history_base WHERE id = 1",
    )
    .fetch_optional(conn)
    .await?;
    row.map(|r| {
        let digest: Vec<u8> = r.try_get("digest")?;
        Ok(HistoryBase {
            order: r.try_get("ingest_order")?,
            digest: digest
                .try_into()
                .map_err(|_| StoreError::Corrupt("history base digest".into()))?,
            received_by: r.try_get("received_by")?,
            sweeping_from: r.try_get("sweeping_from")?,
        })
    })
    .transpose()
}

impl Backend {
    /// The compacted history's base, if the history was compacted.
    pub async fn history_base(&self) -> Result<Option<HistoryBase>, StoreError> {
        base_on(&mut *self.pool.acquire().await?).await
    }

    /// Whether `robot`'s version `version` is still stored whole: after it
    /// was compacted away only the kept versions are.
    pub async fn version_kept(
        &self,
        robot: &cograph_core::graph::RobotName,
        version: u64,
    ) -> Result<bool, StoreError> {
        let mut conn = self.pool.acquire().await?;
        let Some(base) = base_on(&mut conn).await? else {
            return Ok(true);
        };
        let row: (Option<i64>, i64) = sqlx::query_as(
            "SELECT (SELECT max(seq) FROM deltas WHERE robot = $1 AND ingest_order <= $3),
                    (SELECT COUNT(*) FROM deltas WHERE robot = $1 AND seq = $2)",
        )
        .bind(robot.as_str())
        .bind(version as i64)
        .bind(base.order)
        .fetch_one(&mut *conn)
        .await?;
        Ok(row.0.is_none_or(|at_base| version as i64 > at_base) || row.1 == 1)
    }
}

//! The timeline's rows (`map_changes`, `map_views`; the forms are
//! `store::timeline`), written in the transaction of their delta.

use futures_util::TryStreamExt;
use sqlx::Row;

use super::{Backend, Conn};
use crate::store::{StoreError, TimelineRows, time_bound};

/// Stores the deltas' changes, each by its ingest order, a few statements
/// for all (a delta without one: not known, so a look back over it
/// rebuilds). Runs inside the caller's transaction.
pub(super) async fn insert_changes(
    conn: &mut Conn,
    changes: &[(i64, &[u8])],
) -> Result<(), StoreError> {
    for chunk in crate::store::statement_chunks(changes) {
        let mut q =
            sqlx::QueryBuilder::<super::Db>::new("INSERT INTO map_changes (ingest_order, bytes) ");
        q.push_values(chunk, |mut b, (order, bytes)| {
            b.push_bind(*order).push_bind(*bytes);
        });
        q.build().execute(&mut *conn).await?;
    }
    Ok(())
}

/// Stores the map's view right after delta `order`, inside the caller's
/// transaction.
pub(super) async fn insert_view(
    conn: &mut Conn,
    order: i64,
    view: &[u8],
) -> Result<(), StoreError> {
    let by = super::chunk::received_by(conn, "map_views", order).await?;
    sqlx::query("INSERT INTO map_views (ingest_order, received_by, bytes) VALUES ($1, $2, $3)")
        .bind(order)
        .bind(by)
        .bind(view)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

impl Backend {
    /// The timeline up to `until`: what [`TimelineRows::fold`] turns into
    /// the map of the deltas a rebuild up to then replays (those stored
    /// before the first one received later; [`super::History`]). None when
    /// the timeline cannot tell: a delta in that span was stored without
    /// its change (before the timeline existed).
    pub async fn timeline(
        &self,
        until: std::time::SystemTime,
    ) -> Result<Option<TimelineRows>, StoreError> {
        let bound = time_bound(Some(until));
        let mut conn = self.pool.acquire().await?;
        let view = sqlx::query(
            "SELECT ingest_order, bytes FROM map_views WHERE received_by <= $1
             ORDER BY ingest_order DESC LIMIT 1",
        )
        .bind(&bound)
        .fetch_optional(&mut *conn)
        .await?;
        let (after, view) = match view {
            Some(r) => (
                r.try_get::<i64, _>("ingest_order")?,
                Some(r.try_get("bytes")?),
            ),
            None => (0, None),
        };
        let mut rows = TimelineRows {
            view,
            changes: Vec::new(),
        };
        let mut stream = sqlx::query(
            "SELECT d.received_at, c.bytes FROM deltas d
             LEFT JOIN map_changes c ON c.ingest_order = d.ingest_order
             WHERE d.ingest_order > $1 ORDER BY d.ingest_order",
        )
        .bind(after)
        .fetch(&mut *conn);
        // Up to the first delta received later (the history's rule).
        while let Some(r) = stream.try_next().await? {
            if r.try_get::<String, _>("received_at")? > bound {
                break;
            }
            match r.try_get::<Option<Vec<u8>>, _>("bytes")? {
                Some(b) => rows.changes.push(b),
                None => return Ok(None),
            }
        }
        Ok(Some(rows))
    }
}

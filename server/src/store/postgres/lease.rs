//! The writer's lease (`writer_lease`): which of the instances on one
//! PostgreSQL database applies and stores deltas, and the fence that keeps
//! any other from storing one (checked in each batch's own transaction).

use std::sync::atomic::Ordering;

use sqlx::Row;

use super::{Backend, Conn};
use crate::store::{LeaseHolder, StoreError};

/// The channel a batch's commit is announced on (`dialect::NOTIFY`).
const CHANNEL: &str = "cograph_deltas";

/// Stored batches of one map as they commit: what a standby waits on to
/// follow. Every map's commits are said on one channel, each with its
/// schema (`dialect::NOTIFY`); this hears its own map's.
pub struct Commits {
    listener: sqlx::postgres::PgListener,
    schema: String,
}

impl Commits {
    /// Until the next batch of this map commits (those already heard come
    /// as one). A connection lost meanwhile is made again; what was said
    /// while it was gone is not heard, which the standby's tick covers.
    pub async fn next(&mut self) -> Result<(), StoreError> {
        loop {
            let mut ours = self.listener.recv().await?.payload() == self.schema;
            while let Some(n) = self.listener.next_buffered() {
                ours |= n.payload() == self.schema;
            }
            if ours {
                return Ok(());
            }
        }
    }
}

impl Backend {
    /// Listens for batches stored by any instance.
    pub(in crate::store) async fn commits(&self) -> Result<Commits, StoreError> {
        let mut listener = sqlx::postgres::PgListener::connect_with(&self.pool).await?;
        listener.listen(CHANNEL).await?;
        Ok(Commits {
            listener,
            schema: self.schema.clone(),
        })
    }

    /// Takes the lease for `holder` for `ttl_ms` if it is free or expired:
    /// its new generation, which fences every write from now on; None when
    /// another instance holds it.
    pub(in crate::store) async fn take_lease(
        &self,
        holder: &str,
        ttl_ms: u64,
    ) -> Result<Option<i64>, StoreError> {
        let taken: Option<i64> = sqlx::query_scalar(
            "INSERT INTO writer_lease (map, generation, holder, expires_at)
             VALUES ($1, 1, $2, now() + $3 * interval '1 millisecond')
             ON CONFLICT (map) DO UPDATE SET generation = writer_lease.generation + 1,
                 holder = excluded.holder, expires_at = excluded.expires_at
             WHERE writer_lease.expires_at < now()
             RETURNING generation",
        )
        .bind(self.map.as_str())
        .bind(holder)
        .bind(ttl_ms as i64)
        .fetch_optional(&self.pool)
        .await?;
        if let Some(g) = taken {
            self.fence.store(g, Ordering::SeqCst);
        }
        Ok(taken)
    }

    /// Renews the lease of `generation` for `ttl_ms` more; false when it is
    /// no longer this instance's (taken over after it expired): every write
    /// is fenced off from then on.
    pub(in crate::store) async fn renew_lease(
        &self,
        generation: i64,
        ttl_ms: u64,
    ) -> Result<bool, StoreError> {
        let done = sqlx::query(
            "UPDATE writer_lease SET expires_at = now() + $3 * interval '1 millisecond'
             WHERE map = $1 AND generation = $2",
        )
        .bind(self.map.as_str())
        .bind(generation)
        .bind(ttl_ms as i64)
        .execute(&self.pool)
        .await?;
        let held = done.rows_affected() == 1;
        if !held {
            self.fence.store(0, Ordering::SeqCst);
        }
        Ok(held)
    }

    /// Gives the lease of `generation` up (a clean stop), so a standby takes
    /// it at once instead of when it would have expired.
    pub(in crate::store) async fn release_lease(&self, generation: i64) -> Result<(), StoreError> {
        self.fence.store(0, Ordering::SeqCst);
        sqlx::query(
            "UPDATE writer_lease SET expires_at = now() - interval '1 millisecond'
             WHERE map = $1 AND generation = $2",
        )
        .bind(self.map.as_str())
        .bind(generation)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Who holds the lease (or held it last), if anyone ever did.
    pub(in crate::store) async fn lease_holder(&self) -> Result<Option<LeaseHolder>, StoreError> {
        let row = sqlx::query(
            "SELECT generation, holder, expires_at > now() AS live FROM writer_lease WHERE map = $1",
        )
        .bind(self.map.as_str())
        .fetch_optional(&self.pool)
        .await?;
        row.map(|r| {
            Ok(LeaseHolder {
                generation: r.try_get("generation")?,
                holder: r.try_get("holder")?,
                live: r.try_get("live")?,
            })
        })
        .transpose()
    }

    // The fence, in a batch's transaction: the lease row read FOR SHARE (a
    // takeover's UPDATE waits for this transaction), and its generation the
    // one this instance took; else the batch is not stored.
    pub(super) async fn fence(&self, conn: &mut Conn) -> Result<(), StoreError> {
        let ours = self.fence.load(Ordering::SeqCst);
        let now: Option<i64> =
            sqlx::query_scalar("SELECT generation FROM writer_lease WHERE map = $1 FOR SHARE")
                .bind(self.map.as_str())
                .fetch_optional(&mut *conn)
                .await?;
        if ours == 0 || now != Some(ours) {
            return Err(StoreError::Fenced(format!(
                "this instance does not hold the writer's lease (it holds generation {ours}, \
                 the database says {})",
                now.map_or_else(|| "none".to_owned(), |g| g.to_string())
            )));
        }
        Ok(())
    }
}

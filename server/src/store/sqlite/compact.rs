//! History retention's compaction on the SQLite store (`store::retention`
//! says what is kept). It runs beside ingest, on a connection of its own, in
//! transactions of at most [`WINDOW`] versions (or eight times as many delta
//! orders, or [`PARTS`] parts of a saved map) each, so that a commit waits
//! for one window at most, and it pauses after each ([`pause_after`]) so
//! that a commit that waited gets the lock next rather than the next window.
//! The new base is written first, with the old one as `sweeping_from`,
//! which is cleared once every row is deleted: a compaction that stopped
//! half-way is finished by the next.

use std::time::Instant;

use sqlx::sqlite::SqliteConnection;

use super::Backend;
use super::retention::base_on;
use crate::store::retention::pause_after;
use crate::store::{Compaction, StoreError};

/// Versions (node and edge rows) per transaction; ingest orders (deltas,
/// changes) per transaction are eight times as many.
const WINDOW: i64 = 8;

/// Parts (256 KB each) of a saved map deleted per transaction: a whole map
/// at once freed hundreds of MB under the write lock (751 ms at 64 robots).
const PARTS: i64 = 8;

// The longest transaction so far, and what it deleted.
#[derive(Default)]
struct Longest {
    ms: f64,
    what: &'static str,
}

// Runs `sql` (deleting from `what`) with `binds` in a transaction of its
// own, then pauses; rows changed. The time the write lock was held (from
// when it was taken to the commit) goes into `longest`: what a commit may
// have waited for.
async fn step(
    conn: &mut SqliteConnection,
    what: &'static str,
    sql: &'static str,
    binds: &[i64],
    robot: Option<&str>,
    longest: &mut Longest,
) -> Result<u64, StoreError> {
    sqlx::query("BEGIN IMMEDIATE").execute(&mut *conn).await?;
    let t = Instant::now();
    let mut q = sqlx::query(sql);
    if let Some(r) = robot {
        q = q.bind(r.to_owned());
    }
    for b in binds {
        q = q.bind(*b);
    }
    let done = q.execute(&mut *conn).await;
    let n = match done {
        Ok(r) => r.rows_affected(),
        Err(e) => {
            let _ = sqlx::query("ROLLBACK").execute(&mut *conn).await;
            return Err(e.into());
        }
    };
    sqlx::query("COMMIT").execute(&mut *conn).await?;
    let held = t.elapsed().as_secs_f64() * 1e3;
    if held > longest.ms {
        *longest = Longest { ms: held, what };
    }
    tokio::time::sleep(pause_after(held)).await;
    Ok(n)
}

impl Backend {
    /// Compacts the history up to the newest saved map of `basis` received
    /// by `cutoff` (RFC 3339), keeping the last version of each robot in
    /// each `period_secs`; None when there is nothing new to compact.
    pub async fn compact(
        &self,
        cutoff: &str,
        basis: &str,
        period_secs: u64,
    ) -> Result<Option<Compaction>, StoreError> {
        let mut conn = self.pool.acquire().await?;
        let before = base_on(&mut conn).await?;
        let candidate: Option<(i64, Vec<u8>, String)> = sqlx::query_as(
            "SELECT ingest_order, digest, received_by FROM snapshots
             WHERE basis = ? AND received_by <= ? ORDER BY ingest_order DESC LIMIT 1",
        )
        .bind(basis)
        .bind(cutoff)
        .fetch_optional(&mut *conn)
        .await?;
        // A compaction that stopped half-way is finished first: from the
        // base before it, up to its base or a newer one.
        let unfinished = before.as_ref().filter(|b| b.sweeping_from.is_some());
        let (base, digest, received_by) = match (unfinished, candidate) {
            (Some(b), c) if c.as_ref().is_none_or(|c| c.0 <= b.order) => {
                (b.order, b.digest.to_vec(), b.received_by.clone())
            }
            (_, Some(c)) => c,
            (_, None) => return Ok(None),
        };
        let old = before
            .as_ref()
            .map_or(0, |b| b.sweeping_from.unwrap_or(b.order));
        if unfinished.is_none() && base <= old {
            return Ok(None);
        }
        // The saved map must read back whole and hold exactly the deltas
        // stored before it: from now on nothing else can rebuild this past.
        drop(conn);
        self.read_snapshot(base).await?;
        // A connection of its own (its temporary tables, and no pool
        // connection left changed) that does not sync at each commit: a
        // compaction's commit held the write lock for an fsync each time,
        // while losing one to a power cut only means doing it again (the
        // WAL is one sequence: the next synced commit makes it durable).
        let mut conn = self.own_connection().await?;
        sqlx::query("PRAGMA synchronous = NORMAL")
            .execute(&mut conn)
            .await?;
        let mut done = Compaction {
            base,
            ..Compaction::default()
        };
        let mut longest = Longest::default();
        sqlx::query(
            "CREATE TEMP TABLE IF NOT EXISTS kept_versions (robot TEXT, seq INTEGER,
                 PRIMARY KEY (robot, seq));
             CREATE TEMP TABLE IF NOT EXISTS base_versions (robot TEXT PRIMARY KEY,
                 old INTEGER, at_base INTEGER);
             DELETE FROM kept_versions; DELETE FROM base_versions;",
        )
        .execute(&mut conn)
        .await?;
        // The versions kept, and each robot's version at the old and new base.
        sqlx::query(
            "INSERT OR IGNORE INTO kept_versions
                 SELECT robot, max(seq) FROM deltas WHERE ingest_order <= ?1
                 GROUP BY robot, CAST(unixepoch(received_at, 'subsec') / ?2 AS INTEGER);
             INSERT OR IGNORE INTO kept_versions
                 SELECT robot, max(seq) FROM deltas WHERE ingest_order <= ?1 GROUP BY robot;
             INSERT OR IGNORE INTO kept_versions
                 SELECT d.robot, d.seq FROM deltas d JOIN alignments a USING (ingest_order)
                 WHERE d.ingest_order <= ?1;
             INSERT INTO base_versions
                 SELECT robot, coalesce(max(CASE WHEN ingest_order <= ?3 THEN seq END), 0),
                        max(seq)
                 FROM deltas WHERE ingest_order <= ?1 GROUP BY robot;",
        )
        .bind(base)
        .bind(period_secs.max(1) as i64)
        .bind(old)
        .execute(&mut conn)
        .await?;
        sqlx::query(
            "INSERT INTO history_base (id, ingest_order, digest, received_by, sweeping_from)
             VALUES (1, ?, ?, ?, ?)
             ON CONFLICT (id) DO UPDATE SET ingest_order = excluded.ingest_order,
                 digest = excluded.digest, received_by = excluded.received_by,
                 sweeping_from = excluded.sweeping_from",
        )
        .bind(base)
        .bind(&digest)
        .bind(&received_by)
        .bind(old)
        .execute(&mut conn)
        .await?;
        done.timeline = compact_timeline(&mut conn, old, base, &mut longest).await?;
        done.versions = compact_versions(&mut conn, &mut longest).await?;
        done.deltas = compact_deltas(&mut conn, old, base, &mut longest).await?;
        sqlx::query("UPDATE history_base SET sweeping_from = NULL WHERE id = 1")
            .execute(&mut conn)
            .await?;
        done.longest_ms = longest.ms;
        done.longest_in = longest.what;
        sqlx::Connection::close(conn).await?;
        Ok(Some(done))
    }
}

// Saved maps and views before the base, changes up to it: each window of
// ingest orders in a transaction of its own.
async fn compact_timeline(
    conn: &mut SqliteConnection,
    old: i64,
    base: i64,
    longest: &mut Longest,
) -> Result<u64, StoreError> {
    let mut n = 0;
    let older: Vec<(i64,)> =
        sqlx::query_as("SELECT ingest_order FROM snapshots WHERE ingest_order < ?")
            .bind(base)
            .fetch_all(&mut *conn)
            .await?;
    for (order,) in older {
        step(
            conn,
            "snapshot_pieces",
            "DELETE FROM snapshot_pieces WHERE ingest_order = ?1",
            &[order],
            None,
            longest,
        )
        .await?;
        // Its parts but those a later saved map names (a robot unchanged
        // since this one saved it).
        loop {
            let parts = step(
                conn,
                "snapshot_parts",
                "DELETE FROM snapshot_parts WHERE rowid IN (SELECT rowid FROM snapshot_parts p
                     WHERE p.ingest_order = ?1 AND NOT EXISTS (
                         SELECT 1 FROM snapshot_pieces s WHERE s.origin = p.ingest_order
                           AND p.part BETWEEN s.first_part AND s.last_part)
                     LIMIT ?2)",
                &[order, PARTS],
                None,
                longest,
            )
            .await?;
            if parts == 0 {
                break;
            }
        }
        n += step(
            conn,
            "snapshots",
            "DELETE FROM snapshots WHERE ingest_order = ?1",
            &[order],
            None,
            longest,
        )
        .await?;
    }
    n += sweep(
        conn,
        "map_views",
        "DELETE FROM map_views WHERE ingest_order > ?1 AND ingest_order <= ?2 AND ingest_order < ?3;
         DELETE FROM map_changes WHERE ingest_order > ?1 AND ingest_order <= ?2",
        None,
        (old, base),
        WINDOW * 8,
        longest,
    )
    .await?;
    Ok(n)
}

// Runs `sql` (deleting from `what`, for `robot` if any, bound first) over
// (start, end], a window of `width` at a time: its window's ends and `end`
// are bound after the robot. Rows changed.
async fn sweep(
    conn: &mut SqliteConnection,
    what: &'static str,
    sql: &'static str,
    robot: Option<&str>,
    (start, end): (i64, i64),
    width: i64,
    longest: &mut Longest,
) -> Result<u64, StoreError> {
    let mut n = 0;
    let mut lo = start;
    while lo < end {
        let hi = (lo + width).min(end);
        n += step(conn, what, sql, &[lo, hi, end], robot, longest).await?;
        lo = hi;
    }
    Ok(n)
}

// Node and edge rows that ended by the base and were alive at no kept
// version: each robot's versions after its old base, a window at a time.
// (A row that began by the old base was alive at it, a kept version, or
// ended before it and went then.)
async fn compact_versions(
    conn: &mut SqliteConnection,
    longest: &mut Longest,
) -> Result<u64, StoreError> {
    let robots: Vec<(String, i64, i64)> =
        sqlx::query_as("SELECT robot, old, at_base FROM base_versions ORDER BY robot")
            .fetch_all(&mut *conn)
            .await?;
    let mut n = 0;
    for (robot, old, at_base) in robots {
        n += sweep(
            conn,
            "node_versions",
            "DELETE FROM node_versions AS v WHERE robot = ?1
                 AND from_version > ?2 AND from_version <= ?3 AND to_version <= ?4
                 AND NOT EXISTS (SELECT 1 FROM kept_versions k WHERE k.robot = v.robot
                     AND k.seq >= v.from_version AND k.seq < v.to_version);
             DELETE FROM edge_versions AS v WHERE robot = ?1
                 AND from_version > ?2 AND from_version <= ?3 AND to_version <= ?4
                 AND NOT EXISTS (SELECT 1 FROM kept_versions k WHERE k.robot = v.robot
                     AND k.seq >= v.from_version AND k.seq < v.to_version)",
            Some(&robot),
            (old, at_base),
            WINDOW,
            longest,
        )
        .await?;
    }
    Ok(n)
}

// Delta rows after the old base up to the new one whose version is not kept.
async fn compact_deltas(
    conn: &mut SqliteConnection,
    old: i64,
    base: i64,
    longest: &mut Longest,
) -> Result<u64, StoreError> {
    sweep(
        conn,
        "deltas",
        "DELETE FROM deltas AS d WHERE ingest_order > ?1 AND ingest_order <= ?2
             AND ingest_order <= ?3 AND NOT EXISTS (SELECT 1 FROM kept_versions k
                 WHERE k.robot = d.robot AND k.seq = d.seq)",
        None,
        (old, base),
        WINDOW * 8,
        longest,
    )
    .await
}

//! The saved maps' rows (`snapshots`, `snapshot_pieces`, `snapshot_parts`;
//! the forms are `store::snapshot`): stored with the delta they follow, a
//! few parts in its transaction and in those of the batches after it, the
//! rows with the last ([`step`]), or all at once ([`insert`]: at shutdown,
//! after the last delta), found for a time, and read back checked against
//! each piece's checksum and against the deltas stored before them. A piece
//! left out of a save (a robot or a chunk of the global map unchanged
//! since) is stored as a row naming the parts that hold it already; a part
//! is deleted once no piece names it ([`sweep_parts`]).

use futures_util::TryStreamExt;
use sqlx::{Connection, Row};

use super::{Backend, Conn, dialect};
use crate::store::snapshot::{PART_BYTES, checksum, checksum_segments, parts_of};
use crate::store::{
    RobotTotals, SaveAfter, SaveStep, SnapshotInfo, SnapshotWrite, StoreError, digest_step, now,
};

// The digest of the deltas up to `upto`, from the stored content hashes:
// from the compacted history's base digest on, when there is one (a saved
// map before the base cannot be checked, and is not used).
async fn stored_digest(conn: &mut Conn, upto: i64) -> Result<[u8; 32], StoreError> {
    let (after, mut digest) = match super::retention::base_on(&mut *conn).await? {
        Some(b) if upto < b.order => {
            return Err(StoreError::Corrupt(format!(
                "saved map {upto}: from before the compacted history (base {})",
                b.order
            )));
        }
        Some(b) => (b.order, b.digest),
        None => (0, [0; 32]),
    };
    let mut rows = sqlx::query(
        "SELECT content_hash FROM deltas WHERE ingest_order > $1 AND ingest_order <= $2 \
         ORDER BY ingest_order",
    )
    .bind(after)
    .bind(upto)
    .fetch(&mut *conn);
    while let Some(row) = rows.try_next().await? {
        digest = digest_step(digest, row.try_get::<&[u8], _>("content_hash")?);
    }
    Ok(digest)
}

/// Stores `w` as the map right after delta `order`, all of it (parts and
/// rows), and deletes the snapshots beyond the newest `w.keep` (none when
/// 0) but the newest of every `w.spaced_secs` and the compacted history's
/// base. Runs inside the caller's transaction.
pub(super) async fn insert(
    conn: &mut Conn,
    order: i64,
    w: &SnapshotWrite,
) -> Result<(), StoreError> {
    step(
        conn,
        order,
        &SaveStep {
            save: w,
            after: SaveAfter::Stored(order),
            parts: 0..w.parts(),
            finish: true,
        },
    )
    .await
}

/// One step of storing a saved map as the map right after delta `order`
/// (`s.after` resolved): its parts in `s.parts` (the first step deletes
/// first the parts of a save that never got its rows), then, when
/// `s.finish`, its rows, and the snapshots beyond those kept are deleted
/// as [`insert`] says. Runs inside the caller's transaction.
pub(super) async fn step(conn: &mut Conn, order: i64, s: &SaveStep<'_>) -> Result<(), StoreError> {
    if s.parts.start == 0 {
        drop_unfinished(conn).await?;
    }
    insert_parts(conn, order, &s.save.bytes, s.parts.clone()).await?;
    if !s.finish {
        return Ok(());
    }
    let w = s.save;
    let by = super::chunk::received_by(conn, "snapshots", order).await?;
    sqlx::query(
        "INSERT INTO snapshots (ingest_order, basis, digest, size, received_by, created_at, robots)
         VALUES ($1, $2, $3, 0, $4, $5, $6)",
    )
    .bind(order)
    .bind(&w.basis)
    .bind(&w.digest[..])
    .bind(by)
    .bind(now())
    .bind(&w.robots)
    .execute(&mut *conn)
    .await?;
    insert_pieces(conn, order, &w.bytes).await?;
    sqlx::query(
        "UPDATE snapshots SET size = (SELECT COALESCE(SUM(size), 0) FROM snapshot_pieces
             WHERE ingest_order = $1) WHERE ingest_order = $1",
    )
    .bind(order)
    .execute(&mut *conn)
    .await?;
    delete_older(conn, w).await
}

// Deletes the parts of a save that never got its rows: those after the
// newest snapshot (a saved map's parts are stored under its own order, and
// one save is stored at a time, so a stored save's are never among them).
async fn drop_unfinished(conn: &mut Conn) -> Result<(), StoreError> {
    sqlx::query(
        "DELETE FROM snapshot_parts
         WHERE ingest_order > (SELECT COALESCE(MAX(ingest_order), 0) FROM snapshots)",
    )
    .execute(&mut *conn)
    .await?;
    Ok(())
}

// A piece left out, as its newest row with its stamp ($3) holds it: a
// robot's ($4), or a part of the global map's (its head or a chunk: no
// robot, and its stamp alone tells it).
const COPY_ROBOT: &str = "INSERT INTO snapshot_pieces
         (ingest_order, piece, robot, edit, origin, first_part, last_part, size, checksum)
     SELECT $1, $2, robot, edit, origin, first_part, last_part, size, checksum
     FROM snapshot_pieces WHERE edit = $3 AND robot = $4
     ORDER BY ingest_order DESC LIMIT 1";
const COPY_GLOBAL: &str = "INSERT INTO snapshot_pieces
         (ingest_order, piece, robot, edit, origin, first_part, last_part, size, checksum)
     SELECT $1, $2, robot, edit, origin, first_part, last_part, size, checksum
     FROM snapshot_pieces WHERE edit = $3 AND robot IS NULL AND piece > 0
     ORDER BY ingest_order DESC LIMIT 1";

// The parts `in_range` of `bytes` as snapshot `order`'s: each piece made
// this time in parts of its own, numbered on from the piece before.
async fn insert_parts(
    conn: &mut Conn,
    order: i64,
    bytes: &cograph_core::merge::SavedBytes,
    in_range: std::ops::Range<usize>,
) -> Result<(), StoreError> {
    let mut first = 0;
    for made in bytes.pieces().iter().filter_map(|p| p.bytes()) {
        let n = parts_of(made);
        if first + n > in_range.start && first < in_range.end {
            // Only the parts due now: a large piece takes many steps.
            let from = in_range.start.saturating_sub(first);
            let to = (in_range.end - first).min(n);
            for (k, part) in made.parts_in(PART_BYTES, from..to).iter().enumerate() {
                let number = first + from + k;
                sqlx::query(
                    "INSERT INTO snapshot_parts (ingest_order, part, bytes) VALUES ($1, $2, $3)",
                )
                .bind(order)
                .bind(number as i64)
                .bind(&part[..])
                .execute(&mut *conn)
                .await?;
            }
        }
        first += n;
    }
    Ok(())
}

// Each piece of `bytes` as snapshot `order`'s: made this time, naming its
// parts ([`insert_parts`]); left out, as a row naming the parts that hold
// it already.
async fn insert_pieces(
    conn: &mut Conn,
    order: i64,
    bytes: &cograph_core::merge::SavedBytes,
) -> Result<(), StoreError> {
    let mut next_part = 0i64;
    for (i, piece) in bytes.pieces().iter().enumerate() {
        let robot = piece.robot().map(|r| r.as_str());
        let edit = piece.edit() as i64;
        let Some(bytes) = piece.bytes() else {
            // Left out: the part as its newest piece with this stamp holds it.
            let copy = sqlx::query(match robot {
                Some(_) => COPY_ROBOT,
                None => COPY_GLOBAL,
            })
            .bind(order)
            .bind(i as i64)
            .bind(edit);
            let copied = match robot {
                Some(r) => copy.bind(r),
                None => copy,
            }
            .execute(&mut *conn)
            .await?
            .rows_affected();
            if copied != 1 {
                // The writer thought it stored; the batch fails and the map
                // is rebuilt, which saves every piece again.
                return Err(StoreError::Corrupt(format!(
                    "the saved piece of {} to use again is gone",
                    piece
                        .key()
                        .map_or_else(|| "the top".into(), ToString::to_string)
                )));
            }
            continue;
        };
        let first = next_part;
        next_part += parts_of(bytes) as i64;
        sqlx::query(
            "INSERT INTO snapshot_pieces
                 (ingest_order, piece, robot, edit, origin, first_part, last_part, size, checksum)
             VALUES ($1, $2, $3, $4, $1, $5, $6, $7, $8)",
        )
        .bind(order)
        .bind(i as i64)
        .bind(robot)
        .bind(edit)
        .bind(first)
        .bind(next_part - 1)
        .bind(bytes.len() as i64)
        .bind(&checksum_segments(bytes)[..])
        .execute(&mut *conn)
        .await?;
    }
    Ok(())
}

// Deletes the snapshots beyond the newest `w.keep` (none when 0) but the
// newest of every `w.spaced_secs` and the compacted history's base, then
// the parts no piece names any more.
async fn delete_older(conn: &mut Conn, w: &SnapshotWrite) -> Result<(), StoreError> {
    if w.keep == 0 {
        return Ok(());
    }
    // Never the compacted history's base (nothing else rebuilds the map
    // between it and the next saved map), nor the newest of each spacing.
    let older = format!(
        "SELECT ingest_order FROM snapshots
         WHERE ingest_order NOT IN (SELECT ingest_order FROM history_base)
           AND ($2 = 0 OR ingest_order NOT IN (SELECT max(ingest_order) FROM snapshots
               GROUP BY {}))
         ORDER BY ingest_order DESC {} $1",
        dialect::period_of("received_by", "$2"),
        dialect::OFFSET_ALL,
    );
    let keep = w.keep as i64;
    // The snapshots whose parts may lose their last piece.
    let origins: Vec<i64> = sqlx::query_scalar(sqlx::AssertSqlSafe(format!(
        "SELECT DISTINCT origin FROM snapshot_pieces WHERE ingest_order IN ({older})"
    )))
    .bind(keep)
    .bind(w.spaced_secs as i64)
    .fetch_all(&mut *conn)
    .await?;
    for table in ["snapshot_pieces", "snapshots"] {
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "DELETE FROM {table} WHERE ingest_order IN ({older})"
        )))
        .bind(keep)
        .bind(w.spaced_secs as i64)
        .execute(&mut *conn)
        .await?;
    }
    sweep_parts(conn, &origins).await
}

/// Deletes the parts that snapshots `origins` stored and no piece names any
/// more (their snapshots deleted, and no later one holding the part they
/// saved as it is): the gaps between the ranges their pieces still name.
/// Only those snapshots' pieces are read, so a sweep costs what the
/// deleted snapshots held, not what the database does.
pub(super) async fn sweep_parts(conn: &mut Conn, origins: &[i64]) -> Result<(), StoreError> {
    for &origin in origins {
        let named: Vec<(i64, i64)> = sqlx::query_as(
            "SELECT DISTINCT first_part, last_part FROM snapshot_pieces WHERE origin = $1
             ORDER BY first_part",
        )
        .bind(origin)
        .fetch_all(&mut *conn)
        .await?;
        let mut from = 0i64;
        for (first, last) in named.into_iter().chain([(i64::MAX, i64::MAX)]) {
            if first > from {
                sqlx::query(
                    "DELETE FROM snapshot_parts WHERE ingest_order = $1 AND part >= $2 AND part < $3",
                )
                .bind(origin)
                .bind(from)
                .bind(first)
                .execute(&mut *conn)
                .await?;
            }
            from = from.max(last.saturating_add(1));
        }
    }
    Ok(())
}

impl Backend {
    /// Stores `w` as the map after the last stored delta (at shutdown),
    /// in place of any snapshot there (the map in memory was rebuilt past
    /// it, so one there is damaged or of another basis); false when there
    /// is no delta.
    pub async fn save_snapshot(&self, w: &SnapshotWrite) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        self.fence(&mut tx).await?;
        let last: Option<i64> = sqlx::query_scalar("SELECT MAX(ingest_order) FROM deltas")
            .fetch_one(&mut *tx)
            .await?;
        let Some(order) = last else {
            return Ok(false);
        };
        let origins: Vec<i64> = sqlx::query_scalar(
            "SELECT DISTINCT origin FROM snapshot_pieces WHERE ingest_order = $1",
        )
        .bind(order)
        .fetch_all(&mut *tx)
        .await?;
        for table in ["snapshot_pieces", "snapshots"] {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "DELETE FROM {table} WHERE ingest_order = $1"
            )))
            .bind(order)
            .execute(&mut *tx)
            .await?;
        }
        sweep_parts(&mut tx, &origins).await?;
        insert(&mut tx, order, w).await?;
        tx.commit().await?;
        Ok(true)
    }

    /// The snapshots that hold only deltas received by `until` (every one,
    /// for None), newest first.
    pub async fn snapshots(
        &self,
        until: Option<std::time::SystemTime>,
    ) -> Result<Vec<SnapshotInfo>, StoreError> {
        let rows = sqlx::query(
            "SELECT ingest_order, basis, size, robots FROM snapshots
             WHERE received_by <= $1 ORDER BY ingest_order DESC",
        )
        .bind(crate::store::time_bound(until))
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(SnapshotInfo {
                    order: r.try_get("ingest_order")?,
                    basis: r.try_get("basis")?,
                    size: r.try_get::<i64, _>("size")? as u64,
                    robots: r.try_get("robots")?,
                })
            })
            .collect()
    }

    /// The bytes of snapshot `order` and its digest, once they match their
    /// checksum and the digest matches the deltas stored up to it
    /// (`Corrupt` if not). Reads on a connection of its own, as
    /// [`crate::store::Store::history`] does.
    pub async fn read_snapshot(&self, order: i64) -> Result<(Vec<u8>, [u8; 32]), StoreError> {
        let mut conn = self.own_connection().await?;
        let result = read_checked(&mut conn, order).await;
        conn.close().await?;
        result
    }

    /// Each robot's totals over the deltas up to `order`.
    pub async fn robot_totals(&self, order: i64) -> Result<Vec<RobotTotals>, StoreError> {
        let rows = sqlx::query(
            "SELECT robot, CAST(SUM(bytes) AS BIGINT) AS bytes,
                    (SELECT codec FROM deltas c
                      WHERE c.robot = d.robot AND c.codec IS NOT NULL AND c.ingest_order <= $1
                      ORDER BY c.ingest_order DESC LIMIT 1) AS codec
             FROM deltas d WHERE ingest_order <= $1 GROUP BY robot",
        )
        .bind(order)
        .fetch_all(&self.pool)
        .await?;
        let mut totals = rows
            .iter()
            .map(|r| {
                Ok(RobotTotals {
                    robot: r.try_get("robot")?,
                    bytes: r.try_get::<i64, _>("bytes")? as u64,
                    codec: r.try_get("codec")?,
                    tiers: Vec::new(),
                })
            })
            .collect::<Result<Vec<_>, StoreError>>()?;
        let tiers = sqlx::query(dialect::TIER_TOTALS)
            .bind(order)
            .fetch_all(&self.pool)
            .await?;
        for r in &tiers {
            let robot: String = r.try_get("robot")?;
            if let Some(t) = totals.iter_mut().find(|t| t.robot == robot) {
                t.tiers.push((
                    r.try_get("codec")?,
                    r.try_get::<i64, _>("len")?.max(0) as usize,
                    r.try_get::<i64, _>("n")?.max(0) as u64,
                ));
            }
        }
        Ok(totals)
    }
}

async fn read_checked(conn: &mut Conn, order: i64) -> Result<(Vec<u8>, [u8; 32]), StoreError> {
    let corrupt = |why: &str| StoreError::Corrupt(format!("snapshot {order}: {why}"));
    let row = sqlx::query("SELECT digest, size FROM snapshots WHERE ingest_order = $1")
        .bind(order)
        .fetch_optional(&mut *conn)
        .await?
        .ok_or_else(|| corrupt("gone"))?;
    let size = row.try_get::<i64, _>("size")? as usize;
    let pieces = sqlx::query(
        "SELECT piece, origin, first_part, last_part, size, checksum FROM snapshot_pieces
         WHERE ingest_order = $1 ORDER BY piece",
    )
    .bind(order)
    .fetch_all(&mut *conn)
    .await?;
    let mut bytes = Vec::with_capacity(size);
    for (i, piece) in pieces.iter().enumerate() {
        if piece.try_get::<i64, _>("piece")? != i as i64 {
            return Err(corrupt("a piece is missing"));
        }
        let start = bytes.len();
        {
            let mut parts = sqlx::query(
                "SELECT bytes FROM snapshot_parts WHERE ingest_order = $1
                   AND part BETWEEN $2 AND $3 ORDER BY part",
            )
            .bind(piece.try_get::<i64, _>("origin")?)
            .bind(piece.try_get::<i64, _>("first_part")?)
            .bind(piece.try_get::<i64, _>("last_part")?)
            .fetch(&mut *conn);
            while let Some(part) = parts.try_next().await? {
                bytes.extend_from_slice(part.try_get::<&[u8], _>("bytes")?);
            }
        }
        let held = &bytes[start..];
        if held.len() != piece.try_get::<i64, _>("size")? as usize
            || checksum(held)[..] != piece.try_get::<Vec<u8>, _>("checksum")?[..]
        {
            return Err(corrupt(&format!(
                "the bytes of piece {i} do not match their checksum"
            )));
        }
    }
    if pieces.is_empty() || bytes.len() != size {
        return Err(corrupt("its pieces do not add up to its size"));
    }
    let digest = stored_digest(conn, order).await?;
    if digest[..] != row.try_get::<Vec<u8>, _>("digest")?[..] {
        return Err(corrupt(
            "the deltas stored before it are not the ones it holds",
        ));
    }
    Ok((bytes, digest))
}

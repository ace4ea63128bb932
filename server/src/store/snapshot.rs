//! Saved team maps (`snapshots`, `snapshot_parts`): stored with the delta
//! they follow, in its transaction (or at shutdown, after the last delta),
//! found for a time, and read back checked against their own checksum and
//! against the deltas stored before them.

use futures_util::TryStreamExt;
use sha2::{Digest, Sha256};
use sqlx::sqlite::SqliteConnection;
use sqlx::{Connection, Row};

use super::{Store, StoreError, now};

/// Bytes per stored part: far under SQLite's 1 GB cap on one value, and
/// small enough that the copies SQLite and sqlx make of each part as it is
/// read are served again and again from the allocator's free memory: with
/// 8 MB parts each copy grew the heap into fresh pages, and reading a 327 MB
/// snapshot took 550 to 690 ms instead of 350 to 450.
const PART_BYTES: usize = 256 << 10;

/// A saved team map to store.
#[derive(Debug)]
pub struct SnapshotWrite {
    /// What it was made under (`TeamMap::basis`).
    pub basis: String,
    /// The saved map (`TeamMap::save`).
    pub bytes: Vec<u8>,
    /// The digest of the deltas it holds ([`digest_step`] over their
    /// content hashes in order, from zeros).
    pub digest: [u8; 32],
    /// Snapshots kept: older ones are deleted as this one is stored (0:
    /// every one is kept).
    pub keep: usize,
    /// Besides those, the newest of every `spaced_secs` is kept (0: none):
    /// with retention, the saved maps a later compaction's base is chosen
    /// from.
    pub spaced_secs: u64,
    /// The service's facts about each robot at that point (JSON, read back
    /// as written): what a start would otherwise total over every delta.
    pub robots: String,
}

/// A stored snapshot, without its bytes.
#[derive(Clone, Debug)]
pub struct SnapshotInfo {
    /// The ingest order of the last delta it holds.
    pub order: i64,
    /// What it was made under.
    pub basis: String,
    /// Its size in bytes.
    pub size: u64,
    /// [`SnapshotWrite::robots`]; None for a snapshot stored before it
    /// was kept ([`Store::robot_totals`] tells them then).
    pub robots: Option<String>,
}

/// One robot's totals over a prefix of the history (what the service shows
/// beside its graph).
#[derive(Clone, Debug)]
pub struct RobotTotals {
    /// The robot.
    pub robot: String,
    /// Request bytes of its deltas.
    pub bytes: u64,
    /// The codec its latest coded delta named.
    pub codec: Option<String>,
    /// Nodes its deltas carried: (the delta's codec, code length (0 raw), nodes).
    pub tiers: Vec<(Option<String>, usize, u64)>,
}

/// The digest of a history one delta longer: SHA-256(digest before ‖ the
/// delta's content hash). Zeros before the first delta.
pub fn digest_step(before: [u8; 32], content_hash: &[u8]) -> [u8; 32] {
    Sha256::new()
        .chain_update(before)
        .chain_update(content_hash)
        .finalize()
        .into()
}

// The digest of the deltas up to `upto`, from the stored content hashes:
// from the compacted history's base digest on, when there is one (a saved
// map before the base cannot be checked, and is not used).
async fn stored_digest(conn: &mut SqliteConnection, upto: i64) -> Result<[u8; 32], StoreError> {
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
        "SELECT content_hash FROM deltas WHERE ingest_order > ? AND ingest_order <= ? \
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

// The saved bytes' checksum: XXH3-128, little-endian (it catches damage;
// what the bytes hold is checked by the digest).
fn checksum(bytes: &[u8]) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(bytes).to_le_bytes()
}

/// Stores `w` as the map right after delta `order`, and deletes the
/// snapshots beyond the newest `w.keep` (none when 0) but the newest of
/// every `w.spaced_secs` and the compacted history's base. Runs inside the
/// caller's transaction.
pub(super) async fn insert(
    conn: &mut SqliteConnection,
    order: i64,
    w: &SnapshotWrite,
) -> Result<(), StoreError> {
    let by = super::chunk::received_by(conn, "snapshots", order).await?;
    let checksum = checksum(&w.bytes);
    sqlx::query(
        "INSERT INTO snapshots (ingest_order, basis, digest, checksum, size, received_by, created_at, robots)
         VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(order)
    .bind(&w.basis)
    .bind(&w.digest[..])
    .bind(&checksum[..])
    .bind(w.bytes.len() as i64)
    .bind(by)
    .bind(now())
    .bind(&w.robots)
    .execute(&mut *conn)
    .await?;
    for (i, part) in w.bytes.chunks(PART_BYTES).enumerate() {
        sqlx::query("INSERT INTO snapshot_parts (ingest_order, part, bytes) VALUES (?, ?, ?)")
            .bind(order)
            .bind(i as i64)
            .bind(part)
            .execute(&mut *conn)
            .await?;
    }
    if w.keep == 0 {
        return Ok(());
    }
    // Never the compacted history's base (nothing else rebuilds the map
    // between it and the next saved map), nor the newest of each spacing.
    const OLDER: &str = "SELECT ingest_order FROM snapshots
         WHERE ingest_order NOT IN (SELECT ingest_order FROM history_base)
           AND (?2 = 0 OR ingest_order NOT IN (SELECT max(ingest_order) FROM snapshots
               GROUP BY CAST(unixepoch(received_by, 'subsec') / ?2 AS INTEGER)))
         ORDER BY ingest_order DESC LIMIT -1 OFFSET ?1";
    let keep = w.keep as i64;
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "DELETE FROM snapshot_parts WHERE ingest_order IN ({OLDER})"
    )))
    .bind(keep)
    .bind(w.spaced_secs as i64)
    .execute(&mut *conn)
    .await?;
    sqlx::query(sqlx::AssertSqlSafe(format!(
        "DELETE FROM snapshots WHERE ingest_order IN ({OLDER})"
    )))
    .bind(keep)
    .bind(w.spaced_secs as i64)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

impl Store {
    /// Stores `w` as the map after the last stored delta (at shutdown),
    /// in place of any snapshot there (the map in memory was rebuilt past
    /// it, so one there is damaged or of another basis); false when there
    /// is no delta.
    pub async fn save_snapshot(&self, w: &SnapshotWrite) -> Result<bool, StoreError> {
        let mut tx = self.pool.begin().await?;
        let last: Option<i64> = sqlx::query_scalar("SELECT MAX(ingest_order) FROM deltas")
            .fetch_one(&mut *tx)
            .await?;
        let Some(order) = last else {
            return Ok(false);
        };
        for table in ["snapshot_parts", "snapshots"] {
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "DELETE FROM {table} WHERE ingest_order = ?"
            )))
            .bind(order)
            .execute(&mut *tx)
            .await?;
        }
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
             WHERE received_by <= ? ORDER BY ingest_order DESC",
        )
        .bind(super::chunk::time_bound(until))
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
    /// [`Store::history`] does.
    pub async fn read_snapshot(&self, order: i64) -> Result<(Vec<u8>, [u8; 32]), StoreError> {
        let mut conn = self.own_connection().await?;
        let result = read_checked(&mut conn, order).await;
        conn.close().await?;
        result
    }

    /// Each robot's totals over the deltas up to `order`.
    pub async fn robot_totals(&self, order: i64) -> Result<Vec<RobotTotals>, StoreError> {
        let rows = sqlx::query(
            "SELECT robot, SUM(bytes) AS bytes,
                    (SELECT codec FROM deltas c
                      WHERE c.robot = d.robot AND c.codec IS NOT NULL AND c.ingest_order <= ?1
                      ORDER BY c.ingest_order DESC LIMIT 1) AS codec
             FROM deltas d WHERE ingest_order <= ?1 GROUP BY robot",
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
        let tiers = sqlx::query(
            "SELECT d.robot, d.codec, CAST(j.key AS INTEGER) AS len, SUM(j.value) AS n
             FROM deltas d, json_each(d.tier_counts) j
             WHERE d.ingest_order <= ?1 GROUP BY d.robot, d.codec, len",
        )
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

async fn read_checked(
    conn: &mut SqliteConnection,
    order: i64,
) -> Result<(Vec<u8>, [u8; 32]), StoreError> {
    let corrupt = |why: &str| StoreError::Corrupt(format!("snapshot {order}: {why}"));
    let row = sqlx::query("SELECT digest, checksum, size FROM snapshots WHERE ingest_order = ?")
        .bind(order)
        .fetch_optional(&mut *conn)
        .await?
        .ok_or_else(|| corrupt("gone"))?;
    let size = row.try_get::<i64, _>("size")? as usize;
    let mut bytes = Vec::with_capacity(size);
    {
        let mut parts =
            sqlx::query("SELECT bytes FROM snapshot_parts WHERE ingest_order = ? ORDER BY part")
                .bind(order)
                .fetch(&mut *conn);
        while let Some(part) = parts.try_next().await? {
            bytes.extend_from_slice(part.try_get::<&[u8], _>("bytes")?);
        }
    }
    if bytes.len() != size || checksum(&bytes)[..] != row.try_get::<Vec<u8>, _>("checksum")?[..] {
        return Err(corrupt("its bytes do not match their checksum"));
    }
    let digest = stored_digest(conn, order).await?;
    if digest[..] != row.try_get::<Vec<u8>, _>("digest")?[..] {
        return Err(corrupt(
            "the deltas stored before it are not the ones it holds",
        ));
    }
    Ok((bytes, digest))
}

//! The SQLite store: one file in WAL mode (`synchronous = FULL` by
//! default), migrated from `migrations/sqlite/`. No commit checkpoints the
//! WAL: a task of the store's own does ([`checkpoints`]). Beside the SQL
//! both dialects share (`store/sql/`, compiled here against SQLite), it has
//! what only a file database does: the size cap (`cap.rs`), copies
//! (`backup.rs`), the integrity check and history compaction
//! (`compact.rs`).

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

use crate::store::{Durability, StoreError};

pub(super) mod backup;
mod cap;
mod compact;

#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/chunk.rs"]
mod chunk;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/maps.rs"]
mod maps;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/reads.rs"]
mod reads;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/retention.rs"]
mod retention;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/rows.rs"]
mod rows;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/snapshot.rs"]
mod snapshot;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/timeline.rs"]
mod timeline;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/tokens.rs"]
mod tokens;
#[allow(
    clippy::duplicate_mod,
    reason = "the shared SQL, compiled once per dialect"
)]
#[path = "../sql/write.rs"]
mod write;

pub(super) use chunk::History;

/// The database the shared SQL (`store/sql/`) is compiled against here.
type Db = sqlx::Sqlite;
/// A connection of [`Db`].
type Conn = sqlx::sqlite::SqliteConnection;
/// A row of [`Db`].
type DbRow = sqlx::sqlite::SqliteRow;

/// What SQLite spells its own way in the shared SQL.
mod dialect {
    /// `index`, named to the planner: without statistics it took a primary
    /// key's robot prefix and read all of a robot's rows for every delta.
    pub(super) fn indexed_by(index: &str) -> String {
        format!(" INDEXED BY {index}")
    }

    /// The number of the `period`-long span (seconds, a bound parameter)
    /// that the stored time `column` falls in.
    pub(super) fn period_of(column: &str, period: &str) -> String {
        format!("CAST(unixepoch({column}, 'subsec') / {period} AS INTEGER)")
    }

    /// Every row after the first N (SQLite has no OFFSET without LIMIT).
    pub(super) const OFFSET_ALL: &str = "LIMIT -1 OFFSET";

    /// No one to tell: one process owns the file.
    pub(super) const NOTIFY: Option<&str> = None;

    /// Each robot's nodes per (codec, code length) over the deltas up to
    /// `$1`, from the `tier_counts` JSON.
    pub(super) const TIER_TOTALS: &str =
        "SELECT d.robot, d.codec, CAST(j.key AS INTEGER) AS len, SUM(j.value) AS n
         FROM deltas d, json_each(d.tier_counts) j
         WHERE d.ingest_order <= $1 GROUP BY d.robot, d.codec, len";
}

/// How often the WAL is copied back into the database.
const CHECKPOINT_EVERY: Duration = Duration::from_millis(250);

// Copies the WAL back into the database every CHECKPOINT_EVERY, beside the
// commits (a passive checkpoint waits for no writer and stops none), until
// `stop` (`Store::close`, or the last handle on the store dropped) or the
// pool closes.
async fn checkpoints(
    pool: SqlitePool,
    options: SqliteConnectOptions,
    stop: tokio_util::sync::CancellationToken,
) {
    // A connection of its own that never waits for a lock: a restart that
    // waited for a writer would hold the next ones off meanwhile (and they
    // give up after the busy timeout); this one backs off to passive.
    let own = SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options.busy_timeout(Duration::ZERO))
        .await;
    let own = match own {
        Ok(p) => p,
        Err(e) => {
            tracing::warn!("no connection to checkpoint the WAL with: {e}");
            return;
        }
    };
    let mut tick = tokio::time::interval(CHECKPOINT_EVERY);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // Said once per run of failures (a full disk fails every tick).
    let mut failing = false;
    loop {
        tokio::select! {
            _ = stop.cancelled() => break,
            _ = tick.tick() => {}
        }
        if pool.is_closed() {
            break;
        }
        match checkpoint(&own).await {
            Err(_) if pool.is_closed() => break,
            // The next tick tries again; the WAL only grows meanwhile.
            Err(e) if !failing => {
                failing = true;
                tracing::warn!("checkpointing the WAL failed (tried again every tick): {e}");
            }
            Err(_) => {}
            Ok(()) if failing => {
                failing = false;
                tracing::info!("checkpointing the WAL works again");
            }
            Ok(()) => {}
        }
    }
    own.close().await;
}

/// WAL frames a checkpoint may leave behind and still restart the WAL.
const RESTART_BELOW_FRAMES: i64 = 512;

// One checkpoint. A passive one copies what it can while commits go on,
// but under steady writes never catches the WAL's end, so the WAL would
// only grow; once it is within RESTART_BELOW_FRAMES of it, a restart lets
// the next commit write the WAL from its start. On a connection that does
// not wait, the restart goes ahead only when no writer is at work, and then
// copies only what commits added since the passive one.
async fn checkpoint(pool: &SqlitePool) -> Result<(), sqlx::Error> {
    let (_, log, done): (i64, i64, i64) = sqlx::query_as("PRAGMA wal_checkpoint(PASSIVE)")
        .fetch_one(pool)
        .await?;
    if log > 0 && log - done < RESTART_BELOW_FRAMES {
        sqlx::query("PRAGMA wal_checkpoint(RESTART)")
            .execute(pool)
            .await?;
    }
    Ok(())
}

/// The SQLite database.
#[derive(Clone, Debug)]
pub(super) struct Backend {
    pool: SqlitePool,
    // How the pool connects, for a connection of its own (`history`).
    options: SqliteConnectOptions,
    checkpointer: Arc<Checkpointer>,
    // The size cap (`max_db_mb`, MiB); 0: none.
    max_db_mb: u64,
}

// The checkpoint task ([`checkpoints`]): stopped by `Store::close`, or when
// the last handle on the store goes.
#[derive(Debug)]
struct Checkpointer {
    stop: tokio_util::sync::CancellationToken,
    task: std::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
}

impl Drop for Checkpointer {
    fn drop(&mut self) {
        self.stop.cancel();
    }
}

impl Backend {
    /// Opens (creating if missing) the database at `path` with
    /// `durability`, capped at `max_db_mb` MiB (0: no cap), and migrates it.
    pub(super) async fn open(
        path: &Path,
        durability: Durability,
        max_db_mb: u64,
    ) -> Result<Self, StoreError> {
        let synchronous = match durability {
            Durability::Full => SqliteSynchronous::Full,
            Durability::Normal => SqliteSynchronous::Normal,
        };
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(synchronous)
            // Every delta adds whole pages of feature blobs: a small page
            // cache made each insert re-read B-tree pages from the OS. 16
            // MiB a connection ingests as fast as 64 did, and the pool's
            // four no longer hold up to 256 MB whatever the map's size.
            .pragma("cache_size", "-16384")
            .pragma("mmap_size", "268435456")
            // No commit checkpoints the WAL: one that did took 40 to 70 ms
            // every few seconds, the slowest answers at 16 robots x 10 Hz.
            // A task of its own does it ([`checkpoints`]).
            .pragma("wal_autocheckpoint", "0")
            .busy_timeout(Duration::from_secs(5))
            .foreign_keys(true);
        let options = cap::capped(options, max_db_mb).await?;
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            // No ping before each use: a connection to a file in this
            // process does not go stale as a socket does, and the ping is a
            // round trip to the connection's thread before every
            // transaction's BEGIN, on the committer's path.
            .test_before_acquire(false)
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("../migrations/sqlite").run(&pool).await?;
        let stop = tokio_util::sync::CancellationToken::new();
        let task = tokio::spawn(checkpoints(pool.clone(), options.clone(), stop.clone()));
        Ok(Self {
            pool,
            options,
            checkpointer: Arc::new(Checkpointer {
                stop,
                task: std::sync::Mutex::new(Some(task)),
            }),
            max_db_mb,
        })
    }

    /// `PRAGMA integrity_check` of the database at `path`, opened on its own
    /// (the server need not run): `"ok"`, or SQLite's list of problems.
    pub(super) async fn integrity_check(path: &Path) -> Result<String, StoreError> {
        let mut conn = backup::alone(path, false).await?;
        let rows: Vec<(String,)> = sqlx::query_as("PRAGMA integrity_check")
            .fetch_all(&mut conn)
            .await?;
        sqlx::Connection::close(conn).await?;
        Ok(rows
            .into_iter()
            .map(|(line,)| line)
            .collect::<Vec<_>>()
            .join("; "))
    }

    /// Stops the checkpoint task, copies the whole WAL into the database
    /// and empties it, and closes the pool: the next start then opens no
    /// WAL to recover (a large map's saved state leaves hundreds of MB in it,
    /// which a start would read and copy while loading the map).
    pub(super) async fn close(&self) {
        self.checkpointer.stop.cancel();
        let task = self
            .checkpointer
            .task
            .lock()
            .ok()
            .and_then(|mut t| t.take());
        if let Some(task) = task {
            let _ = task.await;
        }
        if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
            .execute(&self.pool)
            .await
        {
            // The next start recovers the WAL instead; nothing is lost.
            tracing::warn!("emptying the WAL at close failed: {e}");
        }
        self.pool.close().await;
    }

    // A connection outside the pool with a small page cache, for reading
    // much once (the history, a snapshot): the pool's caches stay small.
    // No fence: one process owns a SQLite file (the writer's lease is
    // PostgreSQL's, for instances that share a database).
    pub(super) async fn fence(&self, _conn: &mut Conn) -> Result<(), StoreError> {
        Ok(())
    }

    pub(super) async fn own_connection(&self) -> Result<Conn, StoreError> {
        let options = self.options.clone().pragma("cache_size", "-2048");
        Ok(sqlx::ConnectOptions::connect(&options).await?)
    }
}

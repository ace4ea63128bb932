//! [`Store`]: the SQLite database (sqlx) that keeps every accepted delta,
//! every version of every robot's graph, every alignment decision, the
//! saved maps (snapshots) that shorten a rebuild, and the timeline (each
//! delta's change to the global map, and views of it now and then) that a
//! look back at the map reads instead of rebuilding. With history retention
//! on, the history before a base saved map is compacted (`retention`); a
//! consistent copy of the whole is `copy_into` (`backup`).
//!
//! Writes come from the service's committer a batch of deltas at a time,
//! each batch in one transaction (`write_batch`), so a delta is stored whole
//! or not at all, with its batch. The schema is in `migrations/`, applied at
//! open.

mod backup;
mod cap;
mod retention;
mod rows;
mod snapshot;
mod timeline;
mod tokens;

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use cograph_core::codec::TierCounts;
use cograph_core::graph::{Edge, GraphDelta, NodeId, RobotName};
use cograph_core::merge::AlignmentDecision;
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};
use sqlx::{QueryBuilder, Row, Sqlite};

pub use backup::{CopyFacts, copy_facts};
pub use chunk::History;
pub use retention::{Compaction, HistoryBase};
pub use snapshot::{RobotTotals, SnapshotInfo, SnapshotWrite, digest_step};
pub use timeline::{TimelineRows, encode_change, encode_view};

pub use rows::StoredNode;

/// Why the store failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database said no.
    #[error("database: {0}")]
    Database(#[from] sqlx::Error),
    /// The schema could not be brought up to date.
    #[error("database migration: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    /// A stored value does not read back (a damaged or foreign database).
    #[error("database holds an unreadable {0}")]
    Corrupt(String),
    /// A file beside the database (a copy) could not be read or written.
    #[error("{path}: {source}")]
    File {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
}

impl StoreError {
    /// Whether it failed for lack of space: SQLite's `SQLITE_FULL` (which
    /// it reports when a write meets ENOSPC) or the OS's ENOSPC on a file
    /// of ours. The write was undone whole; it may work once space returns.
    pub fn is_disk_full(&self) -> bool {
        const SQLITE_FULL: &str = "13";
        fn io_full(e: &std::io::Error) -> bool {
            e.kind() == std::io::ErrorKind::StorageFull
        }
        match self {
            Self::Database(sqlx::Error::Database(db)) => db.code().as_deref() == Some(SQLITE_FULL),
            Self::Database(sqlx::Error::Io(e)) | Self::File { source: e, .. } => io_full(e),
            _ => false,
        }
    }
}

pub use rows::StoredDecision;

// The columns `rows::decision` reads; a macro so that queries stay `&'static str`.
macro_rules! decision_columns {
    () => {
        "ingest_order, robot, robot_version, yaw, tx, ty, tz, matched_pairs, inliers, runner_up, conflicts, kind, via, decided_at"
    };
}

/// One delta as written: what the service checked and decided.
#[derive(Debug)]
pub struct DeltaWrite<'a> {
    /// The delta, features dense (decoded codes).
    pub delta: &'a GraphDelta,
    /// Per node of `delta.nodes`, the int8 code it was sent as.
    pub codes: &'a [Option<Vec<i8>>],
    /// Its nodes by code length (`cograph_core::codec::tier_counts` of `codes`).
    pub tier_counts: &'a TierCounts,
    /// SHA-256 of the delta as received.
    pub content_hash: [u8; 32],
    /// Request body size.
    pub bytes: usize,
    /// The answer, JSON.
    pub receipt: String,
    /// Edges that end with this delta: removed, or touching a removed node.
    pub closed_edges: &'a [Edge],
    /// Edges that begin with this delta (added and not already present).
    pub opened_edges: &'a [Edge],
    /// Alignments decided while applying it.
    pub decisions: &'a [AlignmentDecision],
    /// Nodes of `delta` sent exactly as the robot's graph held them
    /// (ascending; `IngestOutcome::unchanged`): their open rows stay as they
    /// are, neither closed nor written again.
    pub unchanged: &'a [NodeId],
    /// The team map right after it, to store with it.
    pub snapshot: Option<&'a SnapshotWrite>,
    /// Its change to the global map ([`encode_change`]; empty: none), for
    /// the timeline; None when it could not be encoded (a look back over
    /// it then rebuilds the map).
    pub map_change: Option<&'a [u8]>,
    /// The global map right after it ([`encode_view`]), when the timeline
    /// takes a view here.
    pub map_view: Option<&'a [u8]>,
}

/// A delta read back for a rebuild, with the decisions taken when it
/// arrived. Nodes that came coded hold their code (`Feature::Code`): the
/// caller decodes them with the delta's codec.
#[derive(Debug)]
pub struct StoredDelta {
    /// The delta, dense features.
    pub delta: GraphDelta,
    /// Request body size.
    pub bytes: u64,
    /// Codec named by the delta.
    pub codec: Option<String>,
    /// Decisions taken while it was applied.
    pub decisions: Vec<AlignmentDecision>,
    /// When it was accepted.
    pub received_at: std::time::SystemTime,
    /// SHA-256 of its content, as stored.
    pub content_hash: [u8; 32],
    /// Its nodes by code length as sent (0: raw), the unchanged ones too
    /// (which `delta` lacks: their rows were kept, not written again).
    pub tier_counts: cograph_core::codec::TierCounts,
}

/// A robot's graph at one version, as stored.
#[derive(Debug)]
pub struct StoredGraph {
    /// Nodes by id.
    pub nodes: Vec<StoredNode>,
    /// Edges, sorted.
    pub edges: Vec<(NodeId, NodeId)>,
}

/// How hard a commit holds on: SQLite's `synchronous` setting, in WAL mode.
/// Both survive the process being killed at any moment (the WAL is in the
/// OS's page cache); they differ when the machine loses power.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Durability {
    /// `synchronous = FULL`: the WAL is synced at every commit, so a delta
    /// answered 2xx survives a power cut too. One fsync per delta.
    #[default]
    Full,
    /// `synchronous = NORMAL`: the WAL is synced only at checkpoints, so a
    /// power cut may lose the last deltas answered before it (never corrupt
    /// the database, never half a delta).
    Normal,
}

/// Rows per multi-row statement: 12 columns each stays far under SQLite's
/// 32766 bound variables.
const ROWS_PER_STATEMENT: usize = 500;

/// Deltas per chunk of [`Store::history`] when the whole history is loaded.
pub const LOAD_CHUNK: usize = 1000;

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
pub struct Store {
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

pub(crate) fn now() -> String {
    humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string()
}

impl Store {
    /// Opens (creating if missing) the database at `path` and migrates it,
    /// with [`Durability::Full`].
    pub async fn open(path: &Path) -> Result<Self, StoreError> {
        Self::open_with(path, Durability::Full, 0).await
    }

    /// Opens the database at `path` with `durability`, capped at
    /// `max_db_mb` MiB (0: no cap).
    pub async fn open_with(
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
            // cache made each insert re-read B-tree pages from the OS.
            .pragma("cache_size", "-65536")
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
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("../migrations").run(&pool).await?;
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
    pub async fn integrity_check(path: &Path) -> Result<String, StoreError> {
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
    pub async fn close(&self) {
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

    /// The stored hash and answer of `robot`'s delta `seq`.
    pub async fn receipt(
        &self,
        robot: &RobotName,
        seq: u64,
    ) -> Result<Option<([u8; 32], String)>, StoreError> {
        let row =
            sqlx::query("SELECT content_hash, receipt FROM deltas WHERE robot = ? AND seq = ?")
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

    /// Stores `writes` in one transaction, in order: all or none. One
    /// commit (and, with `Durability::Full`, one fsync) for the whole batch.
    pub async fn write_batch(&self, writes: &[DeltaWrite<'_>]) -> Result<(), StoreError> {
        let at = now();
        let mut tx = self.pool.begin().await?;
        for w in writes {
            let order = Self::write_one(&mut tx, w, &at).await?;
            timeline::insert(&mut tx, order, w.map_change, w.map_view).await?;
            if let Some(s) = w.snapshot {
                snapshot::insert(&mut tx, order, s).await?;
            }
        }
        tx.commit().await?;
        Ok(())
    }

    async fn write_one(
        tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
        w: &DeltaWrite<'_>,
        at: &str,
    ) -> Result<i64, StoreError> {
        let d = w.delta;
        let robot = d.robot.as_str();
        let v = d.seq as i64;
        sqlx::query("INSERT OR IGNORE INTO robots (name, created_at) VALUES (?, ?)")
            .bind(robot)
            .bind(at)
            .execute(&mut **tx)
            .await?;
        let order: i64 = sqlx::query(
            "INSERT INTO deltas (robot, seq, content_hash, codec, heading, explored, bytes, receipt, received_at, tier_counts)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING ingest_order",
        )
        .bind(robot)
        .bind(v)
        .bind(&w.content_hash[..])
        .bind(d.codec.as_ref().map(|c| c.id.as_str()))
        .bind(d.heading.map(f64::from))
        .bind(rows::pack_cells(&d.explored))
        .bind(w.bytes as i64)
        .bind(&w.receipt)
        .bind(at)
        .bind(rows::tier_counts_json(w.tier_counts))
        .fetch_one(&mut **tx)
        .await?
        .try_get(0)?;
        // Rows go in a few statements per delta, not one per node: each
        // statement is a round trip to SQLite's thread.
        let kept = |id: &NodeId| w.unchanged.binary_search(id).is_ok();
        let touched: Vec<i64> = d
            .removed_nodes
            .iter()
            .chain(d.nodes.iter().map(|n| &n.id).filter(|id| !kept(id)))
            .map(|&id| id as i64)
            .collect();
        for chunk in touched.chunks(ROWS_PER_STATEMENT) {
            let mut q = QueryBuilder::<Sqlite>::new("UPDATE node_versions SET to_version = ");
            q.push_bind(v)
                .push(" WHERE robot = ")
                .push_bind(robot)
                .push(" AND to_version IS NULL AND node IN (");
            let mut ids = q.separated(", ");
            for id in chunk {
                ids.push_bind(*id);
            }
            q.push(")");
            q.build().execute(&mut **tx).await?;
        }
        let mut rows = Vec::with_capacity(d.nodes.len());
        for (n, code) in d.nodes.iter().zip(w.codes).filter(|(n, _)| !kept(&n.id)) {
            if n.feature.code().is_some() {
                return Err(StoreError::Corrupt(format!(
                    "node {} reached the store coded",
                    n.id
                )));
            }
            let code = code
                .as_ref()
                .map(|c| c.iter().map(|&b| b as u8).collect::<Vec<u8>>());
            // A coded node's feature is its code decoded: the code alone is
            // kept (3 bytes, not 1.5 KB), and decoded again on replay.
            let (feature, raw_scale) = match &code {
                Some(_) => (Vec::new(), None),
                None => rows::feature_blob(&n.feature).unwrap_or_default(),
            };
            rows.push((n, code, feature, raw_scale));
        }
        for chunk in rows.chunks(ROWS_PER_STATEMENT) {
            let mut q = QueryBuilder::<Sqlite>::new(
                "INSERT INTO node_versions (robot, node, from_version, x, y, z, sx, sy, sz, label, code, feature, raw_scale) ",
            );
            q.push_values(chunk, |mut b, (n, code, feature, raw_scale)| {
                b.push_bind(robot)
                    .push_bind(n.id as i64)
                    .push_bind(v)
                    .push_bind(n.position[0] as f64)
                    .push_bind(n.position[1] as f64)
                    .push_bind(n.position[2] as f64)
                    .push_bind(n.size[0] as f64)
                    .push_bind(n.size[1] as f64)
                    .push_bind(n.size[2] as f64)
                    .push_bind(n.label.as_str())
                    .push_bind(code.as_deref())
                    .push_bind(feature.as_slice())
                    .push_bind(*raw_scale);
            });
            q.build().execute(&mut **tx).await?;
        }
        for chunk in w.closed_edges.chunks(ROWS_PER_STATEMENT) {
            let mut q = QueryBuilder::<Sqlite>::new("UPDATE edge_versions SET to_version = ");
            q.push_bind(v)
                .push(" WHERE robot = ")
                .push_bind(robot)
                .push(" AND to_version IS NULL AND (a, b) IN (VALUES ");
            let mut pairs = q.separated(", ");
            for e in chunk {
                pairs
                    .push("(")
                    .push_bind_unseparated(e.low() as i64)
                    .push_unseparated(", ")
                    .push_bind_unseparated(e.high() as i64)
                    .push_unseparated(")");
            }
            q.push(")");
            q.build().execute(&mut **tx).await?;
        }
        for chunk in w.opened_edges.chunks(ROWS_PER_STATEMENT) {
            let mut q = QueryBuilder::<Sqlite>::new(
                "INSERT INTO edge_versions (robot, a, b, from_version) ",
            );
            q.push_values(chunk, |mut b, e| {
                b.push_bind(robot)
                    .push_bind(e.low() as i64)
                    .push_bind(e.high() as i64)
                    .push_bind(v);
            });
            q.build().execute(&mut **tx).await?;
        }
        for dec in w.decisions {
            let t = dec.alignment.transform;
            sqlx::query(
                "INSERT INTO alignments (ingest_order, robot, robot_version, yaw, tx, ty, tz, matched_pairs, inliers, runner_up, conflicts, kind, via, decided_at)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            )
            .bind(order)
            .bind(dec.robot.as_str())
            .bind(dec.robot_version as i64)
            .bind(t.yaw as f64)
            .bind(t.translation[0] as f64)
            .bind(t.translation[1] as f64)
            .bind(t.translation[2] as f64)
            .bind(dec.alignment.matched_pairs as i64)
            .bind(dec.alignment.inliers as i64)
            .bind(dec.alignment.runner_up as i64)
            .bind(dec.alignment.conflicts as i64)
            .bind(dec.kind.as_str())
            .bind(dec.via.as_ref().map(|v| v.as_str()))
            .bind(at)
            .execute(&mut **tx)
            .await?;
        }
        Ok(order)
    }

    /// Every stored delta in the order it was accepted, rebuilt from the
    /// version rows, with the decisions taken while each was applied.
    pub async fn load(&self) -> Result<Vec<StoredDelta>, StoreError> {
        let mut history = self.history(LOAD_CHUNK, None, 0).await?;
        let mut out = Vec::new();
        while let Some(chunk) = history.next_chunk().await? {
            out.extend(chunk);
        }
        history.close().await?;
        Ok(out)
    }

    /// The stored deltas received by `until` (every one, for None; up to
    /// the first received later) after the delta `after` (0: from the first), in the
    /// order they were accepted, to be read `limit` at a time: restart and
    /// time travel replay the history a chunk at a time, so memory holds one
    /// chunk's rows, not the database's. It reads on a connection of its
    /// own with a small page cache, closed with it, so the pool's caches do
    /// not fill with the whole history.
    pub async fn history(
        &self,
        limit: usize,
        until: Option<std::time::SystemTime>,
        after: i64,
    ) -> Result<History, StoreError> {
        Ok(History::new(
            self.own_connection().await?,
            limit,
            until,
            after,
        ))
    }

    // A connection outside the pool with a small page cache, for reading
    // much once (the history, a snapshot): the pool's caches stay small.
    pub(super) async fn own_connection(
        &self,
    ) -> Result<sqlx::sqlite::SqliteConnection, StoreError> {
        let options = self.options.clone().pragma("cache_size", "-2048");
        Ok(sqlx::ConnectOptions::connect(&options).await?)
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
            " FROM alignments WHERE robot = ? ORDER BY id"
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
             WHERE robot = ? AND from_version <= ? AND (to_version IS NULL OR to_version > ?) ORDER BY node",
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
             WHERE robot = ? AND from_version <= ? AND (to_version IS NULL OR to_version > ?) ORDER BY a, b",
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

mod chunk;

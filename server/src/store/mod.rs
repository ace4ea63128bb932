//! [`Store`]: the database (sqlx) that keeps every accepted delta, every
//! version of every robot's graph, every alignment decision, the saved maps
//! (snapshots) that shorten a rebuild, and the timeline (each delta's change
//! to the global map, and views of it now and then) that a look back at the
//! map reads instead of rebuilding. It is a SQLite file (`sqlite/`, the
//! default) or a PostgreSQL database (`postgres/`), as [`Location`] says;
//! both run the same SQL (`sql/`, compiled once per dialect, with what each
//! spells its own way in its `dialect` module), so each rule is written
//! once. With history retention on (SQLite), the history before a base
//! saved map is compacted (`retention`); a consistent copy of a SQLite file
//! is `copy_into` (`backup`).
//!
//! Writes come from the service's committer a batch of deltas at a time,
//! each batch in one transaction (`write_batch`), so a delta is stored whole
//! or not at all, with its batch. The schemas are in `migrations/sqlite/`
//! and `migrations/postgres/`, applied at open.

use std::path::Path;

use cograph_core::codec::TierCounts;
use cograph_core::graph::{Edge, GraphDelta, NodeId, RobotName};
use cograph_core::merge::AlignmentDecision;
use cograph_core::wire::MapName;
use cograph_core::wire::api::{Role, TokenView};

use crate::auth::{IssuedToken, Principal};

// The columns `rows::decision` reads; a macro so that queries stay `&'static str`.
macro_rules! decision_columns {
    () => {
        "ingest_order, robot, robot_version, yaw, tx, ty, tz, matched_pairs, inliers, runner_up, conflicts, kind, via, decided_at"
    };
}

mod location;
mod postgres;
mod retention;
mod rows;
mod snapshot;
mod sqlite;
mod timeline;
#[cfg(test)]
mod write_tests;

pub use location::Location;
pub use postgres::Commits;
pub use retention::{Compaction, HistoryBase, pause_after};
pub use rows::{StoredDecision, StoredNode};
pub use snapshot::{
    PARTS_A_BATCH, RobotTotals, SaveAfter, SaveStep, SnapshotInfo, SnapshotWrite, digest_step,
};
pub use sqlite::backup::{CopyFacts, copy_facts};
pub use timeline::{TimelineRows, encode_change, encode_view};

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
    /// This instance does not hold the writer's lease (PostgreSQL, several
    /// instances): nothing was stored; the writer is another instance.
    #[error("fenced: {0}")]
    Fenced(String),
    /// The store cannot do this (what only a file database does, asked of
    /// PostgreSQL); the reason says what to use instead.
    #[error("{0}")]
    Unsupported(&'static str),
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
    /// it reports when a write meets ENOSPC), PostgreSQL's `disk_full`
    /// (53100), or the OS's ENOSPC on a file of ours. The write was undone
    /// whole; it may work once space returns.
    pub fn is_disk_full(&self) -> bool {
        const SQLITE_FULL: &str = "13";
        const PG_DISK_FULL: &str = "53100";
        fn io_full(e: &std::io::Error) -> bool {
            e.kind() == std::io::ErrorKind::StorageFull
        }
        match self {
            Self::Database(sqlx::Error::Database(db)) => {
                matches!(db.code().as_deref(), Some(SQLITE_FULL | PG_DISK_FULL))
            }
            Self::Database(sqlx::Error::Io(e)) | Self::File { source: e, .. } => io_full(e),
            _ => false,
        }
    }

    /// Whether the database is out of reach for now (a database server
    /// that restarts, a connection lost or none free in time): asking again
    /// later may work, and nothing was stored.
    pub fn is_transient(&self) -> bool {
        // 57P01..57P03: the server shuts down or cannot take connections yet;
        // 08xxx: the connection failed.
        let pg_unavailable = |code: &str| code.starts_with("57P") || code.starts_with("08");
        match self {
            Self::Database(
                sqlx::Error::PoolTimedOut | sqlx::Error::PoolClosed | sqlx::Error::Io(_),
            ) => !self.is_disk_full(),
            Self::Database(sqlx::Error::Database(db)) => {
                db.code().as_deref().is_some_and(pg_unavailable)
            }
            _ => false,
        }
    }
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
    /// Its place in the order of acceptance.
    pub order: i64,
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

/// How hard a commit holds on: SQLite's `synchronous` setting, in WAL mode
/// (PostgreSQL's `synchronous_commit`, on or off). Both survive the process
/// being killed at any moment (the WAL is in the OS's page cache); they
/// differ when the machine loses power.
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

/// Most rows in one multi-row statement: 13 columns each stays far under
/// SQLite's 32766 bound variables (and PostgreSQL's 65535).
const ROWS_PER_STATEMENT: usize = 256;

/// `rows` cut for multi-row statements: as many chunks of
/// [`ROWS_PER_STATEMENT`] as fit, then one of each smaller power of two the
/// rest holds. A statement's text depends on its row count only, so each of
/// these few sizes is parsed once per connection and found in its statement
/// cache after: cut anyhow, every batch's statements were new, and SQLite
/// spent a tenth of its time parsing them.
fn statement_chunks<T>(rows: &[T]) -> impl Iterator<Item = &[T]> {
    let mut rest = rows;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let n = ROWS_PER_STATEMENT.min(1 << rest.len().ilog2());
        let (chunk, after) = rest.split_at(n);
        rest = after;
        Some(chunk)
    })
}

/// Deltas per chunk of [`Store::history`] when the whole history is loaded.
pub const LOAD_CHUNK: usize = 1000;

pub(crate) fn now() -> String {
    humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string()
}

/// `until` in the stored form, to compare with `received_at`: stored times
/// are all one fixed-width UTC form, so text order is time order; "~" sorts
/// after every time (no bound).
pub(crate) fn time_bound(until: Option<std::time::SystemTime>) -> String {
    until.map_or_else(
        || "~".to_owned(),
        |t| humantime::format_rfc3339_millis(t).to_string(),
    )
}

/// The database: a SQLite file or a PostgreSQL database.
#[derive(Clone, Debug)]
pub struct Store {
    backend: Backend,
    // Where it is (for a map besides `default` on PostgreSQL, the
    // database its schema is in).
    location: Location,
}

#[derive(Clone, Debug)]
enum Backend {
    Sqlite(sqlite::Backend),
    Postgres(postgres::Backend),
}

// `$body` with `$b` bound to whichever backend `$store` has (each arm is
// compiled against its own dialect's types).
macro_rules! on_backend {
    ($store:expr, $b:ident => $body:expr) => {
        match &$store.backend {
            Backend::Sqlite($b) => $body,
            Backend::Postgres($b) => $body,
        }
    };
}

// What only the SQLite store does, refused on PostgreSQL with `why`.
macro_rules! sqlite_only {
    ($store:expr, $why:expr, $b:ident => $body:expr) => {
        match &$store.backend {
            Backend::Sqlite($b) => $body,
            Backend::Postgres(_) => Err(StoreError::Unsupported($why)),
        }
    };
}

// What only the PostgreSQL store does, refused on SQLite with `why`.
macro_rules! pg_only {
    ($store:expr, $why:expr, $b:ident => $body:expr) => {
        match &$store.backend {
            Backend::Postgres($b) => $body,
            Backend::Sqlite(_) => Err(StoreError::Unsupported($why)),
        }
    };
}

/// The stored history, read in order a chunk at a time on a connection of
/// its own ([`Store::history`]).
pub enum History {
    /// From a SQLite file.
    Sqlite(sqlite::History),
    /// From PostgreSQL.
    Postgres(postgres::History),
}

impl History {
    /// The next (at most `limit`) deltas; None when there are no more. The
    /// history up to a time is the deltas stored before the first one
    /// received after it: with a clock that went back, a later delta
    /// stamped earlier is not taken out of its order (its robot's deltas
    /// before it would be missing).
    pub async fn next_chunk(&mut self) -> Result<Option<Vec<StoredDelta>>, StoreError> {
        match self {
            Self::Sqlite(h) => h.next_chunk().await,
            Self::Postgres(h) => h.next_chunk().await,
        }
    }

    /// Closes its connection.
    pub async fn close(self) -> Result<(), StoreError> {
        match self {
            Self::Sqlite(h) => h.close().await,
            Self::Postgres(h) => h.close().await,
        }
    }
}

/// Why PostgreSQL refuses a size cap.
const NO_CAP: &str = "max_db_mb caps a SQLite file; on PostgreSQL, limit the \
    database's disk (a tablespace on its own volume) instead";

/// A map of the deployment as the `maps` table lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredMap {
    /// Its name.
    pub name: MapName,
    /// Its merge thresholds, JSON (`MergeConfig`).
    pub thresholds: String,
    /// When it was listed (RFC 3339).
    pub created_at: String,
}

impl Store {
    /// Opens (creating if missing) the SQLite database at `path` and
    /// migrates it, with [`Durability::Full`].
    pub async fn open(path: &Path) -> Result<Self, StoreError> {
        Self::open_with(&Location::File(path.to_owned()), Durability::Full, 0).await
    }

    /// Opens the database `at` with `durability` and migrates it; a SQLite
    /// file is created when missing and capped at `max_db_mb` MiB (0: no
    /// cap; PostgreSQL refuses a cap).
    pub async fn open_with(
        at: &Location,
        durability: Durability,
        max_db_mb: u64,
    ) -> Result<Self, StoreError> {
        let backend = match at {
            Location::File(path) => {
                Backend::Sqlite(sqlite::Backend::open(path, durability, max_db_mb).await?)
            }
            Location::Postgres(_) if max_db_mb > 0 => return Err(StoreError::Unsupported(NO_CAP)),
            Location::Postgres(url) => Backend::Postgres(
                postgres::Backend::open(url, durability, &MapName::default_map()).await?,
            ),
        };
        Ok(Self {
            backend,
            location: at.clone(),
        })
    }

    /// Where the database is.
    pub fn location(&self) -> &Location {
        &self.location
    }

    /// Opens map `map`'s own database beside the default map's at `base`,
    /// made when missing: a SQLite file in the folder
    /// [`Location::maps_folder`] names, or the schema `map_<name>` of the
    /// PostgreSQL database. `default` is `base` itself.
    pub async fn open_map(
        base: &Location,
        map: &MapName,
        durability: Durability,
        max_db_mb: u64,
    ) -> Result<Self, StoreError> {
        match base {
            _ if map.is_default() => Self::open_with(base, durability, max_db_mb).await,
            Location::File(path) => {
                let folder = Location::maps_folder(path);
                std::fs::create_dir_all(&folder).map_err(|source| StoreError::File {
                    path: folder.display().to_string(),
                    source,
                })?;
                let file = folder.join(format!("{map}.db"));
                Self::open_with(&Location::File(file), durability, max_db_mb).await
            }
            Location::Postgres(_) if max_db_mb > 0 => Err(StoreError::Unsupported(NO_CAP)),
            Location::Postgres(url) => Ok(Self {
                backend: Backend::Postgres(postgres::Backend::open(url, durability, map).await?),
                location: base.clone(),
            }),
        }
    }

    /// Lists map `name` with `thresholds` (JSON) unless listed (in the
    /// default map's database): the map as listed.
    pub async fn create_map(
        &self,
        name: &MapName,
        thresholds: &str,
    ) -> Result<StoredMap, StoreError> {
        on_backend!(self, b => b.create_map(name, thresholds).await)
    }

    /// The listed map `name`.
    pub async fn find_map(&self, name: &MapName) -> Result<Option<StoredMap>, StoreError> {
        on_backend!(self, b => b.find_map(name).await)
    }

    /// Every listed map, by name.
    pub async fn list_maps(&self) -> Result<Vec<StoredMap>, StoreError> {
        on_backend!(self, b => b.list_maps().await)
    }

    /// Whether this is the PostgreSQL store.
    pub fn is_postgres(&self) -> bool {
        matches!(self.backend, Backend::Postgres(_))
    }

    /// The SQLite database file; None on PostgreSQL.
    pub fn path(&self) -> Option<&Path> {
        match &self.backend {
            Backend::Sqlite(b) => Some(b.path()),
            Backend::Postgres(_) => None,
        }
    }

    /// `PRAGMA integrity_check` of the SQLite database at `path`, opened on
    /// its own (the server need not run): `"ok"`, or SQLite's list of
    /// problems.
    pub async fn integrity_check(path: &Path) -> Result<String, StoreError> {
        sqlite::Backend::integrity_check(path).await
    }

    /// Closes the database. On SQLite it first stops the checkpoint task and
    /// copies the whole WAL into the database, so the next start opens no
    /// WAL to recover (a large map's saved state leaves hundreds of MB in
    /// it, which a start would read and copy while loading the map).
    pub async fn close(&self) {
        on_backend!(self, b => b.close().await)
    }

    /// The stored hash and answer of `robot`'s delta `seq`.
    pub async fn receipt(
        &self,
        robot: &RobotName,
        seq: u64,
    ) -> Result<Option<([u8; 32], String)>, StoreError> {
        on_backend!(self, b => b.receipt(robot, seq).await)
    }

    /// Stores `writes` in one transaction, in order, with the steps of
    /// saved maps in `saves` after them: all or none. One commit (and, with
    /// `Durability::Full`, one fsync) for the whole batch; each delta's
    /// ingest order. On PostgreSQL nothing is stored unless this instance
    /// holds the writer's lease (`Fenced`).
    pub async fn write_batch(
        &self,
        writes: &[DeltaWrite<'_>],
        saves: &[SaveStep<'_>],
    ) -> Result<Vec<i64>, StoreError> {
        on_backend!(self, b => b.write_batch(writes, saves).await)
    }

    /// Stores one step of a saved map after a stored delta
    /// ([`SaveAfter::Stored`]) in a transaction of its own: the rest of a
    /// save, before an idle save or at shutdown.
    pub async fn write_save_step(&self, s: &SaveStep<'_>) -> Result<(), StoreError> {
        on_backend!(self, b => b.write_save_step(s).await)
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
    /// the first received later) after the delta `after` (0: from the
    /// first), in the order they were accepted, to be read `limit` at a
    /// time: restart and time travel replay the history a chunk at a time,
    /// so memory holds one chunk's rows, not the database's. It reads on a
    /// connection of its own (on SQLite with a small page cache), closed
    /// with it, so the pool's caches do not fill with the whole history.
    pub async fn history(
        &self,
        limit: usize,
        until: Option<std::time::SystemTime>,
        after: i64,
    ) -> Result<History, StoreError> {
        Ok(match &self.backend {
            Backend::Sqlite(b) => History::Sqlite(sqlite::History::new(
                b.own_connection().await?,
                limit,
                until,
                after,
            )),
            Backend::Postgres(b) => History::Postgres(postgres::History::new(
                b.own_connection().await?,
                limit,
                until,
                after,
            )),
        })
    }

    /// Every stored delta as (robot, seq, received_at), in the order
    /// stored: the global map's recorded changes.
    pub async fn map_history(&self) -> Result<Vec<(String, u64, String)>, StoreError> {
        on_backend!(self, b => b.map_history().await)
    }

    /// Every alignment decision about `robot`, oldest first.
    pub async fn alignment_history(
        &self,
        robot: &RobotName,
    ) -> Result<Vec<StoredDecision>, StoreError> {
        on_backend!(self, b => b.alignment_history(robot).await)
    }

    /// The latest stored version (seq) of `robot`; 0 when none is stored.
    pub async fn latest_version(&self, robot: &RobotName) -> Result<u64, StoreError> {
        on_backend!(self, b => b.latest_version(robot).await)
    }

    /// `robot`'s graph as it was at `version`.
    pub async fn graph_at(
        &self,
        robot: &RobotName,
        version: u64,
    ) -> Result<StoredGraph, StoreError> {
        on_backend!(self, b => b.graph_at(robot, version).await)
    }

    /// Stores `w` as the map after the last stored delta (at shutdown),
    /// in place of any snapshot there (the map in memory was rebuilt past
    /// it, so one there is damaged or of another basis); false when there
    /// is no delta.
    pub async fn save_snapshot(&self, w: &SnapshotWrite) -> Result<bool, StoreError> {
        on_backend!(self, b => b.save_snapshot(w).await)
    }

    /// The snapshots that hold only deltas received by `until` (every one,
    /// for None), newest first.
    pub async fn snapshots(
        &self,
        until: Option<std::time::SystemTime>,
    ) -> Result<Vec<SnapshotInfo>, StoreError> {
        on_backend!(self, b => b.snapshots(until).await)
    }

    /// The bytes of snapshot `order` and its digest, once they match their
    /// checksum and the digest matches the deltas stored up to it
    /// (`Corrupt` if not). Reads on a connection of its own, as
    /// [`Store::history`] does.
    pub async fn read_snapshot(&self, order: i64) -> Result<(Vec<u8>, [u8; 32]), StoreError> {
        on_backend!(self, b => b.read_snapshot(order).await)
    }

    /// Each robot's totals over the deltas up to `order`.
    pub async fn robot_totals(&self, order: i64) -> Result<Vec<RobotTotals>, StoreError> {
        on_backend!(self, b => b.robot_totals(order).await)
    }

    /// The timeline up to `until`: what [`TimelineRows::fold`] turns into
    /// the map of the deltas a rebuild up to then replays (those stored
    /// before the first one received later; [`History`]). None when the
    /// timeline cannot tell: a delta in that span was stored without its
    /// change (before the timeline existed).
    pub async fn timeline(
        &self,
        until: std::time::SystemTime,
    ) -> Result<Option<TimelineRows>, StoreError> {
        on_backend!(self, b => b.timeline(until).await)
    }

    /// The compacted history's base, if the history was compacted.
    pub async fn history_base(&self) -> Result<Option<HistoryBase>, StoreError> {
        on_backend!(self, b => b.history_base().await)
    }

    /// Whether `robot`'s version `version` is still stored whole: after it
    /// was compacted away only the kept versions are.
    pub async fn version_kept(&self, robot: &RobotName, version: u64) -> Result<bool, StoreError> {
        on_backend!(self, b => b.version_kept(robot, version).await)
    }

    /// Compacts the history up to the newest saved map of `basis` received
    /// by `cutoff` (RFC 3339), keeping the last version of each robot in
    /// each `period_secs`; None when there is nothing new to compact.
    /// SQLite only.
    pub async fn compact(
        &self,
        cutoff: &str,
        basis: &str,
        period_secs: u64,
    ) -> Result<Option<Compaction>, StoreError> {
        sqlite_only!(self, NO_RETENTION, b => b.compact(cutoff, basis, period_secs).await)
    }

    /// Writes a consistent copy of the SQLite database to `target`, which
    /// must not exist or be empty, while commits go on (they wait for
    /// nothing; the WAL grows meanwhile, as no checkpoint can restart it
    /// under a reader).
    pub async fn copy_into(&self, target: &Path) -> Result<CopyFacts, StoreError> {
        sqlite_only!(self, NO_COPY, b => b.copy_into(target).await)
    }

    /// The cap on the database's size, MiB (`max_db_mb`; 0: none).
    pub fn max_db_mb(&self) -> u64 {
        match &self.backend {
            Backend::Sqlite(b) => b.max_db_mb(),
            Backend::Postgres(_) => 0,
        }
    }

    /// The bytes the database can still take under its cap: the pages it
    /// may still add and its free pages; None when it has no cap.
    pub async fn room_under_cap(&self) -> Result<Option<u64>, StoreError> {
        match &self.backend {
            Backend::Sqlite(b) => b.room_under_cap().await,
            Backend::Postgres(_) => Ok(None),
        }
    }

    /// Stores a new token's hash with its role, robot and label.
    pub async fn create_token(
        &self,
        issued: &IssuedToken,
        role: Role,
        robot: Option<&str>,
        label: &str,
        maps: &[MapName],
    ) -> Result<TokenView, StoreError> {
        on_backend!(self, b => b.create_token(issued, role, robot, label, maps).await)
    }

    /// Every token, revoked ones included, oldest first.
    pub async fn list_tokens(&self) -> Result<Vec<TokenView>, StoreError> {
        on_backend!(self, b => b.list_tokens().await)
    }

    /// Revokes token `id`; false when there is no live token of that id.
    pub async fn revoke_token(&self, id: &str) -> Result<bool, StoreError> {
        on_backend!(self, b => b.revoke_token(id).await)
    }

    /// The live token whose hash is `hash`.
    pub async fn find_token(&self, hash: &str) -> Result<Option<Principal>, StoreError> {
        on_backend!(self, b => b.find_token(hash).await)
    }

    /// Whether any live admin token exists (the server says how to make one
    /// when not).
    pub async fn has_admin_token(&self) -> Result<bool, StoreError> {
        on_backend!(self, b => b.has_admin_token().await)
    }
}

/// Who holds the writer's lease (PostgreSQL).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LeaseHolder {
    /// Its generation: one more at each takeover.
    pub generation: i64,
    /// The instance (its id and REST address).
    pub holder: String,
    /// Whether it has not expired.
    pub live: bool,
}

/// Why SQLite has no writer's lease.
const NO_LEASE: &str = "the writer's lease is for instances sharing a PostgreSQL database; \
    a SQLite file has one server";

impl Store {
    /// Takes the writer's lease for `holder` for `ttl_ms` if it is free or
    /// expired: its generation (every write is fenced by it from then on);
    /// None when another instance holds it. PostgreSQL only.
    pub async fn take_lease(&self, holder: &str, ttl_ms: u64) -> Result<Option<i64>, StoreError> {
        pg_only!(self, NO_LEASE, b => b.take_lease(holder, ttl_ms).await)
    }

    /// Renews the lease of `generation`; false when it was taken over.
    pub async fn renew_lease(&self, generation: i64, ttl_ms: u64) -> Result<bool, StoreError> {
        pg_only!(self, NO_LEASE, b => b.renew_lease(generation, ttl_ms).await)
    }

    /// Gives the lease of `generation` up (a clean stop).
    pub async fn release_lease(&self, generation: i64) -> Result<(), StoreError> {
        pg_only!(self, NO_LEASE, b => b.release_lease(generation).await)
    }

    /// Who holds the lease, or held it last.
    pub async fn lease_holder(&self) -> Result<Option<LeaseHolder>, StoreError> {
        pg_only!(self, NO_LEASE, b => b.lease_holder().await)
    }

    /// Batches as any instance stores them (a standby follows on each).
    pub async fn commits(&self) -> Result<Commits, StoreError> {
        pg_only!(self, NO_LEASE, b => b.commits().await)
    }
}

/// Why PostgreSQL refuses history compaction.
pub const NO_RETENTION: &str = "history retention ([retention]) compacts a SQLite file; \
    the PostgreSQL store keeps the whole history";

/// Why PostgreSQL refuses a copy.
pub const NO_COPY: &str = "a backup copies a SQLite file; back up PostgreSQL with pg_dump or \
    pg_basebackup";

#[cfg(test)]
mod statement_chunk_tests {
    use super::*;

    /// Every row once, in order, in chunks of a few fixed sizes: the
    /// largest first, each smaller power of two at most once.
    #[test]
    fn rows_are_cut_into_few_sizes() {
        let sizes = |n: usize| -> Vec<usize> {
            let rows: Vec<usize> = (0..n).collect();
            let chunks: Vec<&[usize]> = statement_chunks(&rows).collect();
            assert_eq!(chunks.concat(), rows, "{n} rows");
            chunks.iter().map(|c| c.len()).collect()
        };
        assert!(sizes(0).is_empty());
        assert_eq!(sizes(1), [1]);
        assert_eq!(sizes(255), [128, 64, 32, 16, 8, 4, 2, 1]);
        assert_eq!(sizes(256), [256]);
        assert_eq!(sizes(672), [256, 256, 128, 32]);
        for n in 0..2000 {
            let s = sizes(n);
            assert!(
                s.iter()
                    .all(|c| c.is_power_of_two() && *c <= ROWS_PER_STATEMENT)
            );
            assert!(
                s.windows(2)
                    .all(|w| w[0] >= w[1] && (w[0] == ROWS_PER_STATEMENT || w[0] > w[1]))
            );
        }
    }
}

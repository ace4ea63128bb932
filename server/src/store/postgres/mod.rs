//! The PostgreSQL store (`--db postgres://…`): the same tables as SQLite's,
//! migrated from `migrations/postgres/`, and the same SQL (`store/sql/`,
//! compiled here against PostgreSQL). A delta is stored whole or not at all
//! with its batch, as on SQLite; commits are durable as the server's
//! `synchronous_commit` says, turned off per connection for
//! [`Durability::Normal`]. What only a file database does (a size cap,
//! copies, the integrity check, history compaction) is refused here with a
//! reason ([`crate::store::StoreError::Unsupported`]); PostgreSQL's own
//! tools (`pg_dump`, `pg_basebackup`, `amcheck`) do those jobs. Several
//! instances may share one database: the writer's lease (`lease.rs`) says
//! which one stores deltas, and fences off every other.

use std::str::FromStr;
use std::sync::Arc;
use std::sync::atomic::AtomicI64;
use std::time::Duration;

use cograph_core::wire::MapName;
use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::{ConnectOptions, Connection};

use crate::store::{Durability, StoreError};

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

mod lease;

pub(super) use chunk::History;
pub use lease::Commits;

/// The database the shared SQL (`store/sql/`) is compiled against here.
type Db = sqlx::Postgres;
/// A connection of [`Db`].
type Conn = sqlx::postgres::PgConnection;
/// A row of [`Db`].
type DbRow = sqlx::postgres::PgRow;

/// What PostgreSQL spells its own way in the shared SQL.
mod dialect {
    /// No index hints: the planner has statistics.
    pub(super) fn indexed_by(_index: &str) -> String {
        String::new()
    }

    /// The number of the `period`-long span (seconds, a bound parameter)
    /// that the stored time `column` falls in.
    pub(super) fn period_of(column: &str, period: &str) -> String {
        format!(
            "CAST(floor(extract(epoch FROM CAST({column} AS timestamptz)) / {period}) AS BIGINT)"
        )
    }

    /// Every row after the first N.
    pub(super) const OFFSET_ALL: &str = "OFFSET";

    /// Said in a batch's transaction, heard once it commits: standbys
    /// follow at once instead of at their next tick.
    /// The payload is the map's schema: one channel carries every map's.
    pub(super) const NOTIFY: Option<&str> =
        Some("SELECT pg_notify('cograph_deltas', current_schema())");

    /// Each robot's nodes per (codec, code length) over the deltas up to
    /// `$1`, from the `tier_counts` JSON.
    pub(super) const TIER_TOTALS: &str = "SELECT d.robot, d.codec, CAST(j.key AS BIGINT) AS len,
                CAST(SUM(CAST(j.value AS BIGINT)) AS BIGINT) AS n
         FROM deltas d, jsonb_each_text(CAST(d.tier_counts AS jsonb)) j
         WHERE d.ingest_order <= $1 GROUP BY d.robot, d.codec, len";
}

/// Connections the pool keeps: the committer, the reads of a few
/// requests at once, and the checks a start makes.
const CONNECTIONS: u32 = 8;

/// How long a request waits for a connection before it is answered 503.
const ACQUIRE_TIMEOUT: Duration = Duration::from_secs(5);

/// The PostgreSQL database.
#[derive(Clone, Debug)]
pub(super) struct Backend {
    pool: PgPool,
    // How the pool connects, for a connection of its own (`history`).
    options: PgConnectOptions,
    // The writer's lease generation this instance holds (0: none): every
    // batch is stored only while the database still says it (`lease.rs`).
    fence: Arc<AtomicI64>,
    // The map whose tables these are, and the schema they are in
    // (`public` for `default`, `map_<name>` for every other).
    map: MapName,
    schema: String,
}

impl Backend {
    /// Connects to map `map`'s tables in the database `url` names with
    /// `durability` and migrates them. The database must exist
    /// (`createdb`); the tables (and, for a map besides `default`, its
    /// schema `map_<name>`) are made here.
    pub(super) async fn open(
        url: &str,
        durability: Durability,
        map: &MapName,
    ) -> Result<Self, StoreError> {
        let mut options = PgConnectOptions::from_str(url)?
            // Statements are few and fixed: the log says them only when slow.
            .log_statements(tracing::log::LevelFilter::Trace)
            .log_slow_statements(tracing::log::LevelFilter::Warn, Duration::from_secs(1));
        if durability == Durability::Normal {
            // A commit returns before its WAL reaches the disk: a crash of
            // the database server may lose the last ones, never half of one.
            options = options.options([("synchronous_commit", "off")]);
        }
        let schema = if map.is_default() {
            "public".to_owned()
        } else {
            // Map names are [a-z0-9_-]: quoted, a schema name as it is.
            let schema = format!("map_{map}");
            let mut conn = options.connect().await?;
            sqlx::query(sqlx::AssertSqlSafe(format!(
                "CREATE SCHEMA IF NOT EXISTS \"{schema}\""
            )))
            .execute(&mut conn)
            .await?;
            conn.close().await?;
            options = options.options([("search_path", format!("\"{schema}\""))]);
            schema
        };
        let pool = PgPoolOptions::new()
            .max_connections(CONNECTIONS)
            .acquire_timeout(ACQUIRE_TIMEOUT)
            .connect_with(options.clone())
            .await?;
        sqlx::migrate!("../migrations/postgres").run(&pool).await?;
        Ok(Self {
            pool,
            options,
            fence: Arc::new(AtomicI64::new(0)),
            map: map.clone(),
            schema,
        })
    }

    /// Closes the pool.
    pub(super) async fn close(&self) {
        self.pool.close().await;
    }

    // A connection outside the pool, for reading much once (the history, a
    // snapshot) without holding one of the pool's.
    pub(super) async fn own_connection(&self) -> Result<Conn, StoreError> {
        Ok(self.options.connect().await?)
    }
}

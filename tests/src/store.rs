//! Which store the suite runs on: SQLite files (the default), or, when
//! `COGRAPH_TEST_PG` names a PostgreSQL server (`scripts/with-postgres`
//! starts a throwaway cluster and sets it), a database of its own per test
//! database file. The same suite runs on both; a test about what only a
//! SQLite file has (its WAL, a copy, a full disk, its rows changed by hand)
//! says so with [`sqlite_only`] and does not run on PostgreSQL.

use std::path::Path;

use cograph_server::store::{Location, Store};
use sqlx::Connection;

/// The variable naming the PostgreSQL server (`postgres://user@host:port`,
/// no database) the suite runs on instead of SQLite files.
pub const PG_VAR: &str = "COGRAPH_TEST_PG";

/// The PostgreSQL server the suite runs on, if it does.
pub fn postgres() -> Option<String> {
    std::env::var(PG_VAR)
        .ok()
        .map(|s| s.trim_end_matches('/').to_owned())
        .filter(|s| !s.is_empty())
}

/// True (and the test should return) when the suite runs on PostgreSQL and
/// the test is about what only a SQLite file has (`why`).
pub fn sqlite_only(why: &str) -> bool {
    let on_pg = postgres().is_some();
    if on_pg {
        eprintln!("not on PostgreSQL: {why}");
    }
    on_pg
}

/// Where the store of the test database file `db` is: the file itself, or
/// on PostgreSQL a database named after the file's path (made when
/// missing), so a test that starts a server again on its file starts it on
/// the same database.
pub async fn location(db: &Path) -> Location {
    let Some(server) = postgres() else {
        return Location::File(db.to_owned());
    };
    let name = format!("t{:016x}", fnv1a(db.to_string_lossy().as_bytes()));
    let mut admin = sqlx::PgConnection::connect(&format!("{server}/postgres"))
        .await
        .unwrap_or_else(|e| panic!("{PG_VAR}={server}: {e}"));
    let known: Option<i32> = sqlx::query_scalar("SELECT 1 FROM pg_database WHERE datname = $1")
        .bind(&name)
        .fetch_optional(&mut admin)
        .await
        .expect("pg_database reads");
    if known.is_none() {
        sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&mut admin)
            .await
            .expect("the test's database is made");
    }
    admin.close().await.ok();
    Location::Postgres(format!("{server}/{name}"))
}

/// The store of the test database file `db` ([`location`]), opened as the
/// server opens it.
pub async fn open_store(db: &Path) -> Store {
    Store::open_with(
        &location(db).await,
        cograph_server::store::Durability::Full,
        0,
    )
    .await
    .expect("the store opens")
}

// FNV-1a, 64 bits: a stable name for a path (std's hasher is seeded).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// A connection pool straight to a test's store (the SQLite file, or its
/// PostgreSQL database), to look at or change its rows as a test's setup.
pub enum TestDb {
    /// The SQLite file.
    Sqlite(sqlx::SqlitePool),
    /// The PostgreSQL database.
    Postgres(sqlx::PgPool),
}

impl TestDb {
    /// The store of the test database file `db` ([`location`]).
    pub async fn open(db: &Path) -> Self {
        match location(db).await {
            Location::File(path) => Self::Sqlite(crate::sqlite(&path).await),
            Location::Postgres(url) => Self::Postgres(
                sqlx::PgPool::connect(&url)
                    .await
                    .expect("the database opens"),
            ),
        }
    }

    /// Whether it is PostgreSQL (for the statements the two spell apart).
    pub fn is_postgres(&self) -> bool {
        matches!(self, Self::Postgres(_))
    }

    /// Runs `sql` (statements the test made from constant parts).
    pub async fn exec(&self, sql: impl Into<String>) {
        let sql = sqlx::AssertSqlSafe(sql.into());
        match self {
            Self::Sqlite(p) => sqlx::raw_sql(sql).execute(p).await.map(drop),
            Self::Postgres(p) => sqlx::raw_sql(sql).execute(p).await.map(drop),
        }
        .expect("the statement runs");
    }

    /// The one integer `sql` selects (a count, an order).
    pub async fn number(&self, sql: impl Into<String>) -> i64 {
        let sql = sqlx::AssertSqlSafe(sql.into());
        match self {
            Self::Sqlite(p) => sqlx::query_scalar(sql).fetch_one(p).await,
            Self::Postgres(p) => sqlx::query_scalar(sql).fetch_one(p).await,
        }
        .expect("the number reads")
    }

    /// The integers `sql` selects, one per row.
    pub async fn numbers(&self, sql: impl Into<String>) -> Vec<i64> {
        let sql = sqlx::AssertSqlSafe(sql.into());
        match self {
            Self::Sqlite(p) => sqlx::query_scalar(sql).fetch_all(p).await,
            Self::Postgres(p) => sqlx::query_scalar(sql).fetch_all(p).await,
        }
        .expect("the numbers read")
    }

    /// Closes the pool.
    pub async fn close(self) {
        match self {
            Self::Sqlite(p) => p.close().await,
            Self::Postgres(p) => p.close().await,
        }
    }
}

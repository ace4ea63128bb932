//! A copy of the database taken while the service writes: `VACUUM INTO`
//! reads one snapshot of it (a read transaction, which in WAL mode holds no
//! writer back) into a new file, whole and without free pages.

use std::path::Path;
use std::time::Duration;

use sqlx::ConnectOptions;
use sqlx::sqlite::{SqliteConnectOptions, SqliteConnection};

use super::Backend;
use crate::store::StoreError;

/// What a copy of the database holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CopyFacts {
    /// Its size in bytes.
    pub bytes: u64,
    /// Deltas stored in it.
    pub deltas: u64,
    /// The newest delta's place in the ingest order, and when it was
    /// received; None for an empty database.
    pub last: Option<(u64, String)>,
}

impl Backend {
    /// The database file.
    pub(in crate::store) fn path(&self) -> &Path {
        self.options.get_filename()
    }

    /// Writes a consistent copy of the database to `target`, which must not
    /// exist or be empty, while commits go on (they wait for nothing; the
    /// WAL grows meanwhile, as no checkpoint can restart it under a reader).
    pub async fn copy_into(&self, target: &Path) -> Result<CopyFacts, StoreError> {
        sqlx::query("VACUUM INTO ?")
            .bind(target.display().to_string())
            .execute(&self.pool)
            .await?;
        copy_facts(target).await
    }
}

/// A connection of its own to the database file at `path` (not the
/// service's: a copy, or a file the server need not run on), read only if
/// `read_only`.
pub(super) async fn alone(path: &Path, read_only: bool) -> Result<SqliteConnection, StoreError> {
    let options = SqliteConnectOptions::new()
        .filename(path)
        .read_only(read_only)
        .busy_timeout(Duration::from_secs(5));
    Ok(options.connect().await?)
}

/// What the database file at `path` holds (opened on its own, read only).
pub async fn copy_facts(path: &Path) -> Result<CopyFacts, StoreError> {
    let mut conn = alone(path, true).await?;
    let counted: Result<(i64, Option<i64>), sqlx::Error> =
        sqlx::query_as("SELECT count(*), max(ingest_order) FROM deltas")
            .fetch_one(&mut conn)
            .await;
    let (deltas, newest) = counted?;
    let last = match newest {
        Some(order) => {
            let (at,): (String,) =
                sqlx::query_as("SELECT received_at FROM deltas WHERE ingest_order = ?")
                    .bind(order)
                    .fetch_one(&mut conn)
                    .await?;
            Some((order as u64, at))
        }
        None => None,
    };
    sqlx::Connection::close(conn).await?;
    Ok(CopyFacts {
        bytes: std::fs::metadata(path)
            .map_err(|source| StoreError::File {
                path: path.display().to_string(),
                source,
            })?
            .len(),
        deltas: deltas as u64,
        last,
    })
}

//! The database's size cap (`max_db_mb`): SQLite's `max_page_count` on every
//! connection, so that a write past it fails as one on a full disk does
//! (SQLITE_FULL, [`super::StoreError::is_disk_full`]), and the room left
//! under it, which the full-disk probe asks for before deltas are taken again.

use sqlx::ConnectOptions;
use sqlx::sqlite::SqliteConnectOptions;

use super::Backend;
use crate::store::StoreError;

/// `options` with the cap of `max_db_mb` MiB (0: none).
pub(super) async fn capped(
    options: SqliteConnectOptions,
    max_db_mb: u64,
) -> Result<SqliteConnectOptions, StoreError> {
    if max_db_mb == 0 {
        return Ok(options);
    }
    // The cap counts pages, whose size a database keeps from its creation.
    let mut conn = options.connect().await?;
    let (size,): (i64,) = sqlx::query_as("PRAGMA page_size")
        .fetch_one(&mut conn)
        .await?;
    sqlx::Connection::close(conn).await?;
    let pages = cap_pages(max_db_mb, size);
    Ok(options.pragma("max_page_count", pages.to_string()))
}

// The cap of `max_db_mb` MiB in pages of `page_size` bytes.
fn cap_pages(max_db_mb: u64, page_size: i64) -> u64 {
    (max_db_mb << 20) / page_size.max(512) as u64
}

impl Backend {
    /// The cap on the database's size, MiB (`max_db_mb`; 0: none).
    pub fn max_db_mb(&self) -> u64 {
        self.max_db_mb
    }

    /// The bytes the database can still take under its cap: the pages it
    /// may still add and its free pages; None when it has no cap.
    pub async fn room_under_cap(&self) -> Result<Option<u64>, StoreError> {
        if self.max_db_mb == 0 {
            return Ok(None);
        }
        let (count, free, size): (i64, i64, i64) = sqlx::query_as(
            "SELECT c.page_count, f.freelist_count, s.page_size
             FROM pragma_page_count() c, pragma_freelist_count() f, pragma_page_size() s",
        )
        .fetch_one(&self.pool)
        .await?;
        let cap = cap_pages(self.max_db_mb, size);
        let pages = cap.saturating_sub(count.max(0) as u64) + free.max(0) as u64;
        Ok(Some(pages * size.max(0) as u64))
    }
}

//! A full disk. When a batch fails to store for lack of space, the writer
//! rebuilds the map from the database (as after any failed write, so the
//! map is what the database holds), and the service refuses deltas with
//! 503 `disk_full` and a `Retry-After`, says so on `/healthz` and in
//! `cograph_disk_full`, and every [`PROBE_EVERY`] writes a file of
//! [`PROBE_BYTES`] beside the database: once that fits (and, under a size
//! cap, `max_db_mb`, the database has as much room left under it), it takes
//! deltas again. Nothing answered 2xx is lost: it was committed before.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::MapService;
use crate::error::ServiceError;

/// How often the service looks for space again while the disk is full.
pub const PROBE_EVERY: Duration = Duration::from_secs(1);

/// The space that must fit beside the database before deltas are taken
/// again: a few batches' worth, so that one freed page does not let a
/// batch in only to fail (and rebuild the map) again.
pub const PROBE_BYTES: usize = 4 << 20;

/// What failed for lack of space (`why`): try again once space is freed.
pub fn disk_full_error(why: &str) -> ServiceError {
    ServiceError::unavailable(
        "disk_full",
        format!("the disk that holds the database is full ({why})"),
        RETRY_MS,
    )
}

/// Retry-After of a refusal for a full disk.
const RETRY_MS: u64 = 5_000;

// The refusal of a delta while the disk is full (`why`: the failed write).
pub(super) fn deltas_refused(why: &str) -> ServiceError {
    ServiceError::unavailable(
        "disk_full",
        format!(
            "the disk that holds the database is full ({why}); deltas are refused \
             until space is freed, and taken again by themselves once it is"
        ),
        RETRY_MS,
    )
}

// Writes PROBE_BYTES into a file in `dir` and syncs it; the file is removed.
fn probe(dir: &Path) -> std::io::Result<()> {
    let path = dir.join(".cograph-space-probe");
    let written = std::fs::File::create(&path).and_then(|mut f| {
        f.write_all(&vec![0u8; PROBE_BYTES])?;
        f.sync_all()
    });
    let _ = std::fs::remove_file(&path);
    written
}

impl MapService {
    /// Why the disk is full, while deltas are refused for it.
    pub fn disk_full(&self) -> Option<String> {
        self.inner.disk.lock().ok().and_then(|d| d.clone())
    }

    /// Refuses deltas for lack of space (`why`: the failed write), until a
    /// probe finds space again.
    pub(super) fn mark_disk_full(&self, why: String) {
        let why = match self.inner.store.max_db_mb() {
            0 => why,
            cap => format!("{why}; the database may take {cap} MiB at most (max_db_mb)"),
        };
        let first = match self.inner.disk.lock() {
            Ok(mut d) => {
                let first = d.is_none();
                *d = Some(why.clone());
                first
            }
            Err(_) => false,
        };
        self.inner.metrics.disk_full(true);
        tracing::error!("the disk is full, deltas are refused until space returns: {why}");
        if first {
            tokio::spawn(self.clone().probe_until_space());
        }
    }

    async fn probe_until_space(self) {
        // PostgreSQL's disk is its server's: only a write tells, so the
        // probe then waits one period and lets the next delta try.
        let dir: Option<PathBuf> = self.inner.store.path().map(|p| match p.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
            _ => PathBuf::from("."),
        });
        let mut closing = self.inner.closing.subscribe();
        loop {
            tokio::select! {
                _ = tokio::time::sleep(PROBE_EVERY) => {}
                _ = closing.wait_for(|c| *c) => return,
            }
            let found = match dir.clone() {
                Some(d) => tokio::task::spawn_blocking(move || probe(&d)).await,
                None => Ok(Ok(())),
            };
            let room = match self.inner.store.room_under_cap().await {
                Ok(room) => room.is_none_or(|r| r >= PROBE_BYTES as u64),
                Err(_) => false,
            };
            if matches!(found, Ok(Ok(()))) && room {
                if let Ok(mut d) = self.inner.disk.lock() {
                    *d = None;
                }
                self.inner.metrics.disk_full(false);
                tracing::info!("space returned: deltas are taken again");
                return;
            }
        }
    }
}

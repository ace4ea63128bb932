//! Backups and restores. [`MapService::backup`] copies the database while
//! robots go on uploading; [`check_copy`] opens a copy on its own and
//! checks it before anything uses it (SQLite's integrity check, then the
//! map a start builds from it, saved map and all, against a replay of
//! every stored delta); [`restore`] puts a checked copy in place of a
//! database that is not there.

use std::path::{Path, PathBuf};

use super::{CodecRegistry, MapService, StartError, replay, robot_list, views};
use crate::config::ServiceConfig;
use crate::error::ServiceError;
use crate::store::{CopyFacts, Store, StoreError, copy_facts};

/// A copy of the database, its file already unlinked: readable until dropped.
#[derive(Debug)]
pub struct Backup {
    /// The copy, open for reading from its start.
    pub file: std::fs::File,
    /// What it holds.
    pub facts: CopyFacts,
}

/// Why a copy was not restored.
#[derive(Debug, thiserror::Error)]
pub enum RestoreError {
    /// SQLite's integrity check found problems.
    #[error("{path}: the integrity check failed: {answer}")]
    Damaged {
        /// The copy.
        path: String,
        /// What `PRAGMA integrity_check` said.
        answer: String,
    },
    /// The copy has a WAL beside it: a live database, not a backup.
    #[error(
        "{0}: a write-ahead log lies beside it, so it is a database in use, not a \
         backup; take one with `cogctl backup`"
    )]
    Live(String),
    /// The map a start would build differs from a replay of every delta.
    #[error("{path}: the saved map does not equal the replay of its deltas ({what})")]
    Mismatch {
        /// The copy.
        path: String,
        /// What differs.
        what: String,
    },
    /// The target is there already.
    #[error(
        "{0} exists: move it (and any -wal and -shm beside it) away first; \
         a restore never overwrites a database"
    )]
    Exists(String),
    /// The copy does not open as a database of this release.
    #[error(transparent)]
    Start(#[from] StartError),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// What a checked copy holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CopyReport {
    /// Its deltas, size and newest delta.
    pub facts: CopyFacts,
    /// Robots in it.
    pub robots: usize,
    /// Global map nodes.
    pub nodes: usize,
}

impl MapService {
    /// A consistent copy of the database as of one moment, taken while
    /// deltas go on being stored (`GET /v1/backup`). The copy is written
    /// beside the database (it needs as much free space), one at a time.
    pub async fn backup(&self) -> Result<Backup, ServiceError> {
        let _one = self.inner.backup.try_lock().map_err(|_| {
            ServiceError::unavailable(
                "backup_running",
                "a backup is being taken; ask again once it is done",
                5_000,
            )
        })?;
        let store = &self.inner.store;
        let Some(path) = store.path() else {
            return Err(ServiceError::NotImplemented(crate::store::NO_COPY.into()));
        };
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
            _ => PathBuf::from("."),
        };
        let temp = tempfile::Builder::new()
            .prefix(".cograph-backup-")
            .suffix(".db")
            .tempfile_in(&dir)
            .map_err(|source| StoreError::File {
                path: dir.display().to_string(),
                source,
            })?;
        let started = std::time::Instant::now();
        let facts = store.copy_into(temp.path()).await?;
        let file = temp.reopen().map_err(|source| StoreError::File {
            path: temp.path().display().to_string(),
            source,
        })?;
        tracing::info!(
            bytes = facts.bytes,
            deltas = facts.deltas,
            ms = started.elapsed().as_millis() as u64,
            "backup taken"
        );
        // Unlinked here; the open file stays readable until it is sent.
        drop(temp);
        Ok(Backup { file, facts })
    }
}

/// Checks the database copy at `path` (migrating it to this release's
/// schema): SQLite's integrity check, then the map a start builds (from its
/// newest saved map and the deltas after it) against the replay of every
/// stored delta, robots and global ids included.
pub async fn check_copy(path: &Path, config: &ServiceConfig) -> Result<CopyReport, RestoreError> {
    let name = path.display().to_string();
    let answer = Store::integrity_check(path).await?;
    if answer != "ok" {
        return Err(RestoreError::Damaged { path: name, answer });
    }
    let store = Store::open(path).await?;
    let checked = compare_starts(&store, config, &name).await;
    store.close().await;
    let (robots, nodes) = checked?;
    Ok(CopyReport {
        facts: copy_facts(path).await?,
        robots,
        nodes,
    })
}

// The map a start builds against a full replay: robots and nodes, or what differs.
async fn compare_starts(
    store: &Store,
    config: &ServiceConfig,
    name: &str,
) -> Result<(usize, usize), RestoreError> {
    let codecs = CodecRegistry::shipped().map_err(StartError::from)?;
    let started = replay::rebuild(config, &codecs, store, None).await?;
    // Every delta replayed; where the history was compacted, all from its
    // base (the oldest saved map) on.
    let replayed = if store.history_base().await?.is_some() {
        replay::rebuild_from(config, &codecs, store, None, replay::StartFrom::Oldest).await?
    } else {
        let every = ServiceConfig {
            snapshot_every: 0,
            ..config.clone()
        };
        replay::rebuild(&every, &codecs, store, None).await?
    };
    let mismatch = |what: &str| RestoreError::Mismatch {
        path: name.to_owned(),
        what: what.to_owned(),
    };
    if started.digest != replayed.digest {
        return Err(mismatch("the deltas it was saved after"));
    }
    let map = views::map_view(started.team.map(), true);
    if map != views::map_view(replayed.team.map(), true) {
        return Err(mismatch("the global map"));
    }
    let robots = robot_list(&started);
    if robots != robot_list(&replayed) {
        return Err(mismatch("the robots"));
    }
    Ok((robots.robots.len(), map.nodes.len()))
}

// `path` with `suffix` added to its file name.
fn beside(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

fn file_error(path: &Path) -> impl FnOnce(std::io::Error) -> StoreError + '_ {
    move |source| StoreError::File {
        path: path.display().to_string(),
        source,
    }
}

/// Restores the backup `from` as the database `to`, which must not exist:
/// copied beside `to`, checked ([`check_copy`]), then renamed into place,
/// so that `to` is either absent or a checked copy.
pub async fn restore(
    from: &Path,
    to: &Path,
    config: &ServiceConfig,
) -> Result<CopyReport, RestoreError> {
    let wal = beside(from, "-wal");
    if std::fs::metadata(&wal).is_ok_and(|m| m.len() > 0) {
        return Err(RestoreError::Live(from.display().to_string()));
    }
    for p in [to.to_owned(), beside(to, "-wal"), beside(to, "-shm")] {
        if p.exists() {
            return Err(RestoreError::Exists(p.display().to_string()));
        }
    }
    let staging = beside(to, ".restoring");
    let leftovers = [beside(&staging, "-wal"), beside(&staging, "-shm")];
    // Left by a restore that stopped half-way: never used by anything.
    for p in std::iter::once(&staging).chain(&leftovers) {
        let _ = std::fs::remove_file(p);
    }
    std::fs::copy(from, &staging).map_err(|source| StoreError::File {
        path: format!("copying {} to {}", from.display(), staging.display()),
        source,
    })?;
    let checked = check_copy(&staging, config).await;
    let report = match checked {
        Ok(r) => r,
        Err(e) => {
            for p in std::iter::once(&staging).chain(&leftovers) {
                let _ = std::fs::remove_file(p);
            }
            return Err(e);
        }
    };
    std::fs::File::open(&staging)
        .and_then(|f| f.sync_all())
        .map_err(file_error(&staging))?;
    std::fs::rename(&staging, to).map_err(file_error(to))?;
    for p in &leftovers {
        let _ = std::fs::remove_file(p);
    }
    if let Some(dir) = to.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(file_error(dir))?;
    }
    Ok(report)
}

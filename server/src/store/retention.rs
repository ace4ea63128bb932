//! History retention: the history before the newest saved map received
//! before a cutoff is compacted into that map, the base (`history_base`).
//! Before the base only some versions stay: for each robot the last version
//! of each period, its version at the base, and the versions whose delta
//! carried an alignment decision (their delta rows stay, and with them the
//! node and edge rows alive at them); every other delta row, node and edge
//! version row that ended by the base, saved map and view before it, and
//! change up to it goes. A start loads a saved map at or after the base
//! and replays what follows; a look back before the base is refused.
//!
//! The compaction itself is the SQLite store's (`sqlite/compact.rs`).

use std::time::Duration;

/// The compacted history's base.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HistoryBase {
    /// The saved map's ingest order.
    pub order: i64,
    /// The digest of every delta up to it.
    pub digest: [u8; 32],
    /// The latest time its deltas were received: a look back before it is refused.
    pub received_by: String,
    /// The base before it while the rows up to it are still being deleted
    /// (None once they are gone): the next compaction finishes from there.
    pub sweeping_from: Option<i64>,
}

/// What one compaction did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Compaction {
    /// The new base's ingest order.
    pub base: i64,
    /// Delta rows removed.
    pub deltas: u64,
    /// Node and edge version rows removed.
    pub versions: u64,
    /// Saved maps, views and changes removed.
    pub timeline: u64,
    /// The longest transaction, ms: what a commit may have waited.
    pub longest_ms: f64,
    /// What the longest transaction deleted (a table's name).
    pub longest_in: &'static str,
}

// SQLite's busy handler (sqliteDefaultBusyCallback, behind busy_timeout)
// polls a taken lock after sleeping 1, 2, 5, 10, 15, 20, 25, 25, 25, 50,
// 50, 100 ms; these are the sums before each sleep.
const BUSY_SLEEPS_MS: [(f64, u64); 12] = [
    (0.0, 1),
    (1.0, 2),
    (3.0, 5),
    (8.0, 10),
    (18.0, 15),
    (33.0, 20),
    (53.0, 25),
    (78.0, 25),
    (103.0, 25),
    (128.0, 50),
    (178.0, 50),
    (228.0, 100),
];

/// How long compaction waits after a transaction that held the write lock
/// `held_ms`, before it takes the lock again: a commit that began to wait
/// during it sleeps at most that long before it polls again (SQLite keeps
/// no queue of waiters), so it gets the lock first. Without the pause the
/// next window could take the lock back at once, and a commit wait
/// through several.
pub fn pause_after(held_ms: f64) -> Duration {
    // A waiter has waited at most twice the hold: this one and the wait
    // for the holder before it, which was a commit or a window as long.
    let waited = 2.0 * held_ms;
    let sleep = BUSY_SLEEPS_MS
        .iter()
        .rev()
        .find(|(before, _)| *before <= waited)
        .map_or(1, |(_, ms)| *ms);
    Duration::from_millis(sleep + 1)
}

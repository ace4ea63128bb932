//! Edit stamps: a number taken whenever a part of the team map (a robot's
//! state, a chunk of the global map) can have changed, so that a save can
//! leave out a part saved before with the stamp it still has.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};

/// A stamp never handed out before, in this process or (from a random
/// start) in any other one whose stamps a database may hold.
pub(crate) fn next_edit() -> u64 {
    static NEXT: OnceLock<AtomicU64> = OnceLock::new();
    NEXT.get_or_init(|| AtomicU64::new(rand::random::<u64>() >> 1))
        .fetch_add(1, Ordering::Relaxed)
}

//! Looking back at the map without a rebuild: every delta is stored with the
//! change it made to the global map (what watchers are sent), and now and
//! then with the whole map as it then stood (a view; `store::timeline`).
//! The map at a past time is the newest view by then plus the changes
//! after it.
//!
//! A view is due once the changes since the last one hold [`VIEW_EVERY`]
//! times as many records (a node or an edge each) as a view of the map
//! would (at least [`MIN_RECORDS`]), and with the first delta after a start
//! or a rebuild: a look back then reads at most about that many maps' worth
//! of changes beside one view, and the views take about `1 / VIEW_EVERY` of
//! the space the changes do, whatever the map's size.

use std::time::SystemTime;

use cograph_core::wire::api::{MapChange, MapView};

use super::{MapService, State};
use crate::error::ServiceError;

/// Records (nodes upserted or removed, edges in or out) the changes since
/// the last view hold, per record of a view (a node or an edge of the map),
/// when the next view is due.
pub const VIEW_EVERY: usize = 4;

/// The fewest records since the last view when one is due (a small map
/// would otherwise take a view with nearly every delta).
pub const MIN_RECORDS: usize = 1024;

/// The records a change holds.
pub(super) fn records(change: &MapChange) -> usize {
    change.upserted.len()
        + change.removed.len()
        + change.added_edges.len()
        + change.removed_edges.len()
}

/// Whether the map in `state` is due to be stored whole as a view.
pub(super) fn view_due(state: &State) -> bool {
    let map = state.team.map();
    due(state.since_view, map.len() + map.edge_count())
}

// The rule: `since` records since the last view, a view of the map holding
// `records`.
fn due(since: usize, records: usize) -> bool {
    since >= (VIEW_EVERY * records).max(MIN_RECORDS)
}

impl MapService {
    /// The global map (no features) as the deltas received by `until` left
    /// it, read from the timeline; None when the timeline cannot tell (a
    /// span stored before it existed), and the caller rebuilds instead.
    pub(super) async fn timeline_map(
        &self,
        until: SystemTime,
    ) -> Result<Option<MapView>, ServiceError> {
        let Some(rows) = self.inner.store.timeline(until).await? else {
            return Ok(None);
        };
        // A view of a large map is megabytes to decode: off the async threads.
        let map = tokio::task::spawn_blocking(move || rows.fold())
            .await
            .map_err(|e| ServiceError::Internal(format!("the timeline task: {e}")))??;
        Ok(Some(map))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_is_due_after_as_many_records_as_a_view_holds() {
        // A small map: after MIN_RECORDS.
        assert!(!due(MIN_RECORDS - 1, 10));
        assert!(due(MIN_RECORDS, 10));
        // A large one: after VIEW_EVERY records per record of a view.
        let records = 100_000;
        assert!(!due(VIEW_EVERY * records - 1, records));
        assert!(due(VIEW_EVERY * records, records));
        // After a start: at once.
        assert!(due(usize::MAX, records));
    }
}

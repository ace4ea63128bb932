//! Saving the team map (snapshots): the writer saves it every
//! `snapshot_every` deltas with the robots' facts as of the delta it
//! follows, and the committer stores it a few parts a batch
//! ([`SaveAhead`]: in the transaction of that delta and those after it, its
//! rows with the last parts), so that no one commit carries the whole map;
//! [`MapService::close`] saves it once more after the last delta; so does
//! a writer idle for `snapshot_idle_ms` ([`MapService::save_when_idle`]),
//! stored by the committer after the batches before it, whole, in a
//! transaction of its own (the save being stored first finished). A piece
//! (a robot, a chunk of the global map's ids) with the edit stamp the
//! newest stored save holds for it is left out of the save (neither
//! serialised nor stored again: a large robot that sent nothing since, or
//! the part of a large map nobody mapped since, costs nothing); the
//! committer records the stamps once the save is stored. [`super::replay`] loads the latest one back.

use std::collections::BTreeMap;

use cograph_core::graph::RobotName;
use cograph_core::merge::SnapshotError;

use super::{MapService, RobotMeta, State};
use crate::config::ServiceConfig;
use crate::store::{PARTS_A_BATCH, SaveAfter, SaveStep, SnapshotWrite};

/// A saved map the committer is storing a few parts a batch, after the
/// stored delta `order`; readable once its rows are stored with its last
/// parts.
pub(super) struct SaveAhead {
    /// The map's generation it was saved in: after a rebuild it is dropped
    /// (the next save deletes its parts), as its edit stamps are not the
    /// rebuilt map's.
    pub generation: u64,
    order: i64,
    save: SnapshotWrite,
    stored: usize,
    parts: usize,
}

/// The steps of saved maps that a batch's transaction stores: the parts
/// of `ahead` due ([`PARTS_A_BATCH`]; all that are left when the batch
/// begins another, so that one is stored at a time), then each save the
/// batch took (`taken`: its index in the batch), the last a first step and
/// any before it whole.
pub(super) fn steps<'a>(
    ahead: Option<&'a SaveAhead>,
    taken: &[(usize, &'a SnapshotWrite)],
) -> Vec<SaveStep<'a>> {
    let mut out = Vec::new();
    if let Some(a) = ahead {
        let end = if taken.is_empty() {
            (a.stored + PARTS_A_BATCH).min(a.parts)
        } else {
            a.parts
        };
        out.push(SaveStep {
            save: &a.save,
            after: SaveAfter::Stored(a.order),
            parts: a.stored..end,
            finish: end == a.parts,
        });
    }
    for (k, &(i, w)) in taken.iter().enumerate() {
        let parts = w.parts();
        let end = if k + 1 == taken.len() {
            PARTS_A_BATCH.min(parts)
        } else {
            parts
        };
        out.push(SaveStep {
            save: w,
            after: SaveAfter::InBatch(i),
            parts: 0..end,
            finish: end == parts,
        });
    }
    out
}

/// After `steps` (of [`steps`]) were stored with a batch whose deltas took
/// `orders`: the saves they finished, noted as stored in `state`, and the
/// one left to store, as `ahead` then holds it (`take` gives the save
/// taken at a batch index, moved out of the batch).
pub(super) fn after_steps(
    state: &mut State,
    ahead: &mut Option<SaveAhead>,
    generation: u64,
    orders: &[i64],
    mut take: impl FnMut(usize) -> Option<SnapshotWrite>,
    steps: &[(SaveAfter, std::ops::Range<usize>, bool)],
) {
    for &(after, ref parts, finish) in steps {
        match after {
            SaveAfter::Stored(_) => {
                if let Some(a) = ahead.as_mut() {
                    a.stored = parts.end;
                }
                if finish && let Some(a) = ahead.take() {
                    stored(state, &a.save);
                }
            }
            SaveAfter::InBatch(i) => {
                let (Some(save), Some(&order)) = (take(i), orders.get(i)) else {
                    continue;
                };
                if finish {
                    stored(state, &save);
                } else {
                    let parts_total = save.parts();
                    *ahead = Some(SaveAhead {
                        generation,
                        order,
                        save,
                        stored: parts.end,
                        parts: parts_total,
                    });
                }
            }
        }
    }
}

/// Whether the map in `state` is due to be saved: `snapshot_every` deltas
/// since the last save, and `snapshot_min_ms` since the writer last saved
/// it (at once for the first save after the map was built).
pub(super) fn due(config: &ServiceConfig, state: &State) -> bool {
    let min = std::time::Duration::from_millis(config.snapshot_min_ms);
    config.snapshot_every > 0
        && state.since_snapshot >= config.snapshot_every
        && state.saved_at.is_none_or(|at| at.elapsed() >= min)
}

/// Notes that the writer is taking a save of the map now: the next is due
/// `snapshot_every` deltas and `snapshot_min_ms` later (after as many more
/// if this one fails).
pub(super) fn taken(state: &mut State) {
    state.since_snapshot = 0;
    state.saved_at = Some(std::time::Instant::now());
}

/// The map in `state`, saved, to be stored.
pub(super) fn save(config: &ServiceConfig, state: &State) -> Result<SnapshotWrite, SnapshotError> {
    let started = std::time::Instant::now();
    let saved = &state.saved_edits;
    let bytes = state
        .team
        .save_leaving_out(|key, edit| saved.get(key) == Some(&edit))?;
    tracing::debug!(
        bytes = bytes.len(),
        left_out = bytes
            .pieces()
            .iter()
            .filter(|p| p.bytes().is_none())
            .count(),
        ms = started.elapsed().as_secs_f64() * 1e3,
        "saved the map"
    );
    Ok(SnapshotWrite {
        basis: state.team.basis(),
        bytes,
        digest: state.digest,
        keep: config.snapshot_keep,
        spaced_secs: super::retention::snapshot_spacing(config),
        robots: save_meta(&state.meta),
    })
}

/// Notes the pieces' edit stamps in `w` as stored (its batch committed).
pub(super) fn stored(state: &mut State, w: &SnapshotWrite) {
    for piece in w.bytes.pieces() {
        if let Some(key) = piece.key() {
            state.saved_edits.insert(key.clone(), piece.edit());
        }
    }
}

/// The robots' facts as a snapshot keeps them.
fn save_meta(meta: &BTreeMap<RobotName, RobotMeta>) -> String {
    let by_name: BTreeMap<&str, &RobotMeta> = meta.iter().map(|(r, m)| (r.as_str(), m)).collect();
    // Strings, numbers and maps of them: nothing serde_json can refuse.
    serde_json::to_string(&by_name).unwrap_or_default()
}

/// The robots' facts a snapshot kept (None: not kept, or unreadable).
pub(super) fn load_meta(saved: &str) -> Option<BTreeMap<RobotName, RobotMeta>> {
    let by_name: BTreeMap<String, RobotMeta> = serde_json::from_str(saved).ok()?;
    by_name
        .into_iter()
        .map(|(r, m)| Some((RobotName::new(r).ok()?, m)))
        .collect()
}

impl MapService {
    // Whether saving the map is on and this instance may store it now (not
    // when the map and the database may be apart, the disk is full, or
    // another instance writes).
    fn may_save(&self) -> bool {
        self.inner.config.snapshot_every > 0
            && self.writes_stopped().is_none()
            && self.disk_full().is_none()
            && !self.is_standby()
    }

    /// The map saved because the writer has been idle for
    /// `snapshot_idle_ms` since a delta no save holds, with the map's
    /// generation; None when nothing changed or the service may not save
    /// now. The committer stores it after the batches before it
    /// ([`Self::store_idle_save`]).
    pub(super) async fn save_when_idle(&self) -> Option<(u64, SnapshotWrite)> {
        let inner = &self.inner;
        if !self.may_save() {
            return None;
        }
        // Read before the lock: a rebuild after it makes this save stale.
        let generation = inner.generation.load(std::sync::atomic::Ordering::SeqCst);
        let mut state = inner.state.write().await;
        if state.since_snapshot == 0 {
            return None;
        }
        taken(&mut state);
        // Under the read lock: queries go on meanwhile.
        let state = state.downgrade();
        match save(&inner.config, &state) {
            Ok(w) => Some((generation, w)),
            Err(e) => {
                tracing::warn!("saving the map failed: {e}");
                None
            }
        }
    }

    /// Stores a map saved while idle, as the map after the last stored
    /// delta (every batch before it is stored), unless the map was rebuilt
    /// since `generation`. A failure loses nothing: the deltas are stored,
    /// and the next save holds them.
    pub(super) async fn store_idle_save(&self, generation: u64, w: &SnapshotWrite) {
        let inner = &self.inner;
        let current = || inner.generation.load(std::sync::atomic::Ordering::SeqCst);
        if generation != current() {
            return;
        }
        let started = std::time::Instant::now();
        match inner.store.save_snapshot(w).await {
            Ok(stored) => {
                let mut state = inner.state.write().await;
                if stored && generation == current() {
                    self::stored(&mut state, w);
                }
                tracing::debug!(
                    ms = started.elapsed().as_secs_f64() * 1e3,
                    "stored the map saved while idle"
                );
            }
            Err(e) => {
                self.note_write_failure(&e);
                tracing::warn!("storing the map saved while idle failed: {e}");
            }
        }
    }

    /// Stores what is left of `ahead` in a transaction of its own (before
    /// an idle save, and once the last batch is stored). A failure loses
    /// nothing: the deltas are stored, and the next save holds them.
    pub(super) async fn finish_ahead(&self, ahead: &mut Option<SaveAhead>) {
        let inner = &self.inner;
        let current = || inner.generation.load(std::sync::atomic::Ordering::SeqCst);
        let Some(a) = ahead.take() else {
            return;
        };
        if a.generation != current() {
            return;
        }
        let step = SaveStep {
            save: &a.save,
            after: SaveAfter::Stored(a.order),
            parts: a.stored..a.parts,
            finish: true,
        };
        match inner.store.write_save_step(&step).await {
            Ok(()) => {
                let mut state = inner.state.write().await;
                if a.generation == current() {
                    stored(&mut state, &a.save);
                }
            }
            Err(e) => {
                self.note_write_failure(&e);
                tracing::warn!("storing the rest of a saved map failed: {e}");
            }
        }
    }

    // At shutdown, once every delta is stored: saves the map after the last
    // one (unless it is saved already, the map and the database may be
    // apart, or another instance writes), so the next start loads it
    // instead of replaying.
    pub(super) async fn save_at_close(&self) {
        let inner = &self.inner;
        if !self.may_save() {
            return;
        }
        let state = inner.state.read().await;
        if state.since_snapshot == 0 {
            return;
        }
        let saved = match save(&inner.config, &state) {
            Ok(w) => inner
                .store
                .save_snapshot(&w)
                .await
                .map_err(|e| e.to_string()),
            Err(e) => Err(e.to_string()),
        };
        match saved {
            Ok(true) => tracing::info!("saved the map for the next start"),
            Ok(false) => {}
            // The next start replays more deltas; nothing is lost.
            Err(e) => tracing::warn!("saving the map at shutdown failed: {e}"),
        }
    }
}

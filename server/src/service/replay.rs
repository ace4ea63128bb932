//! The map rebuilt from the database, at start, for time travel (`?at=`)
//! with features or a query (without features the map is read from the
//! timeline, `super::timeline`), and after a failed write: the latest saved
//! map that holds only deltas received by then (a snapshot, checked against
//! the deltas stored; one of another basis or that fails its checks is
//! passed over), then the stored deltas after it replayed in their order of
//! acceptance with the decisions taken when they arrived (no new search),
//! up to the first one received after that time.
//!
//! The history is read a chunk of [`LOAD_CHUNK`] deltas at a time, and each
//! chunk is replayed on a blocking thread while the next is read, so memory
//! holds the map and one chunk's rows (not every row at once), and reading
//! and replaying use both cores.
//!
//! A map loaded from a snapshot equals the replay of every delta before it,
//! global ids included, and also keeps what a replay cannot know: each
//! pending robot's latest failed search (`last_attempt`).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::SystemTime;

use cograph_core::codec::{FeatureCodec, TierCounts};
use cograph_core::graph::{Feature, RobotName};
use cograph_core::merge::{AlignMode, TeamMap};

use super::{CodecRegistry, RobotMeta, StartError, State, codecs};
use crate::config::ServiceConfig;
use crate::store::{LOAD_CHUNK, Store, StoreError, StoredDelta, digest_step};

/// Which saved map a rebuild starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum StartFrom {
    /// The newest usable one (a start, a look back).
    Newest,
    /// The oldest usable one (a restore's check: as much replayed as can be).
    Oldest,
}

/// The state the stored deltas received by `until` (every one, for None)
/// add up to.
pub(super) async fn rebuild(
    config: &ServiceConfig,
    codecs: &CodecRegistry,
    store: &Store,
    until: Option<SystemTime>,
) -> Result<State, StartError> {
    rebuild_from(config, codecs, store, until, StartFrom::Newest).await
}

/// [`rebuild`] from the saved map `from` picks. Where the history was
/// compacted (retention), a rebuild must start from a saved map at or
/// after its base: the deltas before it are gone.
pub(super) async fn rebuild_from(
    config: &ServiceConfig,
    codecs: &CodecRegistry,
    store: &Store,
    until: Option<SystemTime>,
    from: StartFrom,
) -> Result<State, StartError> {
    let matching = codecs
        .learned(&config.matching_codec)
        .cloned()
        .ok_or_else(|| {
            StartError::UnknownMatchingCodec(config.matching_codec.clone(), String::new())
        })?;
    let started = std::time::Instant::now();
    let empty = TeamMap::with_matching_codec(config.merge.clone(), matching.clone());
    let base = store.history_base().await?;
    let (start, after) =
        match saved_map(config, codecs, &empty.basis(), matching, store, until, from).await? {
            Some(loaded) => loaded,
            None if let Some(b) = base => {
                return Err(StartError::Replay(format!(
                    "the history up to delta {} (received by {}) was compacted into a saved \
                     map, and no saved map from then on loads in this build (another saved \
                     form, build or configuration): start the release that wrote it, or \
                     restore a backup",
                    b.order, b.received_by
                )));
            }
            None => (
                State {
                    team: empty,
                    meta: BTreeMap::new(),
                    change_seq: 0,
                    since_snapshot: 0,
                    saved_at: None,
                    digest: [0; 32],
                    since_view: usize::MAX,
                    order: 0,
                    saved_edits: BTreeMap::new(),
                },
                0,
            ),
        };
    let mut state = Some(start);
    let codecs = Arc::new(codecs.clone());
    // The chunk being replayed; it hands the state back when done.
    let mut replaying: Option<tokio::task::JoinHandle<Result<State, StartError>>> = None;
    let mut history = store.history(LOAD_CHUNK, until, after).await?;
    loop {
        // Read the next chunk while the one before replays.
        let next = history.next_chunk().await?;
        if let Some(h) = replaying.take() {
            let done = h
                .await
                .map_err(|e| StartError::Replay(format!("the replay task: {e}")))??;
            state = Some(done);
        }
        let mut current = state
            .take()
            .ok_or_else(|| StartError::Replay("the replay lost its state".into()))?;
        let Some(chunk) = next else {
            history.close().await?;
            tracing::info!(
                snapshot = after,
                replayed = current.since_snapshot,
                ms = started.elapsed().as_secs_f64() * 1e3,
                "rebuilt the map"
            );
            return Ok(current);
        };
        let codecs = codecs.clone();
        replaying = Some(tokio::task::spawn_blocking(move || {
            replay_into(&mut current, &codecs, chunk, None)?;
            Ok(current)
        }));
    }
}

// The newest snapshot that holds only deltas received by `until`, was made
// under `basis` and passes its checks, as a state, with the ingest order of
// its last delta; None when there is none (or snapshots are off).
async fn saved_map(
    config: &ServiceConfig,
    codecs: &CodecRegistry,
    basis: &str,
    matching: FeatureCodec,
    store: &Store,
    until: Option<SystemTime>,
    from: StartFrom,
) -> Result<Option<(State, i64)>, StartError> {
    if config.snapshot_every == 0 {
        return Ok(None);
    }
    let mut saved = store.snapshots(until).await?;
    if from == StartFrom::Oldest {
        saved.reverse();
    }
    for info in saved {
        if info.basis != basis {
            tracing::info!(
                snapshot = info.order,
                "a saved map made under another build or configuration; not used"
            );
            continue;
        }
        let t0 = std::time::Instant::now();
        let (bytes, digest) = match store.read_snapshot(info.order).await {
            Ok(b) => b,
            Err(StoreError::Corrupt(why)) => {
                tracing::warn!("a saved map is not used: {why}");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let read = t0.elapsed();
        let (merge, codec) = (config.merge.clone(), matching.clone());
        let loaded = tokio::task::spawn_blocking(move || TeamMap::load(merge, Some(codec), &bytes))
            .await
            .map_err(|e| StartError::Replay(format!("loading a saved map: {e}")))?;
        let team = match loaded {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!(snapshot = info.order, "a saved map is not used: {e}");
                continue;
            }
        };
        let loaded = t0.elapsed();
        let meta = match info.robots.as_deref().and_then(super::snapshot::load_meta) {
            Some(meta) => meta,
            None => robot_totals(store, codecs, info.order).await?,
        };
        tracing::debug!(
            snapshot = info.order,
            bytes = info.size,
            read_ms = read.as_secs_f64() * 1e3,
            load_ms = (loaded - read).as_secs_f64() * 1e3,
            robots_ms = (t0.elapsed() - loaded).as_secs_f64() * 1e3,
            "loaded the saved map"
        );
        let state = State {
            team,
            meta,
            change_seq: 0,
            since_snapshot: 0,
            saved_at: None,
            digest,
            since_view: usize::MAX,
            order: info.order,
            saved_edits: BTreeMap::new(),
        };
        return Ok(Some((state, info.order)));
    }
    Ok(None)
}

// Each robot's facts totalled over the stored deltas up to `order` (for a
// snapshot made before they were saved with it).
async fn robot_totals(
    store: &Store,
    codecs: &CodecRegistry,
    order: i64,
) -> Result<BTreeMap<RobotName, RobotMeta>, StartError> {
    let mut meta = BTreeMap::new();
    for t in store.robot_totals(order).await? {
        let robot = RobotName::new(t.robot.clone())
            .map_err(|_| StoreError::Corrupt(format!("robot name {:?}", t.robot)))?;
        let mut m = RobotMeta {
            bytes_received: t.bytes,
            codec: t.codec,
            ..RobotMeta::default()
        };
        for (codec, len, n) in &t.tiers {
            m.count(codecs, codec.as_deref(), &TierCounts::from([(*len, *n)]));
        }
        meta.insert(robot, m);
    }
    Ok(meta)
}

/// Applies `deltas` (stored, in order) with their stored decisions; with
/// `changes`, each delta's change to the global map goes there (a standby
/// announces them as the writer did).
pub(super) fn replay_into(
    state: &mut State,
    codecs: &CodecRegistry,
    deltas: Vec<StoredDelta>,
    mut changes: Option<&mut Vec<cograph_core::wire::api::MapChange>>,
) -> Result<(), StartError> {
    for mut d in deltas {
        let sent: Vec<Option<Vec<i8>>> = d
            .delta
            .nodes
            .iter()
            .map(|n| n.feature.code().map(<[i8]>::to_vec))
            .collect();
        let counts = std::mem::take(&mut d.tier_counts);
        let ladder = d.codec.as_deref().and_then(|id| codecs.get(id));
        let anchors = codecs::anchors(ladder, &d.delta.nodes, &sent);
        decode_stored(codecs, &mut d)?;
        let outcome = state
            .team
            .apply_anchored(&d.delta, AlignMode::Replay(d.decisions), &anchors)
            .map_err(|e| {
                StartError::Replay(format!("{} seq {}: {e}", d.delta.robot, d.delta.seq))
            })?;
        if let Some(out) = changes.as_deref_mut() {
            out.extend(super::views::map_change(state.team.map(), &outcome.changes));
        }
        state.meta.entry(d.delta.robot.clone()).or_default().record(
            codecs,
            d.bytes,
            d.codec.as_deref(),
            &counts,
        );
        state.since_snapshot += 1;
        state.digest = digest_step(state.digest, &d.content_hash);
        state.order = d.order;
    }
    Ok(())
}

// Decodes the codes of a stored delta's coded nodes with its codec, as they
// were decoded when it arrived.
fn decode_stored(codecs: &CodecRegistry, d: &mut StoredDelta) -> Result<(), StartError> {
    let coded = d
        .delta
        .nodes
        .iter()
        .any(|n| matches!(n.feature, Feature::Code(_)));
    if !coded {
        return Ok(());
    }
    let what = format!("{} seq {}", d.delta.robot, d.delta.seq);
    let codec = d
        .codec
        .as_deref()
        .and_then(|id| codecs.get(id))
        .ok_or_else(|| StartError::Replay(format!("{what}: coded nodes and no known codec")))?;
    codecs::decode_nodes(codec, &mut d.delta)
        .map_err(|e| StartError::Replay(format!("{what}: {e}")))
}

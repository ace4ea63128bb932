//! The map rebuilt from the database: the stored deltas replayed in their
//! order of acceptance with the decisions taken when they arrived (no new
//! search), at start, for time travel (`?at=`), and after a failed write.
//!
//! The history is read a chunk of [`LOAD_CHUNK`] deltas at a time, and each
//! chunk is replayed on a blocking thread while the next is read, so memory
//! holds the map and one chunk's rows (not every row at once), and reading
//! and replaying use both cores.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::SystemTime;

use cograph_core::merge::{AlignMode, TeamMap};

use super::{CodecRegistry, RobotMeta, StartError, State, codecs};
use crate::config::ServiceConfig;
use crate::store::{LOAD_CHUNK, Store, StoredDelta};

/// The state the stored deltas received by `until` (every one, for None)
/// add up to.
pub(super) async fn rebuild(
    config: &ServiceConfig,
    codecs: &CodecRegistry,
    store: &Store,
    until: Option<SystemTime>,
) -> Result<State, StartError> {
    let matching = codecs.get(&config.matching_codec).cloned().ok_or_else(|| {
        StartError::UnknownMatchingCodec(config.matching_codec.clone(), String::new())
    })?;
    let mut state = Some(State {
        team: TeamMap::with_matching_codec(config.merge.clone(), matching),
        meta: BTreeMap::new(),
        change_seq: 0,
    });
    let codecs = Arc::new(codecs.clone());
    // The chunk being replayed; it hands the state back when done.
    let mut replaying: Option<tokio::task::JoinHandle<Result<State, StartError>>> = None;
    let mut history = store.history(LOAD_CHUNK, until).await?;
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
            return Ok(current);
        };
        let codecs = codecs.clone();
        replaying = Some(tokio::task::spawn_blocking(move || {
            replay_into(&mut current, &codecs, chunk)?;
            Ok(current)
        }));
    }
}

// Applies `deltas`, in order, with their stored decisions.
fn replay_into(
    state: &mut State,
    codecs: &CodecRegistry,
    deltas: Vec<StoredDelta>,
) -> Result<(), StartError> {
    for mut d in deltas {
        decode_stored(codecs, &mut d)?;
        state
            .team
            .apply(&d.delta, AlignMode::Replay(d.decisions))
            .map_err(|e| {
                StartError::Replay(format!("{} seq {}: {e}", d.delta.robot, d.delta.seq))
            })?;
        let m: &mut RobotMeta = state.meta.entry(d.delta.robot.clone()).or_default();
        m.bytes_received += d.bytes;
        if d.codec.is_some() {
            m.codec = d.codec;
        }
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
        .any(|n| matches!(n.feature, cograph_core::graph::Feature::Code(_)));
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

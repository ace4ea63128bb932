//! [`CodecRegistry`]: the ladders the service decodes, by id.

use std::collections::BTreeMap;

use cograph_core::codec::{CodecError, CodecLadder, FeatureCodec, Tier};
use cograph_core::graph::{Feature, GraphDelta, Node};
use cograph_core::merge::Anchors;
use cograph_core::shipped;

/// Replaces the code of every coded node of `delta` with the feature the
/// ladder's tier of that code length decodes it to, each tier in one batch:
/// how a delta is decoded on ingest and again on replay.
pub fn decode_nodes(ladder: &CodecLadder, delta: &mut GraphDelta) -> Result<(), CodecError> {
    let coded: Vec<usize> = (0..delta.nodes.len())
        .filter(|&i| matches!(delta.nodes[i].feature, Feature::Code(_)))
        .collect();
    if coded.is_empty() {
        return Ok(());
    }
    let codes: Vec<&[i8]> = coded
        .iter()
        .map(|&i| match &delta.nodes[i].feature {
            Feature::Code(code) => code.as_slice(),
            Feature::Dense(_) | Feature::Quantized(_) => &[],
        })
        .collect();
    let decoded = ladder.decode_codes(ladder.tag(), &codes)?;
    for (&i, f) in coded.iter().zip(decoded) {
        delta.nodes[i].feature = Feature::Dense(f);
    }
    Ok(())
}

/// A delta and its codes as they came: the delta with every coded node
/// decoded under `ladder` (the one its codec names; None: it names none),
/// and per node the code it came as. What an upload is decoded to before
/// the writer takes it (`cogctl bench merge` times the same).
#[allow(clippy::type_complexity)]
pub fn decode_delta(
    ladder: Option<&CodecLadder>,
    delta: &GraphDelta,
) -> Result<(GraphDelta, Vec<Option<Vec<i8>>>), CodecError> {
    let mut dense = delta.clone();
    if let Some(l) = ladder {
        decode_nodes(l, &mut dense)?;
    }
    let codes = delta
        .nodes
        .iter()
        .map(|n| n.feature.code().map(<[i8]>::to_vec))
        .collect();
    Ok((dense, codes))
}

/// The first-tier codes the coded nodes of a delta carried (`codes`: each
/// node's code as sent, in `nodes` order) under `ladder`: what the merge
/// compares those nodes by. Used on ingest and again on replay, so both
/// decide alike.
pub fn anchors(ladder: Option<&CodecLadder>, nodes: &[Node], codes: &[Option<Vec<i8>>]) -> Anchors {
    let Some(ladder) = ladder else {
        return Anchors::default();
    };
    let codes = nodes
        .iter()
        .zip(codes)
        .filter_map(|(n, c)| Some((n.id, ladder.anchor_of(c.as_deref()?)?.to_vec())))
        .collect();
    Anchors {
        codec: Some(ladder.tiers()[0].tag().clone()),
        codes,
    }
}

/// Ladders by id: the shipped ones, each learned codec also as a ladder of
/// its own (what deltas made before ladders name).
#[derive(Clone, Debug)]
pub struct CodecRegistry {
    ladders: BTreeMap<String, CodecLadder>,
}

impl CodecRegistry {
    /// The ladders and codecs shipped in `data/codecs/`.
    pub fn shipped() -> Result<Self, CodecError> {
        let mut ladders = BTreeMap::new();
        for id in shipped::ladder_ids() {
            if let Some(l) = shipped::ladder(id) {
                ladders.insert(id.to_owned(), l?);
            }
        }
        Ok(Self { ladders })
    }

    /// The ladder `id`.
    pub fn get(&self, id: &str) -> Option<&CodecLadder> {
        self.ladders.get(id)
    }

    /// The learned codec `id`, for the merge's matching space.
    pub fn learned(&self, id: &str) -> Option<&FeatureCodec> {
        self.ladders.get(id)?.tiers().iter().find_map(|t| match t {
            Tier::Learned(c) if c.id() == id => Some(c),
            _ => None,
        })
    }

    /// All ladders by id.
    pub fn iter(&self) -> impl Iterator<Item = &CodecLadder> {
        self.ladders.values()
    }

    /// Known ids, for error messages.
    pub fn ids(&self) -> Vec<&str> {
        self.ladders.keys().map(String::as_str).collect()
    }

    /// The name of what made a code of `len` bytes under ladder `codec`: the
    /// tier's id; `raw` for 0 (a raw node); `{len} B` when the ladder is
    /// unknown.
    pub fn tier_name(&self, codec: Option<&str>, len: usize) -> String {
        if len == 0 {
            return "raw".into();
        }
        codec
            .and_then(|c| self.get(c))
            .and_then(|l| l.tier_of_len(len).map(|t| l.tiers()[t].tag().id.clone()))
            .unwrap_or_else(|| format!("{len} B"))
    }
}

//! [`CodecRegistry`]: the codecs the service decodes, by id.

use std::collections::BTreeMap;

use cograph_core::codec::{CodecError, FeatureCodec};
use cograph_core::graph::{Feature, GraphDelta};
use cograph_core::shipped;

/// Replaces the code of every coded node of `delta` with the feature `codec`
/// decodes it to, all in one batch: how a delta is decoded on ingest and
/// again on replay.
pub fn decode_nodes(codec: &FeatureCodec, delta: &mut GraphDelta) -> Result<(), CodecError> {
    let coded: Vec<usize> = (0..delta.nodes.len())
        .filter(|&i| matches!(delta.nodes[i].feature, Feature::Code(_)))
        .collect();
    if coded.is_empty() {
        return Ok(());
    }
    let flat: Vec<i8> = coded
        .iter()
        .flat_map(|&i| match &delta.nodes[i].feature {
            Feature::Code(code) => code.clone(),
            Feature::Dense(_) => Vec::new(),
        })
        .collect();
    let decoded = codec.decode_batch(codec.tag(), &flat, coded.len())?;
    let dim = codec.dim();
    for (k, &i) in coded.iter().enumerate() {
        delta.nodes[i].feature = Feature::Dense(decoded[k * dim..(k + 1) * dim].to_vec());
    }
    Ok(())
}

/// Codecs by id: the shipped ones.
#[derive(Clone, Debug)]
pub struct CodecRegistry {
    codecs: BTreeMap<String, FeatureCodec>,
}

impl CodecRegistry {
    /// The codecs shipped in `data/codecs/`.
    pub fn shipped() -> Result<Self, cograph_core::codec::CodecError> {
        let mut codecs = BTreeMap::new();
        for (id, bytes) in shipped::CODECS {
            codecs.insert((*id).to_owned(), FeatureCodec::from_bytes(bytes)?);
        }
        Ok(Self { codecs })
    }

    /// The codec `id`.
    pub fn get(&self, id: &str) -> Option<&FeatureCodec> {
        self.codecs.get(id)
    }

    /// All codecs by id.
    pub fn iter(&self) -> impl Iterator<Item = &FeatureCodec> {
        self.codecs.values()
    }

    /// Known ids, for error messages.
    pub fn ids(&self) -> Vec<&str> {
        self.codecs.keys().map(String::as_str).collect()
    }
}

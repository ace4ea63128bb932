//! What the repository ships in `data/`, built into the crate at compile
//! time (so no file is read at run time): the trained codecs, the label
//! vocabulary and the embedding table itself.

use crate::codec::{CodecError, CodecLadder, FeatureCodec, Tier, TransformBasis};
use crate::table::EmbeddingTable;
use crate::vocabulary::LabelVocabulary;

/// The default learned codec: indoor classes, k = 3. The merge compares
/// features in its space (the service's matching codec).
pub const DEFAULT_CODEC: &str = "minilm-indoor-k3";

/// The default ladder robots send with: the 3-number code, then the transform
/// tiers of 16 to 128 bytes, then raw.
pub const DEFAULT_LADDER: &str = "minilm-indoor-ladder";

/// Shipped transform bases: id and safetensors file contents. A basis with
/// id `B` gives the tiers `B-16`, `B-32`, ... (one per byte budget it lists).
pub const TRANSFORMS: &[(&str, &[u8])] = &[(
    "minilm-wpca",
    include_bytes!("../../data/codecs/minilm-wpca.safetensors"),
)];

/// Shipped ladders: id and the ids of their tiers, cheapest first. Every
/// shipped ladder is anchored (see [`CodecLadder`]).
pub const LADDERS: &[(&str, &[&str])] = &[(
    "minilm-indoor-ladder",
    &[
        "minilm-indoor-k3",
        "minilm-wpca-16",
        "minilm-wpca-32",
        "minilm-wpca-64",
        "minilm-wpca-128",
    ],
)];

/// Shipped codecs: id and safetensors file contents.
pub const CODECS: &[(&str, &[u8])] = &[
    (
        "minilm-indoor-k3",
        include_bytes!("../../data/codecs/minilm-indoor-k3.safetensors"),
    ),
    (
        "minilm-general-k3",
        include_bytes!("../../data/codecs/minilm-general-k3.safetensors"),
    ),
    (
        "minilm-other-k3",
        include_bytes!("../../data/codecs/minilm-other-k3.safetensors"),
    ),
];

/// `vocab.json` of the shipped embedding table: its class names, in order,
/// are the team's label vocabulary.
pub const VOCAB_JSON: &str = include_str!("../../data/embeddings/vocab.json");

/// `rows.tsv` of the shipped embedding table.
pub const ROWS_TSV: &str = include_str!("../../data/embeddings/rows.tsv");

/// `embeddings.f32` of the shipped embedding table.
pub const EMBEDDINGS_F32: &[u8] = include_bytes!("../../data/embeddings/embeddings.f32");

/// The shipped table's feature dimension (from `vocab.json`, without
/// parsing the table's rows and embeddings).
pub fn feature_dim() -> usize {
    #[derive(serde::Deserialize)]
    struct Model {
        dim: usize,
    }
    #[derive(serde::Deserialize)]
    struct Vocab {
        model: Model,
    }
    // The file is part of the crate and checked by the tests, so it parses.
    serde_json::from_str::<Vocab>(VOCAB_JSON)
        .expect("shipped vocab.json has model.dim")
        .model
        .dim
}

/// The shipped embedding table (parsed on each call: callers keep it).
pub fn table() -> EmbeddingTable {
    // The files are part of the crate and checked by the tests, so they parse.
    EmbeddingTable::parse(ROWS_TSV, VOCAB_JSON, EMBEDDINGS_F32).expect("shipped table parses")
}

/// Loads the shipped codec `id`; `None` when no shipped codec has that id.
pub fn codec(id: &str) -> Option<Result<FeatureCodec, CodecError>> {
    CODECS
        .iter()
        .find(|(i, _)| *i == id)
        .map(|(_, bytes)| FeatureCodec::from_bytes(bytes))
}

/// The shipped tier `id`: a learned codec, or a tier of a transform basis.
pub fn tier(id: &str) -> Option<Result<Tier, CodecError>> {
    if let Some(c) = codec(id) {
        return Some(c.map(Tier::Learned));
    }
    for (basis, bytes) in TRANSFORMS {
        if !id.strip_prefix(basis).is_some_and(|r| r.starts_with('-')) {
            continue;
        }
        let found = TransformBasis::from_bytes(bytes).and_then(|b| b.codec(id).transpose());
        match found {
            Ok(Some(c)) => return Some(Ok(Tier::Transform(Box::new(c)))),
            Ok(None) => continue,
            Err(e) => return Some(Err(e)),
        }
    }
    None
}

/// The shipped ladder `id`; a learned codec's id gives the ladder of that
/// codec alone (how deltas made before ladders name their codes).
pub fn ladder(id: &str) -> Option<Result<CodecLadder, CodecError>> {
    if let Some((_, tiers)) = LADDERS.iter().find(|(i, _)| *i == id) {
        let tiers: Result<Vec<Tier>, CodecError> = tiers
            .iter()
            .map(|t| {
                tier(t).unwrap_or_else(|| {
                    Err(CodecError::Shape(format!(
                        "ladder {id}: no shipped tier {t}"
                    )))
                })
            })
            .collect();
        return Some(tiers.and_then(|t| CodecLadder::new(id, t, true)));
    }
    codec(id).map(|c| c.map(CodecLadder::from))
}

/// Every id [`ladder`] accepts: the ladders, then the learned codecs.
pub fn ladder_ids() -> Vec<&'static str> {
    LADDERS
        .iter()
        .map(|(id, _)| *id)
        .chain(CODECS.iter().map(|(id, _)| *id))
        .collect()
}

/// The shipped label vocabulary.
pub fn vocabulary() -> LabelVocabulary {
    // The file is part of the crate and checked by the tests, so it parses.
    LabelVocabulary::from_vocab_json(VOCAB_JSON).expect("shipped vocab.json parses")
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_shipped_codec_loads_under_its_own_id() {
        for (id, _) in super::CODECS {
            let c = super::codec(id).unwrap().unwrap();
            assert_eq!(c.id(), *id);
        }
        assert!(super::codec("nope").is_none());
        for id in super::ladder_ids() {
            let l = super::ladder(id).unwrap().unwrap();
            assert_eq!(l.id(), id);
        }
        let single = super::ladder(super::DEFAULT_CODEC).unwrap().unwrap();
        let codec = super::codec(super::DEFAULT_CODEC).unwrap().unwrap();
        assert_eq!(
            single.tag(),
            codec.tag(),
            "old deltas name the codec itself"
        );
        assert_eq!(super::vocabulary().len(), 355);
        let t = super::table();
        assert_eq!(t.classes.len(), 355);
        assert_eq!(t.embeddings.len(), t.rows.len() * t.dim);
        assert_eq!(super::feature_dim(), t.dim);
    }
}

//! What the repository ships in `data/`, built into the crate at compile
//! time (so no file is read at run time): the trained codecs and the label
//! vocabulary of the embedding table.

use crate::codec::{CodecError, FeatureCodec};
use crate::vocabulary::LabelVocabulary;

/// The default codec: indoor classes, k = 3.
pub const DEFAULT_CODEC: &str = "minilm-indoor-k3";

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

/// Loads the shipped codec `id`; `None` when no shipped codec has that id.
pub fn codec(id: &str) -> Option<Result<FeatureCodec, CodecError>> {
    CODECS
        .iter()
        .find(|(i, _)| *i == id)
        .map(|(_, bytes)| FeatureCodec::from_bytes(bytes))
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
        assert_eq!(super::vocabulary().len(), 355);
    }
}

//! What the repository ships in `data/`, built into the crate at compile
//! time (so no file is read at run time): the trained codecs, the label
//! vocabulary and the embedding table itself.

use crate::codec::{CodecError, FeatureCodec};
use crate::table::EmbeddingTable;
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
        let t = super::table();
        assert_eq!(t.classes.len(), 355);
        assert_eq!(t.embeddings.len(), t.rows.len() * t.dim);
        assert_eq!(super::feature_dim(), t.dim);
    }
}

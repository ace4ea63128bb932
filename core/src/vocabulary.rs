//! The label vocabulary a team shares: labels travel as indices into it.

use std::collections::HashMap;

/// An ordered list of label names; a label's index is its position.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelVocabulary {
    names: Vec<String>,
    // Name → index, for encoding; built once because every node is looked up.
    index: HashMap<String, u32>,
    // Checksum of the names in order, carried in each delta so that two
    // robots with different vocabularies are told apart instead of mislabelled.
    fingerprint: u32,
}

impl LabelVocabulary {
    /// A vocabulary of `names` in order; a repeated name keeps its first index.
    pub fn new(names: Vec<String>) -> Self {
        let mut index = HashMap::with_capacity(names.len());
        let mut hasher = crc32fast::Hasher::new();
        for (i, n) in names.iter().enumerate() {
            index.entry(n.clone()).or_insert(i as u32);
            hasher.update(n.as_bytes());
            hasher.update(b"\n");
        }
        Self {
            names,
            index,
            fingerprint: hasher.finalize(),
        }
    }

    /// The class names of an embedding table's `vocab.json` (its contents),
    /// in order: the vocabulary the shipped codecs and data use.
    pub fn from_vocab_json(json: &str) -> Result<Self, serde_json::Error> {
        #[derive(serde::Deserialize)]
        struct Vocab {
            classes: Vec<Class>,
        }
        #[derive(serde::Deserialize)]
        struct Class {
            name: String,
        }
        let v: Vocab = serde_json::from_str(json)?;
        Ok(Self::new(v.classes.into_iter().map(|c| c.name).collect()))
    }

    /// The names, in index order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// Number of labels.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no labels.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The index of `label`, if it is in the vocabulary.
    pub fn index_of(&self, label: &str) -> Option<u32> {
        self.index.get(label).copied()
    }

    /// The label at `index`.
    pub fn name(&self, index: u32) -> Option<&str> {
        self.names.get(index as usize).map(String::as_str)
    }

    /// Checksum of the names in order.
    pub fn fingerprint(&self) -> u32 {
        self.fingerprint
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_matters_for_the_fingerprint() {
        let a = LabelVocabulary::new(vec!["sofa".into(), "chair".into()]);
        let b = LabelVocabulary::new(vec!["chair".into(), "sofa".into()]);
        assert_ne!(a.fingerprint(), b.fingerprint());
        assert_eq!(a.index_of("chair"), Some(1));
        assert_eq!(a.index_of("table"), None);
        assert_eq!(a.name(0), Some("sofa"));
    }
}

//! [`CodecRegistry`]: the codecs the service decodes, by id.

use std::collections::BTreeMap;

use cograph_core::codec::FeatureCodec;
use cograph_core::shipped;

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

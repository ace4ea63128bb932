use crate::graph::CodecTag;

/// Why a codec cannot be loaded or cannot handle a value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    /// The bytes are not a readable safetensors file.
    #[error("codec file: {0}")]
    File(String),
    /// A tensor the format requires is absent.
    #[error("codec file: tensor {0} is missing")]
    MissingTensor(String),
    /// A metadata entry is absent or unreadable.
    #[error("codec file: metadata {0} is missing or malformed")]
    BadMetadata(&'static str),
    /// Tensor shapes do not chain into an encoder and a decoder.
    #[error("codec file: {0}")]
    Shape(String),
    /// A code made by another codec (or none) was given to this one.
    #[error(
        "code made by codec {got_id:?} ({got_fingerprint:08x}), this is {expected_id:?} ({expected_fingerprint:08x})"
    )]
    WrongCodec {
        /// This codec's id.
        expected_id: String,
        /// This codec's fingerprint.
        expected_fingerprint: u32,
        /// The id the code names.
        got_id: String,
        /// The fingerprint the code names.
        got_fingerprint: u32,
    },
    /// A feature's dimension is not the codec's D.
    #[error("feature dimension {got}, the codec takes {expected}")]
    Dimension {
        /// The codec's D.
        expected: usize,
        /// What was given.
        got: usize,
    },
    /// A code's length is not the codec's k.
    #[error("code length {got}, the codec makes {expected}")]
    CodeLength {
        /// The codec's k.
        expected: usize,
        /// What was given.
        got: usize,
    },
    /// A feature holds NaN or infinity.
    #[error("feature holds NaN or infinity")]
    NotFinite,
}

impl CodecError {
    /// A code named `got` was given to the codec named `expected`.
    pub fn wrong_codec(expected: &CodecTag, got: &CodecTag) -> Self {
        Self::WrongCodec {
            expected_id: expected.id.clone(),
            expected_fingerprint: expected.fingerprint,
            got_id: got.id.clone(),
            got_fingerprint: got.fingerprint,
        }
    }
}

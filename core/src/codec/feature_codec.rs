//! [`FeatureCodec`]: the encoder and decoder ready for inference.

use super::dense::Dense;
use super::memo::Decoded;
use super::{CodecError, CodecWeights};
use crate::graph::CodecTag;
use crate::vector::normalize;

/// Scale of the int8 code: component value = byte / 127.
pub const CODE_SCALE: f32 = 127.0;

/// A loaded codec: BatchNorm folded into the encoder's linear layers, so a
/// forward pass is a chain of matrix products.
#[derive(Clone, Debug)]
pub struct FeatureCodec {
    tag: CodecTag,
    dim: usize,
    code_len: usize,
    encoder: Vec<Dense>,
    decoder: Vec<Dense>,
    training: serde_json::Value,
    vocabulary_labels: Vec<String>,
    // C × D, unit rows; kept here because validation ranks against it.
    vocabulary: Vec<f32>,
    // Decoded codes by code (`decode_rows` runs row by row): still objects
    // re-sent cost no forward pass.
    decoded: Decoded,
}

impl FeatureCodec {
    /// Loads a codec from the bytes of its safetensors file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CodecError> {
        Self::from_weights(&CodecWeights::from_bytes(bytes)?)
    }

    /// Builds the inference form of `w`.
    pub fn from_weights(w: &CodecWeights) -> Result<Self, CodecError> {
        let n_enc = w.encoder.len();
        let encoder = w
            .encoder
            .iter()
            .enumerate()
            .map(|(i, (l, bn))| {
                let (mut weight, mut bias) = (l.weight.clone(), l.bias.clone());
                if let Some(bn) = bn {
                    // BN(Wx + b) = s ⊙ (Wx + b − μ) + β with s = γ / √(σ² + ε):
                    // scale row j of W by s_j and fold the rest into the bias.
                    for j in 0..l.outputs {
                        let s = bn.gamma[j] / (bn.var[j] + w.bn_eps).sqrt();
                        weight[j * l.inputs..(j + 1) * l.inputs]
                            .iter_mut()
                            .for_each(|x| *x *= s);
                        bias[j] = (bias[j] - bn.mean[j]) * s + bn.beta[j];
                    }
                }
                Dense::new(l.inputs, l.outputs, weight, bias, i + 1 < n_enc)
            })
            .collect();
        let n_dec = w.decoder.len();
        let decoder = w
            .decoder
            .iter()
            .enumerate()
            .map(|(i, l)| {
                Dense::new(
                    l.inputs,
                    l.outputs,
                    l.weight.clone(),
                    l.bias.clone(),
                    i + 1 < n_dec,
                )
            })
            .collect();
        let mut vocabulary = w.vocabulary.clone();
        let dim = w.dim();
        if dim > 0 {
            vocabulary.chunks_exact_mut(dim).for_each(normalize);
        }
        Ok(Self {
            tag: CodecTag {
                id: w.id.clone(),
                fingerprint: fingerprint(w),
            },
            dim,
            code_len: w.code_len(),
            encoder,
            decoder,
            training: w.training.clone(),
            vocabulary_labels: w.vocabulary_labels.clone(),
            vocabulary,
            decoded: Decoded::default(),
        })
    }

    /// The codec's id.
    pub fn id(&self) -> &str {
        &self.tag.id
    }

    /// Checksum of the id and all weights: two codecs with the same id but
    /// other weights differ here.
    pub fn fingerprint(&self) -> u32 {
        self.tag.fingerprint
    }

    /// What a delta carries to name this codec.
    pub fn tag(&self) -> &CodecTag {
        &self.tag
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Code length k.
    pub fn code_len(&self) -> usize {
        self.code_len
    }

    /// How the codec was trained, as recorded in its file.
    pub fn training(&self) -> &serde_json::Value {
        &self.training
    }

    /// Labels of the validation vocabulary.
    pub fn vocabulary_labels(&self) -> &[String] {
        &self.vocabulary_labels
    }

    /// `C × D` unit-norm embeddings of the validation vocabulary.
    pub fn vocabulary(&self) -> &[f32] {
        &self.vocabulary
    }

    /// Encodes one feature to a k-byte code.
    pub fn encode(&self, feature: &[f32]) -> Result<Vec<i8>, CodecError> {
        self.encode_batch(feature, 1)
    }

    /// Encodes `rows` features (row-major `rows × D`) to `rows × k` code bytes.
    /// Each feature is L2-normalised first, each code L2-normalised before it
    /// is quantized.
    pub fn encode_batch(&self, features: &[f32], rows: usize) -> Result<Vec<i8>, CodecError> {
        self.check_features(features, rows)?;
        let mut x = features.to_vec();
        x.chunks_exact_mut(self.dim).for_each(normalize);
        for layer in &self.encoder {
            x = layer.forward(&x, rows);
        }
        Ok(x.chunks_exact_mut(self.code_len)
            .flat_map(quantize_code)
            .collect())
    }

    /// Decodes one code made by the codec `made_by`.
    pub fn decode(&self, made_by: &CodecTag, code: &[i8]) -> Result<Vec<f32>, CodecError> {
        self.decode_batch(made_by, code, 1)
    }

    /// Decodes `rows` codes (row-major `rows × k`) made by `made_by` to
    /// `rows × D` unit-norm features. A code of any other codec is an error.
    pub fn decode_batch(
        &self,
        made_by: &CodecTag,
        codes: &[i8],
        rows: usize,
    ) -> Result<Vec<f32>, CodecError> {
        if made_by != &self.tag {
            return Err(CodecError::wrong_codec(&self.tag, made_by));
        }
        if codes.len() != rows * self.code_len {
            return Err(CodecError::CodeLength {
                expected: self.code_len,
                got: codes.len().checked_div(rows).unwrap_or(codes.len()),
            });
        }
        Ok(self.decode_trusted(codes, rows))
    }

    /// Decodes codes known to be this codec's (made by [`Self::encode_batch`]):
    /// the codes kept decoded are looked up, the others decoded in one batch
    /// and kept.
    pub(crate) fn decode_trusted(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        debug_assert_eq!(codes.len(), rows * self.code_len);
        self.decoded.decode(codes, self.code_len, self.dim, |c, r| {
            self.decode_rows(c, r)
        })
    }

    /// Forgets the codes kept decoded, so the next decode runs the decoder
    /// (what a benchmark of the decoder itself measures).
    pub fn forget_decoded(&self) {
        self.decoded.clear();
    }

    // The decoder run on `rows` codes, each row as it would be alone.
    fn decode_rows(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        let mut x: Vec<f32> = codes.iter().map(|&b| b as f32 / CODE_SCALE).collect();
        for layer in &self.decoder {
            x = layer.forward_rowwise(&x, rows);
        }
        x.chunks_exact_mut(self.dim).for_each(normalize);
        x
    }

    fn check_features(&self, features: &[f32], rows: usize) -> Result<(), CodecError> {
        if features.len() != rows * self.dim {
            return Err(CodecError::Dimension {
                expected: self.dim,
                got: features.len().checked_div(rows).unwrap_or(features.len()),
            });
        }
        if !features.iter().all(|x| x.is_finite()) {
            return Err(CodecError::NotFinite);
        }
        Ok(())
    }
}

/// L2-normalises a code and quantizes it to int8 (value = byte / 127).
pub fn quantize_code(code: &mut [f32]) -> impl Iterator<Item = i8> + '_ {
    normalize(code);
    code.iter()
        .map(|c| (c * CODE_SCALE).round().clamp(-CODE_SCALE, CODE_SCALE) as i8)
}

fn fingerprint(w: &CodecWeights) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(w.id.as_bytes());
    let mut put = |v: &[f32]| v.iter().for_each(|x| h.update(&x.to_le_bytes()));
    for (l, bn) in &w.encoder {
        put(&l.weight);
        put(&l.bias);
        if let Some(bn) = bn {
            for v in [&bn.gamma, &bn.beta, &bn.mean, &bn.var] {
                put(v);
            }
        }
    }
    for l in &w.decoder {
        put(&l.weight);
        put(&l.bias);
    }
    h.finalize()
}

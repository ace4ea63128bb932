//! Pre-compression validation: send a node's code only when the decoded
//! feature still answers queries like the raw one, else send it raw.
//!
//! The paper thresholds the round-trip cosine. With a 3-number code that
//! cosine sits at 0.55 to 0.65 for most rows on our data, so any threshold
//! sends nearly all or nearly nothing raw. What a query needs is the ranking
//! against the label vocabulary, so the rule is: the raw feature's best label
//! must be among the decoded feature's `max_rank` best labels.

use serde::{Deserialize, Serialize};

use super::dense::matmul_transposed;
use super::{CodecError, FeatureCodec};
use crate::graph::{Feature, GraphDelta};
use crate::vector::{rank_of, top_k};

/// Which nodes keep their code.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressionPolicy {
    /// A code is kept when the raw feature's top-1 label is within the decoded
    /// feature's top `max_rank`; 0 turns validation off (every node coded).
    pub max_rank: usize,
}

impl Default for CompressionPolicy {
    /// Raw top-1 within decoded top-10, chosen from `cogctl codec eval
    /// --held-out --validate-threshold T` over T = 1..30 (README): the
    /// smallest fallback at which indoor delivered top-5 still equals raw.
    fn default() -> Self {
        Self { max_rank: 10 }
    }
}

/// What a compression did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressionStats {
    /// Nodes that now carry a code.
    pub coded: usize,
    /// Nodes that failed validation and stay raw.
    pub raw: usize,
}

/// Encodes a delta's dense features with one codec under one policy.
#[derive(Clone, Debug)]
pub struct Compressor<'a> {
    codec: &'a FeatureCodec,
    policy: CompressionPolicy,
}

impl<'a> Compressor<'a> {
    /// A compressor of `codec` under `policy`.
    pub fn new(codec: &'a FeatureCodec, policy: CompressionPolicy) -> Self {
        Self { codec, policy }
    }

    /// Codes `rows` features and says for each whether its code passes.
    pub fn encode_checked(
        &self,
        features: &[f32],
        rows: usize,
    ) -> Result<(Vec<i8>, Vec<bool>), CodecError> {
        let codes = self.codec.encode_batch(features, rows)?;
        if self.policy.max_rank == 0 || rows == 0 {
            return Ok((codes, vec![true; rows]));
        }
        let decoded = self.codec.decode_trusted(&codes, rows);
        let (d, v) = (self.codec.dim(), self.codec.vocabulary());
        let c = v.len() / d;
        let raw_scores = matmul_transposed(features, rows, v, c, d);
        let dec_scores = matmul_transposed(&decoded, rows, v, c, d);
        let keep = (0..rows)
            .map(|i| {
                let raw = &raw_scores[i * c..(i + 1) * c];
                let dec = &dec_scores[i * c..(i + 1) * c];
                top_k(raw, 1)
                    .first()
                    .is_none_or(|&best| rank_of(dec, best) <= self.policy.max_rank)
            })
            .collect();
        Ok((codes, keep))
    }

    /// Replaces each dense feature of `delta` by its code where the code
    /// passes validation, and names the codec in the delta. Nodes already
    /// coded are left alone.
    pub fn compress(&self, delta: &mut GraphDelta) -> Result<CompressionStats, CodecError> {
        let has_codes = delta
            .nodes
            .iter()
            .any(|n| matches!(n.feature, Feature::Code(_)));
        if let Some(t) = &delta.codec
            && has_codes
            && t != self.codec.tag()
        {
            // Codes of two codecs cannot share a delta.
            return Err(CodecError::WrongCodec {
                expected_id: self.codec.id().to_owned(),
                expected_fingerprint: self.codec.fingerprint(),
                got_id: t.id.clone(),
                got_fingerprint: t.fingerprint,
            });
        }
        let d = self.codec.dim();
        let dense: Vec<usize> = (0..delta.nodes.len())
            .filter(|&i| matches!(delta.nodes[i].feature, Feature::Dense(_)))
            .collect();
        let mut features = Vec::with_capacity(dense.len() * d);
        for &i in &dense {
            if let Feature::Dense(f) = &delta.nodes[i].feature {
                if f.len() != d {
                    return Err(CodecError::Dimension {
                        expected: d,
                        got: f.len(),
                    });
                }
                features.extend_from_slice(f);
            }
        }
        let (codes, keep) = self.encode_checked(&features, dense.len())?;
        let k = self.codec.code_len();
        let mut stats = CompressionStats::default();
        for (j, &i) in dense.iter().enumerate() {
            if keep[j] {
                delta.nodes[i].feature = Feature::Code(codes[j * k..(j + 1) * k].to_vec());
                stats.coded += 1;
            } else {
                stats.raw += 1;
            }
        }
        let any_coded = delta
            .nodes
            .iter()
            .any(|n| matches!(n.feature, Feature::Code(_)));
        if any_coded {
            delta.codec = Some(self.codec.tag().clone());
        }
        Ok(stats)
    }
}

//! Pre-compression validation: send each node at the cheapest tier of the
//! ladder whose decoded feature still answers queries like the raw one, raw
//! only when no tier does.
//!
//! The paper thresholds the round-trip cosine. With a 3-number code that
//! cosine sits at 0.55 to 0.65 for most rows on our data, so any threshold
//! sends nearly all or nearly nothing raw. What a query needs is the ranking
//! against the label vocabulary, so the rule is: each of the raw feature's
//! `labels` best labels must be among the decoded feature's `max_rank` best.
//! The same rule judges every tier.

use serde::{Deserialize, Serialize};

use super::dense::matmul_transposed;
use super::{CodecError, CodecLadder};
use crate::graph::{Feature, GraphDelta};
use crate::vector::{rank_of, top_k};

/// Which nodes keep a code, and at which tier.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressionPolicy {
    /// A tier's code is kept when each of the raw feature's top `labels`
    /// labels is within the decoded feature's top `max_rank`; 0 turns
    /// validation off (every node coded at the first tier).
    pub max_rank: usize,
    /// How many of the raw feature's best labels must survive.
    #[serde(default = "one")]
    pub labels: usize,
}

fn one() -> usize {
    1
}

impl Default for CompressionPolicy {
    /// Raw top-2 within decoded top-8, chosen from `cogctl codec eval
    /// --held-out` over the shipped ladder (README *Pre-compression
    /// validation*): indoor delivered top-5 stays at raw's, other-domain
    /// within two points, and half the indoor nodes keep the 3-number code, whose
    /// decoded features a map's class-name queries find first more often. The
    /// old rule (top-1 within top-10) let 7% of other-domain nodes keep a
    /// 3-number code that lost them.
    fn default() -> Self {
        Self {
            max_rank: 8,
            labels: 2,
        }
    }
}

/// What a compression did.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CompressionStats {
    /// Nodes that now carry a code (the sum of `tiers`).
    pub coded: usize,
    /// Nodes that failed validation at every tier and stay raw.
    pub raw: usize,
    /// Nodes coded at each tier of the ladder, cheapest first.
    pub tiers: Vec<usize>,
}

/// A node's code and the tier that made it; `None` in
/// [`Compressor::encode_checked`]'s answer means raw.
pub type TierCode = Option<(usize, Vec<i8>)>;

/// Encodes a delta's dense features with one ladder under one policy.
#[derive(Clone, Debug)]
pub struct Compressor<'a> {
    ladder: &'a CodecLadder,
    policy: CompressionPolicy,
}

impl<'a> Compressor<'a> {
    /// A compressor of `ladder` under `policy`.
    pub fn new(ladder: &'a CodecLadder, policy: CompressionPolicy) -> Self {
        Self { ladder, policy }
    }

    /// Codes `rows` features (`rows × D`), each at the cheapest tier whose
    /// code passes; `None` where none does.
    pub fn encode_checked(
        &self,
        features: &[f32],
        rows: usize,
    ) -> Result<Vec<TierCode>, CodecError> {
        self.ladder.check_features(features, rows)?;
        let d = self.ladder.dim();
        let tiers = self.ladder.tiers();
        if self.policy.max_rank == 0 || rows == 0 {
            let codes = tiers[0].encode(features, rows)?;
            let k = tiers[0].code_len();
            return Ok((0..rows)
                .map(|i| Some((0, codes[i * k..(i + 1) * k].to_vec())))
                .collect());
        }
        let v = self.ladder.vocabulary();
        let c = v.len() / d;
        let raw_scores = matmul_transposed(features, rows, v, c, d);
        let wanted: Vec<Vec<usize>> = raw_scores
            .chunks_exact(c)
            .map(|s| top_k(s, self.policy.labels.max(1)))
            .collect();
        let mut out: Vec<TierCode> = vec![None; rows];
        let mut pending: Vec<usize> = (0..rows).collect();
        // Each row's first-tier code: the anchor of its code at a higher tier.
        let mut first: Vec<i8> = Vec::new();
        for (t, tier) in tiers.iter().enumerate() {
            if pending.is_empty() {
                break;
            }
            let x: Vec<f32> = pending
                .iter()
                .flat_map(|&i| features[i * d..(i + 1) * d].iter().copied())
                .collect();
            let codes = tier.encode(&x, pending.len())?;
            let scores = tier.vocabulary_scores(&codes, pending.len());
            let k = tier.code_len();
            if t == 0 {
                first = codes.clone();
            }
            let k0 = tiers[0].code_len();
            let mut still = Vec::new();
            for (j, &i) in pending.iter().enumerate() {
                let dec = &scores[j * c..(j + 1) * c];
                if wanted[i]
                    .iter()
                    .all(|&label| rank_of(dec, label) <= self.policy.max_rank)
                {
                    let own = &codes[j * k..(j + 1) * k];
                    out[i] = Some((t, self.ladder.join(t, &first[i * k0..(i + 1) * k0], own)));
                } else {
                    still.push(i);
                }
            }
            pending = still;
        }
        Ok(out)
    }

    /// Replaces each dense feature of `delta` by its code at the cheapest
    /// tier that passes validation, and names the ladder in the delta. Nodes
    /// already coded are left alone.
    pub fn compress(&self, delta: &mut GraphDelta) -> Result<CompressionStats, CodecError> {
        let has_codes = delta
            .nodes
            .iter()
            .any(|n| matches!(n.feature, Feature::Code(_)));
        if let Some(t) = &delta.codec
            && has_codes
            && t != self.ladder.tag()
        {
            // Codes of two ladders cannot share a delta.
            return Err(CodecError::wrong_codec(self.ladder.tag(), t));
        }
        let d = self.ladder.dim();
        let dense: Vec<usize> = (0..delta.nodes.len())
            .filter(|&i| delta.nodes[i].feature.dense_len().is_some())
            .collect();
        let mut features = Vec::with_capacity(dense.len() * d);
        for &i in &dense {
            if let Some(f) = delta.nodes[i].feature.dense() {
                if f.len() != d {
                    return Err(CodecError::Dimension {
                        expected: d,
                        got: f.len(),
                    });
                }
                features.extend_from_slice(&f);
            }
        }
        let chosen = self.encode_checked(&features, dense.len())?;
        let mut stats = CompressionStats {
            tiers: vec![0; self.ladder.tiers().len()],
            ..Default::default()
        };
        for (&i, choice) in dense.iter().zip(chosen) {
            match choice {
                Some((t, code)) => {
                    delta.nodes[i].feature = Feature::Code(code);
                    stats.tiers[t] += 1;
                    stats.coded += 1;
                }
                None => stats.raw += 1,
            }
        }
        let any_coded = delta
            .nodes
            .iter()
            .any(|n| matches!(n.feature, Feature::Code(_)));
        if any_coded {
            delta.codec = Some(self.ladder.tag().clone());
        }
        Ok(stats)
    }
}

//! [`CodecLadder`]: the feature tiers a robot may send a node at, cheapest
//! first, named on the wire as one codec.
//!
//! A ladder is what a delta's codec tag names. Its tiers have distinct code
//! lengths, so a code's length says which tier made it and a delta names the
//! ladder once, whatever mix of tiers its nodes use. A single learned codec
//! is a ladder of one tier under the codec's own id and fingerprint, so
//! deltas made before ladders existed decode as they always did.
//!
//! In an *anchored* ladder every code above the first tier starts with the
//! node's first-tier code (its anchor), then the tier's own bytes. The merge
//! compares features in the first tier's space (the service's matching
//! codec); a feature decoded from a transform code and projected there again
//! lands elsewhere than the raw feature would for a tenth of the nodes (the
//! nodes that go to a higher tier are those near the 3-number code's
//! boundaries), which cost alignments. With the anchor, for 3 bytes, the
//! merge compares such a node as if it had come at the first tier.

use super::{CodecError, FeatureCodec, TransformCodec};
use crate::graph::CodecTag;
use crate::vector::normalize;

/// Nodes by the length of the code they travelled as, 0 for a raw node: a
/// delta's tier mix (the ladder it names says which tier each length is).
pub type TierCounts = std::collections::BTreeMap<usize, u64>;

/// Counts `codes` (each node's code as sent, `None` for raw) by length.
pub fn tier_counts<'a>(codes: impl IntoIterator<Item = Option<&'a [i8]>>) -> TierCounts {
    let mut counts = TierCounts::new();
    for c in codes {
        *counts.entry(c.map_or(0, <[i8]>::len)).or_default() += 1;
    }
    counts
}

/// One rung of a ladder.
#[derive(Clone, Debug)]
pub enum Tier {
    /// A learned k-number code ([`FeatureCodec`]).
    Learned(FeatureCodec),
    /// A transform code over a fitted basis ([`TransformCodec`]); boxed, as
    /// it holds four layers to the learned codec's two lists.
    Transform(Box<TransformCodec>),
}

impl Tier {
    /// What names the tier.
    pub fn tag(&self) -> &CodecTag {
        match self {
            Tier::Learned(c) => c.tag(),
            Tier::Transform(c) => c.tag(),
        }
    }

    /// Bytes per code.
    pub fn code_len(&self) -> usize {
        match self {
            Tier::Learned(c) => c.code_len(),
            Tier::Transform(c) => c.code_len(),
        }
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        match self {
            Tier::Learned(c) => c.dim(),
            Tier::Transform(c) => c.dim(),
        }
    }

    /// `learned` or `transform`.
    pub fn kind(&self) -> &'static str {
        match self {
            Tier::Learned(_) => "learned",
            Tier::Transform(_) => "transform",
        }
    }

    /// `C × D` unit-norm embeddings of the validation vocabulary.
    pub fn vocabulary(&self) -> &[f32] {
        match self {
            Tier::Learned(c) => c.vocabulary(),
            Tier::Transform(c) => c.vocabulary(),
        }
    }

    /// Labels of the validation vocabulary.
    pub fn vocabulary_labels(&self) -> &[String] {
        match self {
            Tier::Learned(c) => c.vocabulary_labels(),
            Tier::Transform(c) => c.vocabulary_labels(),
        }
    }

    /// Codes `rows` features (`rows × D`, checked by the ladder).
    pub(crate) fn encode(&self, features: &[f32], rows: usize) -> Result<Vec<i8>, CodecError> {
        match self {
            Tier::Learned(c) => c.encode_batch(features, rows),
            Tier::Transform(c) => Ok(c.encode_trusted(features, rows)),
        }
    }

    /// Scores `rows` codes of this tier against its validation vocabulary
    /// (`rows × C`), each row up to a positive factor.
    pub(crate) fn vocabulary_scores(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        match self {
            Tier::Learned(c) => {
                let d = c.dim();
                let v = c.vocabulary();
                super::dense::matmul_transposed(
                    &c.decode_trusted(codes, rows),
                    rows,
                    v,
                    v.len() / d,
                    d,
                )
            }
            Tier::Transform(c) => c.vocabulary_scores(codes, rows),
        }
    }

    /// Decodes `rows` codes of this tier (`rows × code_len`).
    pub(crate) fn decode_trusted(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        match self {
            Tier::Learned(c) => c.decode_trusted(codes, rows),
            Tier::Transform(c) => c.decode_trusted(codes, rows),
        }
    }

    /// Forgets the codes kept decoded (tests of the decoder itself).
    #[cfg(test)]
    fn forget_decoded(&self) {
        match self {
            Tier::Learned(c) => c.forget_decoded(),
            Tier::Transform(c) => c.forget_decoded(),
        }
    }
}

/// Tiers cheapest first, under one id and fingerprint.
#[derive(Clone, Debug)]
pub struct CodecLadder {
    tag: CodecTag,
    tiers: Vec<Tier>,
    // Codes above the first tier start with the first tier's code.
    anchored: bool,
}

impl From<FeatureCodec> for CodecLadder {
    /// The ladder of one learned codec, named as the codec.
    fn from(codec: FeatureCodec) -> Self {
        Self {
            tag: codec.tag().clone(),
            tiers: vec![Tier::Learned(codec)],
            anchored: false,
        }
    }
}

impl CodecLadder {
    /// A ladder `id` of `tiers`, which must share one dimension and
    /// vocabulary and have strictly increasing code lengths; `anchored`: each
    /// code above the first tier carries the first tier's code ahead of its
    /// own. Its fingerprint covers every tier's id and fingerprint.
    pub fn new(id: &str, tiers: Vec<Tier>, anchored: bool) -> Result<Self, CodecError> {
        let Some(first) = tiers.first() else {
            return Err(CodecError::Shape(format!("ladder {id}: no tier")));
        };
        let dim = first.dim();
        let len = |i: usize| {
            tiers[i].code_len()
                + if anchored && i > 0 {
                    first.code_len()
                } else {
                    0
                }
        };
        for i in 1..tiers.len() {
            if len(i) <= len(i - 1) {
                return Err(CodecError::Shape(format!(
                    "ladder {id}: tier {} ({} bytes) after {} ({} bytes); code lengths must grow",
                    tiers[i].tag().id,
                    len(i),
                    tiers[i - 1].tag().id,
                    len(i - 1)
                )));
            }
        }
        if let Some(t) = tiers.iter().find(|t| t.dim() != dim) {
            return Err(CodecError::Dimension {
                expected: dim,
                got: t.dim(),
            });
        }
        // One rule judges every tier, so every tier ranks the same labels.
        let same_vocabulary = |t: &Tier| {
            t.vocabulary_labels() == first.vocabulary_labels()
                && t.vocabulary()
                    .iter()
                    .zip(first.vocabulary())
                    .all(|(a, b)| (a - b).abs() < 1e-4)
        };
        if let Some(t) = tiers.iter().find(|t| !same_vocabulary(t)) {
            return Err(CodecError::Shape(format!(
                "ladder {id}: tier {} validates against another vocabulary than {}",
                t.tag().id,
                first.tag().id
            )));
        }
        let mut h = crc32fast::Hasher::new();
        h.update(id.as_bytes());
        h.update(&[u8::from(anchored)]);
        for t in &tiers {
            h.update(t.tag().id.as_bytes());
            h.update(&t.tag().fingerprint.to_le_bytes());
        }
        Ok(Self {
            tag: CodecTag {
                id: id.to_owned(),
                fingerprint: h.finalize(),
            },
            tiers,
            anchored,
        })
    }

    /// What a delta carries to name this ladder.
    pub fn tag(&self) -> &CodecTag {
        &self.tag
    }

    /// The ladder's id.
    pub fn id(&self) -> &str {
        &self.tag.id
    }

    /// The ladder's fingerprint.
    pub fn fingerprint(&self) -> u32 {
        self.tag.fingerprint
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.tiers[0].dim()
    }

    /// The tiers, cheapest first.
    pub fn tiers(&self) -> &[Tier] {
        &self.tiers
    }

    /// The vocabulary validation ranks against: the first tier's.
    pub fn vocabulary(&self) -> &[f32] {
        self.tiers[0].vocabulary()
    }

    /// Whether codes above the first tier start with the first tier's code.
    pub fn anchored(&self) -> bool {
        self.anchored
    }

    /// Bytes of a code of tier `tier` on the wire (its anchor included).
    pub fn code_len(&self, tier: usize) -> usize {
        self.anchor_len(tier) + self.tiers[tier].code_len()
    }

    /// Code lengths of the tiers, cheapest first.
    pub fn code_lens(&self) -> Vec<usize> {
        (0..self.tiers.len()).map(|t| self.code_len(t)).collect()
    }

    // Bytes of the anchor ahead of a tier's own code.
    fn anchor_len(&self, tier: usize) -> usize {
        if self.anchored && tier > 0 {
            self.tiers[0].code_len()
        } else {
            0
        }
    }

    /// Which tier makes codes of `len` bytes.
    pub fn tier_of_len(&self, len: usize) -> Option<usize> {
        (0..self.tiers.len()).find(|&t| self.code_len(t) == len)
    }

    /// The first-tier code a code carries: the code itself at the first
    /// tier, the bytes ahead of its own at a higher tier of an anchored
    /// ladder; `None` otherwise (a higher tier of a ladder without anchors,
    /// or no tier's length).
    pub fn anchor_of<'c>(&self, code: &'c [i8]) -> Option<&'c [i8]> {
        match self.tier_of_len(code.len())? {
            0 => Some(code),
            t => (self.anchor_len(t) > 0).then(|| &code[..self.anchor_len(t)]),
        }
    }

    /// Joins a node's first-tier code and its code at `tier` into the code
    /// the wire carries.
    pub(crate) fn join(&self, tier: usize, first: &[i8], own: &[i8]) -> Vec<i8> {
        let mut code = Vec::with_capacity(self.code_len(tier));
        if self.anchor_len(tier) > 0 {
            code.extend_from_slice(first);
        }
        code.extend_from_slice(own);
        code
    }

    /// Checks `rows × D` features: the dimension, and every value finite.
    pub(crate) fn check_features(&self, features: &[f32], rows: usize) -> Result<(), CodecError> {
        let dim = self.dim();
        if features.len() != rows * dim {
            return Err(CodecError::Dimension {
                expected: dim,
                got: features.len().checked_div(rows).unwrap_or(features.len()),
            });
        }
        if !features.iter().all(|x| x.is_finite()) {
            return Err(CodecError::NotFinite);
        }
        Ok(())
    }

    /// Decodes codes made by `made_by`, each by the tier of its length, to
    /// unit-norm features (in the order given); codes of one tier are decoded
    /// in one batch.
    pub fn decode_codes(
        &self,
        made_by: &CodecTag,
        codes: &[&[i8]],
    ) -> Result<Vec<Vec<f32>>, CodecError> {
        if made_by != &self.tag {
            return Err(CodecError::wrong_codec(&self.tag, made_by));
        }
        let mut out = vec![Vec::new(); codes.len()];
        let mut by_tier: Vec<Vec<usize>> = vec![Vec::new(); self.tiers.len()];
        for (i, c) in codes.iter().enumerate() {
            let t = self
                .tier_of_len(c.len())
                .ok_or_else(|| CodecError::CodeLength {
                    expected: self.code_len(0),
                    got: c.len(),
                })?;
            by_tier[t].push(i);
        }
        let dim = self.dim();
        for (tier, members) in self.tiers.iter().zip(&by_tier) {
            if members.is_empty() {
                continue;
            }
            let skip = tier.code_len();
            let flat: Vec<i8> = members
                .iter()
                .flat_map(|&i| codes[i][codes[i].len() - skip..].to_vec())
                .collect();
            let decoded = tier.decode_trusted(&flat, members.len());
            for (k, &i) in members.iter().enumerate() {
                out[i] = decoded[k * dim..(k + 1) * dim].to_vec();
            }
        }
        Ok(out)
    }

    /// Encodes one feature at tier `tier` and decodes it again: the feature
    /// as the service would see it (tests and evaluation).
    pub fn round_trip(&self, tier: usize, feature: &[f32]) -> Result<Vec<f32>, CodecError> {
        self.check_features(feature, 1)?;
        let t = self.tiers.get(tier).ok_or(CodecError::CodeLength {
            expected: self.tiers.len(),
            got: tier,
        })?;
        let mut f = t.decode_trusted(&t.encode(feature, 1)?, 1);
        normalize(&mut f);
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use crate::codec::dense::matmul_transposed;

    // The default ladder and `rows` rows of the shipped table (row `pick(i)`
    // as the i-th), one after another.
    fn ladder_and_rows(
        rows: usize,
        pick: impl Fn(usize) -> usize,
    ) -> (super::CodecLadder, Vec<f32>) {
        let ladder = crate::shipped::ladder(crate::shipped::DEFAULT_LADDER)
            .unwrap()
            .unwrap();
        let t = crate::shipped::table();
        let x = (0..rows)
            .flat_map(|i| t.embedding(pick(i)).to_vec())
            .collect();
        (ladder, x)
    }

    #[test]
    fn validation_scores_rank_as_the_decoded_features_do() {
        let rows = 40;
        let (ladder, x) = ladder_and_rows(rows, |i| i * 37);
        let (d, v) = (ladder.dim(), ladder.vocabulary());
        let c = v.len() / d;
        for tier in ladder.tiers() {
            let codes = tier.encode(&x, rows).unwrap();
            let fast = tier.vocabulary_scores(&codes, rows);
            let slow = matmul_transposed(&tier.decode_trusted(&codes, rows), rows, v, c, d);
            for (f, s) in fast.chunks_exact(c).zip(slow.chunks_exact(c)) {
                // Equal up to the row's positive factor: the same order.
                let order = |r: &[f32]| crate::vector::top_k(r, 10);
                assert_eq!(order(f), order(s), "tier {}", tier.tag().id);
            }
        }
    }

    /// Every tier decodes a code to one feature bit for bit: alone, in a
    /// batch of any size (the GEMM's threshold included), looked up or
    /// decoded afresh. What the decoded-codes memo and replay's equality
    /// with live ingest rest on.
    #[test]
    fn each_tier_decodes_a_code_to_the_same_bits_in_any_batch() {
        let rows = 40;
        let (ladder, x) = ladder_and_rows(rows, |i| i * 31 + 5);
        let bits = |f: &[f32]| f.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        let d = ladder.dim();
        for tier in ladder.tiers() {
            let k = tier.code_len();
            let codes = tier.encode(&x, rows).unwrap();
            let alone: Vec<Vec<u32>> = codes
                .chunks_exact(k)
                .map(|c| {
                    tier.forget_decoded();
                    bits(&tier.decode_trusted(c, 1))
                })
                .collect();
            for n in [1usize, 5, 16, 40] {
                for cold in [true, false] {
                    if cold {
                        tier.forget_decoded();
                    }
                    let got = tier.decode_trusted(&codes[..n * k], n);
                    for (i, f) in got.chunks_exact(d).enumerate() {
                        let id = &tier.tag().id;
                        assert_eq!(bits(f), alone[i], "{id}: row {i} of {n}, cold {cold}");
                    }
                }
            }
        }
    }
}

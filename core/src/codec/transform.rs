//! Transform coding: the middle tiers of a [`super::CodecLadder`].
//!
//! A [`TransformBasis`] is fitted once on a table: the feature is centred,
//! weighted by how much each direction moves the scores against the label
//! vocabulary, and rotated onto the principal axes of that weighted space.
//! A [`TransformCodec`] is one byte budget over a basis: the budget is spread
//! over the axes by reverse water-filling (an axis of twice the spread gets
//! one bit more), each kept coordinate is quantized uniformly within ±`clip`
//! standard deviations, and the bits are packed. Decoding is the inverse
//! rotation of the quantized coordinates. It needs no learned weights beyond
//! the basis, and its cost grows with the budget, so a ladder can offer
//! 16, 32, 64 and 128 bytes from one file.
//!
//! Measured against PCA alone and faiss product quantization at the same
//! bytes (README *Feature tiers*): the weighting keeps top-5 within a row of
//! raw at 16 bytes where product quantization loses 10 points.

use std::collections::HashMap;

use super::CodecError;
use super::dense::Dense;
use super::memo::Decoded;
use super::weights::{f32_bytes, file_err, open, read_f32, write_f32};
use crate::graph::CodecTag;
use crate::vector::normalize;

/// Value of the `format` metadata entry of a basis file.
pub const TRANSFORM_FORMAT: &str = "cograph-transform/1";

/// Most bits one coordinate gets.
const MAX_BITS: u32 = 8;

/// A fitted basis and the byte budgets shipped over it: what a transform file
/// holds.
#[derive(Clone, Debug, PartialEq)]
pub struct TransformBasis {
    /// Basis id; a tier's id is `{id}-{bytes}`.
    pub id: String,
    /// How it was fitted, free-form JSON.
    pub training: serde_json::Value,
    /// Feature dimension D.
    pub dim: usize,
    /// Mean of the (unit-norm) training features, `D`.
    pub mean: Vec<f32>,
    /// `D × D` row-major: row i maps a centred feature to coordinate i.
    pub forward: Vec<f32>,
    /// `D × D` row-major: row i is what coordinate i adds back.
    pub inverse: Vec<f32>,
    /// Standard deviation of each coordinate on the training rows, descending.
    pub sigma: Vec<f32>,
    /// Quantization range of a coordinate, in standard deviations.
    pub clip: f32,
    /// Byte budgets of the tiers, ascending.
    pub tiers: Vec<usize>,
    /// Labels of the validation vocabulary.
    pub vocabulary_labels: Vec<String>,
    /// `C × D` embeddings of the labels.
    pub vocabulary: Vec<f32>,
}

impl TransformBasis {
    /// Fits a basis on `rows × D` features (each normalised first), weighting
    /// by the `C × D` vocabulary.
    ///
    /// The weight is `M = VᵀV / C + ε I`: a reconstruction error along a
    /// direction no label looks at costs nothing at query time, one along a
    /// direction many labels share costs the most. With `L = M^½` the
    /// coordinates are the principal axes of `(x − μ) L`.
    pub fn fit(
        id: &str,
        features: &[f32],
        rows: usize,
        vocabulary_labels: Vec<String>,
        vocabulary: Vec<f32>,
        clip: f32,
        tiers: Vec<usize>,
    ) -> Result<Self, CodecError> {
        use nalgebra::{DMatrix, DVector, SymmetricEigen};
        let c = vocabulary_labels.len();
        let dim = vocabulary.len().checked_div(c).unwrap_or(0);
        if dim == 0 || features.len() != rows * dim || rows < 2 {
            return Err(CodecError::Dimension {
                expected: dim,
                got: features.len().checked_div(rows).unwrap_or(0),
            });
        }
        let mut x = DMatrix::<f64>::from_fn(rows, dim, |i, j| features[i * dim + j] as f64);
        for mut r in x.row_iter_mut() {
            let n = r.norm();
            if n > 0.0 {
                r /= n;
            }
        }
        let mean = DVector::from_fn(dim, |j, _| x.column(j).mean());
        for mut r in x.row_iter_mut() {
            r -= mean.transpose();
        }
        let v = DMatrix::<f64>::from_fn(c, dim, |i, j| vocabulary[i * dim + j] as f64);
        let m = (v.transpose() * &v) / c as f64 + DMatrix::identity(dim, dim) * 1e-3;
        let e = SymmetricEigen::new(m);
        let sqrt = DVector::from_iterator(dim, e.eigenvalues.iter().map(|l| l.max(1e-12).sqrt()));
        let l = &e.eigenvectors * DMatrix::from_diagonal(&sqrt) * e.eigenvectors.transpose();
        let l_inv = &e.eigenvectors
            * DMatrix::from_diagonal(&sqrt.map(|s| 1.0 / s))
            * e.eigenvectors.transpose();
        let z = &x * &l;
        let cov = (z.transpose() * &z) / (rows - 1) as f64;
        let pca = SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..dim).collect();
        order.sort_by(|&a, &b| pca.eigenvalues[b].total_cmp(&pca.eigenvalues[a]));
        let u = DMatrix::from_fn(dim, dim, |i, j| pca.eigenvectors[(i, order[j])]);
        // y = (x − μ) L U: row i of `forward` is column i of L U.
        let fwd = (&l * &u).transpose();
        // x − μ = y Uᵀ L⁻¹: row i of `inverse` is row i of Uᵀ L⁻¹.
        let inv = u.transpose() * l_inv;
        let flat = |m: &DMatrix<f64>| {
            (0..dim)
                .flat_map(|i| (0..dim).map(move |j| (i, j)))
                .map(|(i, j)| m[(i, j)] as f32)
                .collect::<Vec<f32>>()
        };
        let sigma = order
            .iter()
            .map(|&k| pca.eigenvalues[k].max(0.0).sqrt() as f32)
            .collect();
        Ok(Self {
            id: id.to_owned(),
            training: serde_json::json!({ "rows": rows, "weighting": "vocabulary" }),
            dim,
            mean: mean.iter().map(|&x| x as f32).collect(),
            forward: flat(&fwd),
            inverse: flat(&inv),
            sigma,
            clip,
            tiers,
            vocabulary_labels,
            vocabulary,
        })
    }

    /// The codec of each budget in `tiers`, cheapest first.
    pub fn codecs(&self) -> Result<Vec<TransformCodec>, CodecError> {
        self.tiers
            .iter()
            .map(|&b| TransformCodec::new(self, b))
            .collect()
    }

    /// The codec of its tier `id` (`{basis id}-{bytes}`), None when it has
    /// no such tier; building only that one keeps a ladder's start cheap.
    pub fn codec(&self, id: &str) -> Option<Result<TransformCodec, CodecError>> {
        let bytes = self
            .tiers
            .iter()
            .find(|&&b| id.strip_prefix(self.id.as_str()) == Some(&format!("-{b}")))?;
        Some(TransformCodec::new(self, *bytes))
    }

    /// Serializes to safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, CodecError> {
        let (d, c) = (self.dim, self.vocabulary_labels.len());
        let tensors = vec![
            ("mean".to_owned(), vec![d], f32_bytes(&self.mean)),
            ("forward".to_owned(), vec![d, d], f32_bytes(&self.forward)),
            ("inverse".to_owned(), vec![d, d], f32_bytes(&self.inverse)),
            ("sigma".to_owned(), vec![d], f32_bytes(&self.sigma)),
            (
                "vocabulary".to_owned(),
                vec![c, d],
                f32_bytes(&self.vocabulary),
            ),
        ];
        let meta = HashMap::from([
            ("format".to_owned(), TRANSFORM_FORMAT.to_owned()),
            ("id".to_owned(), self.id.clone()),
            ("dim".to_owned(), d.to_string()),
            ("clip".to_owned(), self.clip.to_string()),
            (
                "tiers".to_owned(),
                serde_json::to_string(&self.tiers).map_err(file_err)?,
            ),
            ("training".to_owned(), self.training.to_string()),
            (
                "vocabulary_labels".to_owned(),
                serde_json::to_string(&self.vocabulary_labels).map_err(file_err)?,
            ),
        ]);
        write_f32(&tensors, meta)
    }

    /// Reads safetensors bytes, checking every shape.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, CodecError> {
        let (st, meta) = open(bytes, TRANSFORM_FORMAT)?;
        let get = |k: &'static str| meta.get(k).ok_or(CodecError::BadMetadata(k));
        let parse = |k: &'static str| -> Result<serde_json::Value, CodecError> {
            serde_json::from_str(get(k)?).map_err(|_| CodecError::BadMetadata(k))
        };
        let dim: usize = get("dim")?
            .parse()
            .map_err(|_| CodecError::BadMetadata("dim"))?;
        let clip: f32 = get("clip")?
            .parse()
            .map_err(|_| CodecError::BadMetadata("clip"))?;
        let tiers: Vec<usize> = serde_json::from_value(parse("tiers")?)
            .map_err(|_| CodecError::BadMetadata("tiers"))?;
        let vocabulary_labels: Vec<String> = serde_json::from_value(parse("vocabulary_labels")?)
            .map_err(|_| CodecError::BadMetadata("vocabulary_labels"))?;
        if !clip.is_finite() || clip <= 0.0 || tiers.is_empty() || !tiers.is_sorted() {
            return Err(CodecError::BadMetadata("tiers"));
        }
        let c = vocabulary_labels.len();
        Ok(Self {
            id: get("id")?.clone(),
            training: parse("training")?,
            dim,
            mean: read_f32(&st, "mean", &[dim])?,
            forward: read_f32(&st, "forward", &[dim, dim])?,
            inverse: read_f32(&st, "inverse", &[dim, dim])?,
            sigma: read_f32(&st, "sigma", &[dim])?,
            clip,
            tiers,
            vocabulary_labels,
            vocabulary: read_f32(&st, "vocabulary", &[c, dim])?,
        })
    }
}

/// Bits per coordinate for a budget of `bits` over axes of spread `sigma`
/// (descending): reverse water-filling, `b_i = clamp(round(log2 σ_i − θ))`
/// with the smallest θ whose total fits.
pub fn allocate_bits(sigma: &[f32], bits: usize) -> Vec<u32> {
    let at = |theta: f64| -> Vec<u32> {
        sigma
            .iter()
            .map(|&s| {
                let b = ((s.max(1e-30) as f64).log2() - theta).round();
                b.clamp(0.0, MAX_BITS as f64) as u32
            })
            .collect()
    };
    let total = |b: &[u32]| b.iter().map(|&x| x as usize).sum::<usize>();
    let (mut lo, mut hi) = (-64.0f64, 64.0f64);
    for _ in 0..80 {
        let mid = (lo + hi) / 2.0;
        if total(&at(mid)) > bits {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let mut b = at(hi);
    // Round-off can leave a coordinate past the last used one: keep the
    // kept coordinates a prefix, so `used` rows of the basis suffice.
    if let Some(last) = b.iter().rposition(|&x| x > 0) {
        b.truncate(last + 1);
    } else {
        b.clear();
    }
    b
}

/// One transform tier: a basis and a byte budget.
#[derive(Clone, Debug)]
pub struct TransformCodec {
    tag: CodecTag,
    dim: usize,
    code_len: usize,
    bits: Vec<u32>,
    step: Vec<f32>,
    encoder: Dense,
    decoder: Dense,
    // Coordinates → scores against the vocabulary, without the D-wide
    // decode: validation needs only the ranking, which the final
    // normalisation does not change.
    scorer: Dense,
    vocabulary_labels: Vec<String>,
    vocabulary: Vec<f32>,
    // Decoded codes by code (`decode_trusted` runs row by row): still
    // objects re-sent cost no forward pass.
    decoded: Decoded,
}

impl TransformCodec {
    /// The tier of `basis` that spends `bytes` per code.
    pub fn new(basis: &TransformBasis, bytes: usize) -> Result<Self, CodecError> {
        let d = basis.dim;
        let bits = allocate_bits(&basis.sigma, bytes * 8);
        let used = bits.len();
        if used == 0 || basis.sigma.len() != d {
            return Err(CodecError::Shape(format!(
                "transform {}: a budget of {bytes} bytes keeps no coordinate",
                basis.id
            )));
        }
        let step: Vec<f32> = bits
            .iter()
            .zip(&basis.sigma)
            .map(|(&b, &s)| 2.0 * basis.clip * s / (1u32 << b) as f32)
            .collect();
        let fwd = basis.forward[..used * d].to_vec();
        // y = F (x − μ) = F x − F μ.
        let bias: Vec<f32> = fwd
            .chunks_exact(d)
            .map(|r| -r.iter().zip(&basis.mean).map(|(a, m)| a * m).sum::<f32>())
            .collect();
        let encoder = Dense::new(d, used, fwd, bias, false);
        // x̂ = Σ_i y_i inverse_i + μ, as a [D, used] weight.
        let dec_w: Vec<f32> = (0..d)
            .flat_map(|j| (0..used).map(move |i| (i, j)))
            .map(|(i, j)| basis.inverse[i * d + j])
            .collect();
        let decoder = Dense::new(used, d, dec_w, basis.mean.clone(), false);
        let id = format!("{}-{bytes}", basis.id);
        let mut h = crc32fast::Hasher::new();
        h.update(id.as_bytes());
        h.update(&basis.clip.to_le_bytes());
        bits.iter().for_each(|b| h.update(&b.to_le_bytes()));
        for v in [
            &basis.mean,
            &basis.forward[..used * d].to_vec(),
            &basis.inverse[..used * d].to_vec(),
            &step,
        ] {
            v.iter().for_each(|x| h.update(&x.to_le_bytes()));
        }
        let mut vocabulary = basis.vocabulary.clone();
        vocabulary.chunks_exact_mut(d).for_each(normalize);
        // score_c = v_c · x̂ = Σ_i y_i (v_c · inverse_i) + v_c · μ.
        let c = vocabulary.len() / d;
        let inv = &basis.inverse[..used * d];
        let scorer_w = super::dense::matmul_transposed(&vocabulary, c, inv, used, d);
        let scorer_b = super::dense::matmul_transposed(&vocabulary, c, &basis.mean, 1, d);
        let scorer = Dense::new(used, c, scorer_w, scorer_b, false);
        Ok(Self {
            tag: CodecTag {
                id,
                fingerprint: h.finalize(),
            },
            dim: d,
            code_len: bytes,
            bits,
            step,
            encoder,
            decoder,
            scorer,
            vocabulary_labels: basis.vocabulary_labels.clone(),
            vocabulary,
            decoded: Decoded::default(),
        })
    }

    /// What names this tier.
    pub fn tag(&self) -> &CodecTag {
        &self.tag
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Bytes per code.
    pub fn code_len(&self) -> usize {
        self.code_len
    }

    /// Coordinates kept.
    pub fn coordinates(&self) -> usize {
        self.bits.len()
    }

    /// Bits of each kept coordinate.
    pub fn bits(&self) -> &[u32] {
        &self.bits
    }

    /// Labels of the validation vocabulary.
    pub fn vocabulary_labels(&self) -> &[String] {
        &self.vocabulary_labels
    }

    /// `C × D` unit-norm embeddings of the validation vocabulary.
    pub fn vocabulary(&self) -> &[f32] {
        &self.vocabulary
    }

    /// Encodes `rows` features (row-major `rows × D`, finite, checked by the
    /// caller) to `rows × code_len` bytes.
    pub(crate) fn encode_trusted(&self, features: &[f32], rows: usize) -> Vec<i8> {
        let mut x = features.to_vec();
        x.chunks_exact_mut(self.dim).for_each(normalize);
        let y = self.encoder.forward(&x, rows);
        let mut out = vec![0i8; rows * self.code_len];
        for (coords, code) in y
            .chunks_exact(self.bits.len())
            .zip(out.chunks_exact_mut(self.code_len))
        {
            let mut w = BitWriter::new(code);
            for ((&v, &b), &step) in coords.iter().zip(&self.bits).zip(&self.step) {
                if b == 0 {
                    continue;
                }
                let half = 1i64 << (b - 1);
                let q = ((v / step).floor() as i64).clamp(-half, half - 1);
                w.put((q + half) as u32, b);
            }
        }
        out
    }

    /// Scores `rows` codes against the validation vocabulary (`rows × C`),
    /// up to a positive factor per row: what ranking them needs.
    pub(crate) fn vocabulary_scores(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        self.scorer.forward(&self.coordinates_of(codes, rows), rows)
    }

    /// Decodes `rows × code_len` bytes to `rows × D` unit-norm features:
    /// the codes kept decoded are looked up, the others decoded row by row
    /// (so that a code's feature does not depend on its batch) and kept.
    pub(crate) fn decode_trusted(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        debug_assert_eq!(codes.len(), rows * self.code_len);
        self.decoded.decode(codes, self.code_len, self.dim, |c, r| {
            let mut x = self.decoder.forward_rowwise(&self.coordinates_of(c, r), r);
            x.chunks_exact_mut(self.dim).for_each(normalize);
            x
        })
    }

    /// Forgets the codes kept decoded, so the next decode runs the decoder.
    #[cfg(test)]
    pub(crate) fn forget_decoded(&self) {
        self.decoded.clear();
    }

    // The quantized coordinates of `rows` codes (`rows × coordinates`).
    fn coordinates_of(&self, codes: &[i8], rows: usize) -> Vec<f32> {
        let used = self.bits.len();
        let mut y = vec![0f32; rows * used];
        for (code, coords) in codes
            .chunks_exact(self.code_len)
            .zip(y.chunks_exact_mut(used))
        {
            let mut r = BitReader::new(code);
            for ((c, &b), &step) in coords.iter_mut().zip(&self.bits).zip(&self.step) {
                if b == 0 {
                    continue;
                }
                let q = r.take(b) as i64 - (1i64 << (b - 1));
                *c = (q as f32 + 0.5) * step;
            }
        }
        y
    }
}

/// Packs values of 1 to 8 bits, least significant bit first.
struct BitWriter<'a> {
    out: &'a mut [i8],
    at: usize,
}

impl<'a> BitWriter<'a> {
    fn new(out: &'a mut [i8]) -> Self {
        Self { out, at: 0 }
    }

    fn put(&mut self, v: u32, bits: u32) {
        for k in 0..bits {
            if v >> k & 1 == 1 {
                let (byte, bit) = (self.at / 8, self.at % 8);
                self.out[byte] = (self.out[byte] as u8 | 1 << bit) as i8;
            }
            self.at += 1;
        }
    }
}

/// Reads what [`BitWriter`] packed.
struct BitReader<'a> {
    code: &'a [i8],
    at: usize,
}

impl<'a> BitReader<'a> {
    fn new(code: &'a [i8]) -> Self {
        Self { code, at: 0 }
    }

    fn take(&mut self, bits: u32) -> u32 {
        let mut v = 0;
        for k in 0..bits {
            let (byte, bit) = (self.at / 8, self.at % 8);
            v |= ((self.code[byte] as u8 >> bit) as u32 & 1) << k;
            self.at += 1;
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_fill_the_budget_and_favour_the_wide_axes() {
        let sigma: Vec<f32> = (0..64).map(|i| 0.5f32.powf(i as f32 / 8.0)).collect();
        let b = allocate_bits(&sigma, 128);
        let total: u32 = b.iter().sum();
        assert!((120..=128).contains(&total), "{total} bits of 128: {b:?}");
        assert!(b.windows(2).all(|w| w[0] >= w[1]), "{b:?}");
        assert!(b[0] > *b.last().unwrap());
    }

    #[test]
    fn packed_bits_read_back() {
        let mut out = vec![0i8; 4];
        let vals = [(5u32, 3u32), (0, 1), (255, 8), (1, 1), (9, 4), (3, 2)];
        let mut w = BitWriter::new(&mut out);
        vals.iter().for_each(|&(v, b)| w.put(v, b));
        let mut r = BitReader::new(&out);
        for &(v, b) in &vals {
            assert_eq!(r.take(b), v);
        }
    }
}

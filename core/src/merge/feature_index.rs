//! [`FeatureIndex`]: unit features kept as the rows of one contiguous matrix,
//! so that comparing a batch of new nodes with the whole map is one blocked
//! matrix product (`matrixmultiply`'s GEMM) instead of a loop of dot products.

use rustc_hash::FxHashMap as HashMap;

use serde::{Deserialize, Serialize};

use crate::vector::dot;

/// Unit-norm features by id, as rows of one matrix.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FeatureIndex {
    // Row length; set by the first insert, and features of another length are
    // refused (they cannot be compared with the rest).
    dim: usize,
    #[serde(with = "crate::saved::f32s")]
    rows: Vec<f32>,
    // Row i holds the feature of ids[i].
    ids: Vec<u64>,
    row_of: HashMap<u64, usize>,
}

/// Fewer queries than this are compared row by row: a GEMM first copies
/// (packs) every row, which costs as much as a few dot products per row.
const GEMM_MIN_QUERIES: usize = 8;

/// Columns compared per GEMM call: the score block stays in cache (m × 2048 floats).
const BLOCK: usize = 2048;

impl FeatureIndex {
    /// Room for `more` rows of `dim` values without growing (a bulk load).
    pub fn reserve(&mut self, more: usize, dim: usize) {
        self.rows.reserve(more * dim);
        self.ids.reserve(more);
        self.row_of.reserve(more);
    }

    /// Number of features held.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Inserts or replaces the feature of `id`; false (and nothing stored)
    /// when its length differs from the features already held.
    pub fn upsert(&mut self, id: u64, feature: &[f32]) -> bool {
        if self.ids.is_empty() {
            self.dim = feature.len();
        }
        if feature.len() != self.dim || self.dim == 0 {
            self.remove(id);
            return false;
        }
        match self.row_of.get(&id) {
            Some(&r) => self.rows[r * self.dim..(r + 1) * self.dim].copy_from_slice(feature),
            None => {
                self.row_of.insert(id, self.ids.len());
                self.ids.push(id);
                self.rows.extend_from_slice(feature);
            }
        }
        true
    }

    /// Removes `id`'s feature (the last row moves into its place).
    pub fn remove(&mut self, id: u64) {
        let Some(r) = self.row_of.remove(&id) else {
            return;
        };
        let last = self.ids.len() - 1;
        if r != last {
            let moved = self.ids[last];
            self.ids[r] = moved;
            self.row_of.insert(moved, r);
            self.rows
                .copy_within(last * self.dim..(last + 1) * self.dim, r * self.dim);
        }
        self.ids.pop();
        self.rows.truncate(last * self.dim);
    }

    /// The ids in row order.
    pub fn ids(&self) -> &[u64] {
        &self.ids
    }

    /// The feature of `id`.
    pub fn get(&self, id: u64) -> Option<&[f32]> {
        let r = *self.row_of.get(&id)?;
        Some(&self.rows[r * self.dim..(r + 1) * self.dim])
    }

    /// For each query, the ids whose cosine with it is at least `min_cos`,
    /// best first (ties by id), at most `k` of them. Queries of the wrong
    /// length match nothing.
    pub fn top_matches(&self, queries: &[&[f32]], min_cos: f32, k: usize) -> Vec<Vec<(u64, f32)>> {
        let mut out = vec![Vec::new(); queries.len()];
        self.top_matches_into(queries, min_cos, k, &mut out);
        out
    }

    /// [`Self::top_matches`] merged into existing lists (best first, at
    /// most `k`): `out[i]` belongs to `queries[i]`.
    pub fn top_matches_into(
        &self,
        queries: &[&[f32]],
        min_cos: f32,
        k: usize,
        out: &mut [Vec<(u64, f32)>],
    ) {
        let valid: Vec<usize> = (0..queries.len())
            .filter(|&q| queries[q].len() == self.dim && self.dim > 0)
            .collect();
        if valid.is_empty() || self.ids.is_empty() || k == 0 {
            return;
        }
        if valid.len() < GEMM_MIN_QUERIES {
            // Too few queries to repay packing the rows for a GEMM.
            for &q in &valid {
                let hits = &mut out[q];
                for (j, row) in self.rows.chunks_exact(self.dim).enumerate() {
                    let s = dot(queries[q], row);
                    let floor = if hits.len() == k {
                        hits[k - 1].1
                    } else {
                        min_cos
                    };
                    if s >= floor {
                        insert_sorted(hits, (self.ids[j], s), k);
                    }
                }
            }
            return;
        }
        let m = valid.len();
        let a: Vec<f32> = valid
            .iter()
            .flat_map(|&q| queries[q].iter().copied())
            .collect();
        let mut scores = vec![0.0f32; m * BLOCK];
        for start in (0..self.ids.len()).step_by(BLOCK) {
            let n = BLOCK.min(self.ids.len() - start);
            let b = &self.rows[start * self.dim..(start + n) * self.dim];
            crate::vector::dots_abt(&a, m, b, n, self.dim, &mut scores);
            for (qi, &q) in valid.iter().enumerate() {
                let hits = &mut out[q];
                for (j, &s) in scores[qi * n..(qi + 1) * n].iter().enumerate() {
                    // Most scores fall below the bar or below the k-th best
                    // so far; only the rest touch the short sorted list.
                    let floor = if hits.len() == k {
                        hits[k - 1].1
                    } else {
                        min_cos
                    };
                    if s >= floor {
                        insert_sorted(hits, (self.ids[start + j], s), k);
                    }
                }
            }
        }
    }
}

// Inserts `hit` into `hits` (best first, ties by id, at most `k` long).
fn insert_sorted(hits: &mut Vec<(u64, f32)>, hit: (u64, f32), k: usize) {
    let at = hits
        .iter()
        .position(|h| hit.1 > h.1 || (hit.1 == h.1 && hit.0 < h.0))
        .unwrap_or(hits.len());
    if at < k {
        hits.insert(at, hit);
        hits.truncate(k);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_matches_agree_with_dot_products_across_blocks_and_removals() {
        let dim = 8;
        let feature = |i: u64| -> Vec<f32> {
            let mut f: Vec<f32> = (0..dim)
                .map(|j| ((i * 7 + j as u64 * 3) % 11) as f32 - 5.0)
                .collect();
            crate::vector::normalize(&mut f);
            f
        };
        let mut index = FeatureIndex::default();
        let n = BLOCK as u64 * 2 + 17;
        for i in 0..n {
            assert!(index.upsert(i, &feature(i)));
        }
        for i in (0..n).step_by(3) {
            index.remove(i);
        }
        assert!(!index.upsert(9999, &[1.0; 3]), "wrong length refused");
        let q = feature(5);
        let got = index.top_matches(&[&q], 0.9, 50);
        let mut want: Vec<(u64, f32)> = (0..n)
            .filter(|i| i % 3 != 0)
            .map(|i| (i, dot(&q, &feature(i))))
            .filter(|&(_, c)| c >= 0.9)
            .collect();
        want.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        want.truncate(50);
        assert_eq!(got[0].len(), want.len());
        for (g, w) in got[0].iter().zip(&want) {
            assert_eq!(g.0, w.0);
            assert!((g.1 - w.1).abs() < 1e-5);
        }
        // Enough queries for the GEMM path: the same answer for each.
        let many = vec![q.as_slice(); GEMM_MIN_QUERIES + 1];
        for hits in index.top_matches(&many, 0.9, 50) {
            assert_eq!(hits.len(), got[0].len());
            for (g, h) in got[0].iter().zip(&hits) {
                assert_eq!(g.0, h.0);
                assert!((g.1 - h.1).abs() < 1e-5);
            }
        }
        assert_eq!(index.get(5).map(<[f32]>::to_vec), Some(feature(5)));
        assert!(index.get(6).is_none());
    }
}

//! [`FeatureIndex`]: unit features kept as the rows of one contiguous matrix,
//! so that comparing a batch of new nodes with the whole map is one blocked
//! matrix product (`matrixmultiply`'s GEMM) instead of a loop of dot products.
//!
//! Ids with the very same feature (bit for bit) share one row. Matching
//! features are mostly a short code decoded (a coded node's, or a raw one
//! projected), so many nodes hold the same one: 1e6 noisy views of the
//! table's rows made 179,089 distinct 3-number codes, and a simulated team's
//! 257,402 coded nodes 424. A row is scored once for all the ids on it.

use rustc_hash::FxHashMap as HashMap;

use serde::{Deserialize, Serialize};

use crate::vector::{dot, hash_bits, same_bits};

/// Unit-norm features by id, as rows of one matrix, one row per distinct
/// feature.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(from = "SavedIndex")]
pub struct FeatureIndex {
    // Row length; set by the first insert, and features of another length are
    // refused (they cannot be compared with the rest).
    dim: usize,
    // The distinct features, row after row.
    rows: Vec<f32>,
    // Row r is the feature of `first[r]`, and of `more[r]` when others share it.
    first: Vec<u64>,
    more: HashMap<usize, Vec<u64>>,
    row_of: HashMap<u64, usize>,
    // A row's bits hashed → the row (a second row of the same hash, which
    // only a collision makes, is simply not shared).
    by_value: HashMap<u64, usize>,
}

// The saved form: the dimension, the rows, and each row's ids.
#[derive(Serialize, Deserialize)]
struct SavedIndex {
    dim: usize,
    #[serde(with = "crate::saved::f32s")]
    rows: Vec<f32>,
    first: Vec<u64>,
    more: Vec<(usize, Vec<u64>)>,
}

// Written as a `SavedIndex` is read, without copying the rows.
impl Serialize for FeatureIndex {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Borrowed<'a> {
            dim: usize,
            #[serde(with = "crate::saved::f32s")]
            rows: &'a [f32],
            first: &'a [u64],
            more: Vec<(usize, &'a [u64])>,
        }
        let mut more: Vec<(usize, &[u64])> = self
            .more
            .iter()
            .map(|(&r, ids)| (r, ids.as_slice()))
            .collect();
        more.sort_unstable_by_key(|(r, _)| *r);
        Borrowed {
            dim: self.dim,
            rows: &self.rows,
            first: &self.first,
            more,
        }
        .serialize(s)
    }
}

impl From<SavedIndex> for FeatureIndex {
    fn from(s: SavedIndex) -> Self {
        let mut out = Self {
            dim: s.dim,
            rows: s.rows,
            first: s.first,
            ..Self::default()
        };
        // Bytes that do not hold whole rows give an index of the rows they hold.
        let whole = out.rows.len().checked_div(out.dim).unwrap_or(0);
        out.first.truncate(whole);
        out.rows.truncate(whole * out.dim);
        for (r, &id) in out.first.iter().enumerate() {
            out.row_of.insert(id, r);
        }
        for (r, ids) in s.more {
            if r < whole && !ids.is_empty() {
                ids.iter().for_each(|&id| {
                    out.row_of.insert(id, r);
                });
                out.more.insert(r, ids);
            }
        }
        for r in 0..whole {
            let h = hash_bits(out.row(r));
            out.by_value.entry(h).or_insert(r);
        }
        out
    }
}

/// Fewer queries than this are compared row by row: a GEMM first copies
/// (packs) every row, which costs as much as a few dot products per row.
const GEMM_MIN_QUERIES: usize = 8;

/// Columns compared per GEMM call: the score block stays in cache (m × 2048 floats).
const BLOCK: usize = 2048;

impl FeatureIndex {
    /// Room for `more` ids of `dim` values without growing (a bulk load).
    pub fn reserve(&mut self, more: usize, dim: usize) {
        self.rows.reserve(more * dim);
        self.first.reserve(more);
        self.row_of.reserve(more);
    }

    /// Number of features held (ids, not distinct rows).
    pub fn len(&self) -> usize {
        self.row_of.len()
    }

    /// Number of distinct features held (the rows a search scores).
    pub fn distinct(&self) -> usize {
        self.first.len()
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.row_of.is_empty()
    }

    fn row(&self, r: usize) -> &[f32] {
        &self.rows[r * self.dim..(r + 1) * self.dim]
    }

    // Calls `f` with each id on row `r`.
    fn each_on_row(&self, r: usize, mut f: impl FnMut(u64)) {
        f(self.first[r]);
        if let Some(more) = self.more.get(&r) {
            more.iter().for_each(|&id| f(id));
        }
    }

    /// Inserts or replaces the feature of `id`; false (and nothing stored)
    /// when its length differs from the features already held.
    pub fn upsert(&mut self, id: u64, feature: &[f32]) -> bool {
        if self.row_of.is_empty() {
            self.dim = feature.len();
        }
        if feature.len() != self.dim || self.dim == 0 {
            self.remove(id);
            return false;
        }
        if let Some(&r) = self.row_of.get(&id) {
            if same_bits(self.row(r), feature) {
                return true;
            }
            self.remove(id);
        }
        let h = hash_bits(feature);
        match self.by_value.get(&h) {
            Some(&r) if same_bits(self.row(r), feature) => {
                self.more.entry(r).or_default().push(id);
                self.row_of.insert(id, r);
            }
            held => {
                let r = self.first.len();
                if held.is_none() {
                    self.by_value.insert(h, r);
                }
                self.first.push(id);
                self.rows.extend_from_slice(feature);
                self.row_of.insert(id, r);
            }
        }
        true
    }

    /// Removes `id`'s feature (a row no id holds any more gives its place
    /// to the last row).
    pub fn remove(&mut self, id: u64) {
        let Some(r) = self.row_of.remove(&id) else {
            return;
        };
        if let Some(more) = self.more.get_mut(&r) {
            if self.first[r] == id {
                self.first[r] = more.pop().unwrap_or(id);
            } else {
                more.retain(|&x| x != id);
            }
            if more.is_empty() {
                self.more.remove(&r);
            }
            return;
        }
        self.drop_row(r);
    }

    // Drops row `r` (no id holds it): the last row moves into its place.
    fn drop_row(&mut self, r: usize) {
        let h = hash_bits(self.row(r));
        if self.by_value.get(&h) == Some(&r) {
            self.by_value.remove(&h);
        }
        let last = self.first.len() - 1;
        if r != last {
            let moved = hash_bits(self.row(last));
            if let Some(at) = self.by_value.get_mut(&moved)
                && *at == last
            {
                *at = r;
            }
            self.rows
                .copy_within(last * self.dim..(last + 1) * self.dim, r * self.dim);
            self.first[r] = self.first[last];
            if let Some(more) = self.more.remove(&last) {
                self.more.insert(r, more);
            }
            let mut ids = Vec::new();
            self.each_on_row(r, |id| ids.push(id));
            for id in ids {
                self.row_of.insert(id, r);
            }
        }
        self.first.pop();
        self.rows.truncate(last * self.dim);
    }

    /// Every id held, row by row (the order [`Self::upsert`] rebuilds the
    /// same rows from).
    pub fn ids(&self) -> Vec<u64> {
        let mut out = Vec::with_capacity(self.len());
        for r in 0..self.first.len() {
            self.each_on_row(r, |id| out.push(id));
        }
        out
    }

    /// The feature of `id`.
    pub fn get(&self, id: u64) -> Option<&[f32]> {
        let r = *self.row_of.get(&id)?;
        Some(self.row(r))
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
        if valid.is_empty() || self.first.is_empty() || k == 0 {
            return;
        }
        if valid.len() < GEMM_MIN_QUERIES {
            // Too few queries to repay packing the rows for a GEMM.
            for &q in &valid {
                let hits = &mut out[q];
                for (j, row) in self.rows.chunks_exact(self.dim).enumerate() {
                    let s = dot(queries[q], row);
                    self.offer(hits, j, s, min_cos, k);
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
        for start in (0..self.first.len()).step_by(BLOCK) {
            let n = BLOCK.min(self.first.len() - start);
            let b = &self.rows[start * self.dim..(start + n) * self.dim];
            crate::vector::dots_abt(&a, m, b, n, self.dim, &mut scores);
            for (qi, &q) in valid.iter().enumerate() {
                let hits = &mut out[q];
                for (j, &s) in scores[qi * n..(qi + 1) * n].iter().enumerate() {
                    self.offer(hits, start + j, s, min_cos, k);
                }
            }
        }
    }

    // Offers row `r`'s ids at score `s` to `hits`. Most scores fall below
    // the bar or below the k-th best so far; only the rest touch the short
    // sorted list.
    fn offer(&self, hits: &mut Vec<(u64, f32)>, r: usize, s: f32, min_cos: f32, k: usize) {
        let floor = if hits.len() == k {
            hits[k - 1].1
        } else {
            min_cos
        };
        if s >= floor {
            self.each_on_row(r, |id| insert_sorted(hits, (id, s), k));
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

    #[test]
    fn ids_with_one_feature_share_a_row_through_removals_and_a_save() {
        let unit = |i: u64| -> Vec<f32> {
            let mut f: Vec<f32> = (0..4).map(|j| ((i + j) % 5) as f32 + 0.5).collect();
            crate::vector::normalize(&mut f);
            f
        };
        // Ids 0..30 hold five features (id % 5), so five rows.
        let mut index = FeatureIndex::default();
        for id in 0..30 {
            assert!(index.upsert(id, &unit(id % 5)));
        }
        assert_eq!((index.len(), index.distinct()), (30, 5));
        // The same feature again changes nothing; a new one moves the id.
        assert!(index.upsert(7, &unit(2)));
        assert!(index.upsert(8, &[1.0, 0.0, 0.0, 0.0]));
        assert_eq!((index.len(), index.distinct()), (30, 6));
        // Every id of a row scores; removing a row's first id keeps the others.
        index.remove(0);
        index.remove(3);
        let hits = index.top_matches(&[&unit(0)], 0.999, 100);
        let mut want: Vec<u64> = (1..30).filter(|i| i % 5 == 0).collect();
        want.sort_unstable();
        assert_eq!(hits[0].iter().map(|h| h.0).collect::<Vec<_>>(), want);
        // Emptying a row moves the last row into its place, ids and all.
        for id in (0..30).filter(|i| i % 5 == 1) {
            index.remove(id);
        }
        assert_eq!(index.distinct(), 5);
        for id in (0..30).filter(|&i| i % 5 != 1 && i != 0 && i != 3) {
            let want = if id == 8 {
                vec![1.0, 0.0, 0.0, 0.0]
            } else {
                unit(id % 5)
            };
            assert_eq!(index.get(id), Some(want.as_slice()), "id {id}");
        }
        // Upserting the ids row by row builds the same rows; so does a save.
        let mut again = FeatureIndex::default();
        for id in index.ids() {
            assert!(again.upsert(id, index.get(id).expect("held")));
        }
        let bytes = postcard::to_stdvec(&index).expect("saved");
        let loaded: FeatureIndex = postcard::from_bytes(&bytes).expect("loaded");
        for other in [&again, &loaded] {
            assert_eq!(
                (other.len(), other.distinct()),
                (index.len(), index.distinct())
            );
            assert_eq!(other.ids(), index.ids());
            for id in index.ids() {
                assert_eq!(other.get(id), index.get(id));
            }
            let q = unit(4);
            assert_eq!(
                other.top_matches(&[&q], 0.5, 50),
                index.top_matches(&[&q], 0.5, 50)
            );
        }
        // Shared rows still find a new id of their feature.
        let mut loaded = loaded;
        assert!(loaded.upsert(99, &unit(4)));
        assert_eq!(loaded.distinct(), index.distinct());
    }
}

//! [`FeatureIndex`]: unit features kept as the rows of a matrix, so that
//! comparing a batch of new nodes with the whole map is one blocked matrix
//! product (`matrixmultiply`'s GEMM, a block of rows made floats at a time)
//! instead of a loop of dot products.
//!
//! - A row is held as int8 codes and one scale (value = code × scale): a
//!   quarter of the floats' memory. A feature is held as the floats of its
//!   codes, so a matching feature is rounded once, when it comes (by at most
//!   half a step of max / 127 per value), and a feature already made of
//!   codes ([`FeatureIndex::get`]'s) is held as exactly those floats: copied
//!   from one index into another, saved and loaded, it does not move.
//! - A row's codes are one `Arc` ([`HeldRow`]): the global map's node of one
//!   robot node holds that node's very row ([`FeatureIndex::upsert_held`]),
//!   not a copy of it.
//! - Ids with the very same feature (bit for bit) share one row. Matching
//!   features are mostly a short code decoded (a coded node's, or a raw one
//!   projected), so many nodes hold the same one: 1e6 noisy views of the
//!   table's rows made 179,089 distinct 3-number codes, and a simulated
//!   team's 257,402 coded nodes 424. A row is scored once for all the ids on
//!   it.

use rustc_hash::FxHashMap as HashMap;
use std::hash::Hasher;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::vector::{PREFETCH_AHEAD, dot_i8, prefetch};

/// Unit-norm features by id, as rows of one matrix of codes, one row per
/// distinct feature.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(from = "SavedIndex")]
pub struct FeatureIndex {
    // Row length; set by the first insert, and features of another length are
    // refused (they cannot be compared with the rest).
    dim: usize,
    // The distinct features' codes, a row each (shared with other indexes'
    // rows of the same feature), and each row's scale.
    rows: Vec<Arc<[i8]>>,
    scales: Vec<f32>,
    // Row r is the feature of `first[r]`, and of `more[r]` when others share it.
    first: Vec<u64>,
    more: HashMap<usize, Vec<u64>>,
    row_of: HashMap<u64, usize>,
    // A row's codes and scale hashed → the row (a second row of the same
    // hash, which only a collision makes, is simply not shared).
    by_value: HashMap<u64, usize>,
}

// The saved form: the dimension, the rows (codes and scales), and each
// row's ids.
#[derive(Serialize, Deserialize)]
struct SavedIndex {
    dim: usize,
    #[serde(with = "crate::saved::i8s")]
    codes: Vec<i8>,
    #[serde(with = "crate::saved::f32s")]
    scales: Vec<f32>,
    first: Vec<u64>,
    more: Vec<(usize, Vec<u64>)>,
}

// Written as a `SavedIndex` is read, without copying the rows.
impl Serialize for FeatureIndex {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Borrowed<'a> {
            dim: usize,
            #[serde(with = "crate::saved::i8s")]
            codes: &'a [i8],
            #[serde(with = "crate::saved::f32s")]
            scales: &'a [f32],
            first: &'a [u64],
            more: Vec<(usize, &'a [u64])>,
        }
        let mut more: Vec<(usize, &[u64])> = self
            .more
            .iter()
            .map(|(&r, ids)| (r, ids.as_slice()))
            .collect();
        more.sort_unstable_by_key(|(r, _)| *r);
        // The saved form is the rows one after another.
        let codes: Vec<i8> = self.rows.iter().flat_map(|r| r.iter().copied()).collect();
        Borrowed {
            dim: self.dim,
            codes: &codes,
            scales: &self.scales,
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
            scales: s.scales,
            first: s.first,
            ..Self::default()
        };
        // Only whole rows that have a scale and an id count.
        let whole = s
            .codes
            .len()
            .checked_div(out.dim)
            .unwrap_or(0)
            .min(out.scales.len())
            .min(out.first.len());
        out.first.truncate(whole);
        out.scales.truncate(whole);
        if whole > 0 {
            out.rows = s
                .codes
                .chunks_exact(out.dim)
                .take(whole)
                .map(Arc::from)
                .collect();
        }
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
            let h = hash_row(out.codes(r), out.scales[r]);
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

// A row's codes and scale hashed (rows of the same bits hash alike).
fn hash_row(codes: &[i8], scale: f32) -> u64 {
    let mut h = rustc_hash::FxHasher::default();
    h.write(bytemuck::cast_slice(codes));
    h.write_u32(scale.to_bits());
    h.finish()
}

/// The float of code `c` under `scale`: the one rule of a held value.
fn value(c: i8, scale: f32) -> f32 {
    c as f32 * scale
}

/// The floats of a row's codes ([`value`] each).
pub(crate) fn floats_of(codes: &[i8], scale: f32) -> impl Iterator<Item = f32> + '_ {
    codes.iter().map(move |&c| value(c, scale))
}

/// The codes and scale a feature is held as (value = code × scale): those
/// whose floats are the feature's very bits when it is made of codes (a
/// held feature, copied or saved), else the nearest codes of max / 127.
pub(crate) fn held_codes(feature: &[f32]) -> (Vec<i8>, f32) {
    let mut codes = vec![0i8; feature.len()];
    let scale = super::query_index::quantize(feature, &mut codes);
    let exact = |codes: &[i8], s: f32| {
        codes
            .iter()
            .zip(feature)
            .all(|(&c, x)| value(c, s).to_bits() == x.to_bits())
    };
    if scale == 0.0 || exact(&codes, scale) {
        return (codes, scale);
    }
    // max / 127 of a row made of codes may round one step off its scale.
    // A fresh feature fails at its first values, so each try stops there.
    for s in [scale.next_up(), scale.next_down()] {
        let code = |v: f32| (v / s).round().clamp(-127.0, 127.0) as i8;
        if feature
            .iter()
            .all(|&v| value(code(v), s).to_bits() == v.to_bits())
        {
            return (feature.iter().map(|&v| code(v)).collect(), s);
        }
    }
    (codes, scale)
}

/// A feature as an index holds it: its codes (value = code × scale), shared.
#[derive(Clone, Debug)]
pub(crate) struct HeldRow {
    /// The codes; every index that holds this row holds this `Arc`.
    pub codes: Arc<[i8]>,
    /// The scale.
    pub scale: f32,
}

impl HeldRow {
    /// The row `feature` is held as ([`held_codes`]).
    pub fn of(feature: &[f32]) -> Self {
        let (codes, scale) = held_codes(feature);
        Self {
            codes: codes.into(),
            scale,
        }
    }

    /// Its floats ([`floats_of`]).
    pub fn floats(&self) -> Vec<f32> {
        self.values().collect()
    }

    /// Its floats, made one by one as read.
    pub fn values(&self) -> impl Iterator<Item = f32> + '_ {
        floats_of(&self.codes, self.scale)
    }

    /// Whether its floats are `feature`'s (as `floats() == feature`, with
    /// nothing made).
    pub fn holds(&self, feature: &[f32]) -> bool {
        self.codes.len() == feature.len() && self.values().zip(feature).all(|(a, &b)| a == b)
    }
}

impl FeatureIndex {
    /// Room for `more` ids without growing (a bulk load).
    pub fn reserve(&mut self, more: usize) {
        self.rows.reserve(more);
        self.scales.reserve(more);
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

    /// The floats `feature` is held as (what [`Self::get`] gives back once
    /// it is upserted).
    pub fn held_form(feature: &[f32]) -> Vec<f32> {
        let (codes, scale) = held_codes(feature);
        floats_of(&codes, scale).collect()
    }

    fn codes(&self, r: usize) -> &[i8] {
        &self.rows[r]
    }

    fn same_row(&self, r: usize, codes: &[i8], scale: f32) -> bool {
        self.scales[r].to_bits() == scale.to_bits() && self.codes(r) == codes
    }

    // Calls `f` with each id on row `r`.
    fn each_on_row(&self, r: usize, mut f: impl FnMut(u64)) {
        f(self.first[r]);
        if let Some(more) = self.more.get(&r) {
            more.iter().for_each(|&id| f(id));
        }
    }

    /// Inserts or replaces the feature of `id` (held as [`Self::held_form`]
    /// gives it); false (and nothing stored) when its length differs from
    /// the features already held.
    pub fn upsert(&mut self, id: u64, feature: &[f32]) -> bool {
        self.upsert_held(id, &HeldRow::of(feature))
    }

    /// The row `id`'s feature is held as (to be held by another index too).
    pub(crate) fn held(&self, id: u64) -> Option<HeldRow> {
        let r = *self.row_of.get(&id)?;
        Some(HeldRow {
            codes: self.rows[r].clone(),
            scale: self.scales[r],
        })
    }

    /// [`Self::upsert`] of a held row: a new row of the index is that very
    /// `Arc`, not a copy.
    pub(crate) fn upsert_held(&mut self, id: u64, row: &HeldRow) -> bool {
        let (codes, scale) = (&row.codes[..], row.scale);
        if self.row_of.is_empty() {
            self.dim = codes.len();
        }
        if codes.len() != self.dim || self.dim == 0 {
            self.remove(id);
            return false;
        }
        if let Some(&r) = self.row_of.get(&id) {
            if self.same_row(r, codes, scale) {
                return true;
            }
            self.remove(id);
        }
        let h = hash_row(codes, scale);
        match self.by_value.get(&h) {
            Some(&r) if self.same_row(r, codes, scale) => {
                self.more.entry(r).or_default().push(id);
                self.row_of.insert(id, r);
            }
            held => {
                let r = self.first.len();
                if held.is_none() {
                    self.by_value.insert(h, r);
                }
                self.first.push(id);
                self.rows.push(row.codes.clone());
                self.scales.push(scale);
                self.row_of.insert(id, r);
            }
        }
        true
    }

    /// Removes `id` (its row goes when no other id shares it).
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

    // Drops row `r`: the last row moves into its place.
    fn drop_row(&mut self, r: usize) {
        let h = hash_row(self.codes(r), self.scales[r]);
        if self.by_value.get(&h) == Some(&r) {
            self.by_value.remove(&h);
        }
        let last = self.first.len() - 1;
        if r != last {
            let moved = hash_row(self.codes(last), self.scales[last]);
            if let Some(at) = self.by_value.get_mut(&moved)
                && *at == last
            {
                *at = r;
            }
            self.rows.swap(r, last);
            self.scales[r] = self.scales[last];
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
        self.scales.pop();
        self.rows.pop();
    }

    /// Every id held, row by row (the order an upsert of each rebuilds the
    /// same rows in).
    pub fn ids(&self) -> Vec<u64> {
        let mut out = Vec::with_capacity(self.len());
        for r in 0..self.first.len() {
            self.each_on_row(r, |id| out.push(id));
        }
        out
    }

    /// The floats of `id`'s feature as held, made one by one as read (what
    /// [`Self::get`] collects).
    pub(crate) fn values(&self, id: u64) -> Option<impl Iterator<Item = f32> + '_> {
        let r = *self.row_of.get(&id)?;
        Some(floats_of(self.codes(r), self.scales[r]))
    }

    /// The feature of `id`, as held.
    pub fn get(&self, id: u64) -> Option<Vec<f32>> {
        self.values(id).map(Iterator::collect)
    }

    /// The cosine of unit `query` with `id`'s feature as held, summed from
    /// its codes: the one score of a single row, whatever else is asked.
    pub fn score(&self, id: u64, query: &[f32]) -> Option<f32> {
        let r = *self.row_of.get(&id)?;
        (query.len() == self.dim).then(|| dot_i8(query, self.codes(r)) * self.scales[r])
    }

    /// For each query, the ids whose cosine with it is at least `min_cos`,
    /// best first (ties by id), at most `k`.
    pub fn top_matches(&self, queries: &[&[f32]], min_cos: f32, k: usize) -> Vec<Vec<(u64, f32)>> {
        let mut out = vec![Vec::new(); queries.len()];
        self.top_matches_into(queries, min_cos, k, &mut out);
        out
    }

    /// [`Self::top_matches`] merged into `out` (one list per query, which may
    /// already hold hits from another index), so that several indexes can
    /// be searched into one answer.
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
            for &q in &valid {
                let hits = &mut out[q];
                for (j, codes) in self.rows.iter().enumerate() {
                    // Rows are allocations of their own: fetched ahead.
                    if let Some(ahead) = self.rows.get(j + PREFETCH_AHEAD) {
                        prefetch(ahead);
                    }
                    let s = dot_i8(queries[q], codes) * self.scales[j];
                    self.offer(hits, j, s, min_cos, k);
                }
            }
            return;
        }
        // Queries as one row-major matrix, rows made floats a block at a
        // time, scored block by block.
        let m = valid.len();
        let a: Vec<f32> = valid
            .iter()
            .flat_map(|&q| queries[q].iter().copied())
            .collect();
        // A block no longer than the rows: a small bucket searched by many
        // queries would otherwise zero (and fault in) megabytes of scores.
        let block = BLOCK.min(self.first.len());
        let mut scores = vec![0.0f32; m * block];
        let mut b = Vec::with_capacity(block * self.dim);
        for start in (0..self.first.len()).step_by(BLOCK) {
            let n = BLOCK.min(self.first.len() - start);
            b.clear();
            for r in start..start + n {
                if let Some(ahead) = self.rows.get(r + PREFETCH_AHEAD) {
                    prefetch(ahead);
                }
                b.extend(floats_of(self.codes(r), self.scales[r]));
            }
            crate::vector::dots_abt(&a, m, &b, n, self.dim, &mut scores);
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
    use rand::{Rng, SeedableRng};

    #[test]
    fn a_held_feature_is_held_again_as_its_very_bits() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for dim in [3usize, 40, 384] {
            for _ in 0..200 {
                let mut f: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
                crate::vector::normalize(&mut f);
                let held = FeatureIndex::held_form(&f);
                // Rounded by at most half a step of max / 127.
                let step = f.iter().fold(0.0f32, |m, v| m.max(v.abs())) / 127.0;
                assert!(
                    held.iter()
                        .zip(&f)
                        .all(|(h, x)| (h - x).abs() <= 0.5 * step * 1.001)
                );
                let again = FeatureIndex::held_form(&held);
                assert!(crate::vector::same_bits(&again, &held));
                // Copied into another index, it is the same bits.
                let (mut a, mut b) = (FeatureIndex::default(), FeatureIndex::default());
                a.upsert(1, &f);
                b.upsert(1, &a.get(1).expect("held"));
                assert_eq!(b.get(1), a.get(1));
                assert_eq!(
                    a.score(1, &f).map(f32::to_bits),
                    b.score(1, &f).map(f32::to_bits)
                );
            }
        }
    }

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
            .map(|i| {
                (
                    i,
                    crate::vector::dot(&q, &FeatureIndex::held_form(&feature(i))),
                )
            })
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
        assert_eq!(index.get(5), Some(FeatureIndex::held_form(&feature(5))));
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
            assert_eq!(
                index.get(id),
                Some(FeatureIndex::held_form(&want)),
                "id {id}"
            );
        }
        // Upserting the ids row by row builds the same rows; so does a save.
        let mut again = FeatureIndex::default();
        for id in index.ids() {
            assert!(again.upsert(id, &index.get(id).expect("held")));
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

//! [`AnnIndex`]: an inverted-file index (IVF) over the global nodes' query
//! rows, which proposes candidates for a query on a large map; the exact
//! scan then ranks only those ([`super::MapQuery::only`]).
//!
//! - The rows are split into lists by the nearest of a few hundred to a few
//!   thousand centroids (spherical k-means on a sample of the rows, about
//!   the square root of their number). A search scores the centroids, scans
//!   the `probe` nearest lists and proposes the rows nearest the query
//!   there. Features of one class of object sit together, so their
//!   neighbours are in few lists: on 1e6 clustered rows this finds the
//!   exact neighbours that an HNSW graph (`hnsw_rs`) missed, whatever its
//!   search width (see the README's *At scale*).
//! - Each list holds its raw rows by the query rows' own bytes (the robot
//!   graph node's `Arc`, shared, not copied) and the scale of their values,
//!   and its other rows as int8 codes on one scale (a quarter of the f32
//!   row), one after another; both scanned with the query scan's own SIMD
//!   loops (`query_index::dots_i8`, and `dots_i8_rows` for rows apart, which
//!   fetches rows ahead).
//! - It follows the [`QueryIndex`](super::QueryIndex) by snapshots
//!   ([`AnnIndex::follow`]): only the chunks written since the last one are
//!   read (known by their stamps), a row whose values changed moves to its
//!   nearest list again, a removed one leaves its list. The centroids are
//!   trained again (and every row placed again, the lists swapped in whole)
//!   when the lists the rule asks for are twice or half as many as there
//!   are (under the square root rule, when the rows have grown or shrunk
//!   four times over), so that lists stay about as long as there are lists.
//! - Candidates are node ids, never scores: the score a query answers is
//!   the exact one of the node as it is, so a lagging index costs recall
//!   (a node added since the last follow is not proposed), never a wrong
//!   score.

use std::cmp::{Ordering, Reverse};
use std::collections::BinaryHeap;
use std::sync::{Arc, Mutex, RwLock};

use rayon::prelude::*;
use rustc_hash::FxHashMap as HashMap;

use super::query_index::{QueryRows, SeenRows, dots_i8, dots_i8_rows};
use crate::vector::{dots_abt, hash_bits};

/// IVF parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AnnParams {
    /// Lists (centroids); 0 chooses about the square root of the rows at
    /// every training.
    pub lists: usize,
    /// Lists a search scans, the nearest to the query: this many, or as
    /// many as hold [`MIN_SCAN_ROWS`] rows on average if that is more.
    pub probe: usize,
}

impl Default for AnnParams {
    fn default() -> Self {
        Self { lists: 0, probe: 4 }
    }
}

/// Most lists: a search scores every centroid.
pub const MAX_LISTS: usize = 65_536;

impl AnnParams {
    /// Why these parameters cannot be used, if so.
    pub fn check(&self) -> Result<(), String> {
        if self.lists > MAX_LISTS {
            return Err(format!(
                "lists = {} must be at most {MAX_LISTS}",
                self.lists
            ));
        }
        if self.probe == 0 {
            return Err("probe must be positive".into());
        }
        Ok(())
    }

    // The lists to train for `rows` rows.
    fn lists_for(&self, rows: usize) -> usize {
        let auto = ((rows as f64).sqrt().round() as usize).max(1);
        let want = if self.lists == 0 { auto } else { self.lists };
        // A list per SAMPLE_PER_LIST rows at most: k-means needs rows to
        // place each centroid by.
        want.min(rows / SAMPLE_PER_LIST).clamp(1, MAX_LISTS)
    }
}

/// What one [`AnnIndex::follow`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FollowStats {
    /// Rows placed in a list (new rows and rows whose values changed).
    pub inserted: usize,
    /// Rows forgotten (removed from the map).
    pub removed: usize,
    /// Whether the centroids were trained again and every row placed.
    pub rebuilt: bool,
}

/// The query's and the centroids' codes' one scale, and a row's of its
/// own, so that the dot product of two codes is their cosine times a
/// constant and needs no norms (the rows are unit vectors, whose components
/// stay well inside ±0.4; a larger one is clamped, which only blurs a
/// candidate).
const ANN_SCALE: f32 = 127.0 / 0.4;

fn ann_codes(x: &[f32]) -> Vec<i8> {
    x.iter()
        .map(|v| (v * ANN_SCALE).round().clamp(-127.0, 127.0) as i8)
        .collect()
}

/// Rows of the training sample per list (faiss warns below 39).
const SAMPLE_PER_LIST: usize = 64;
/// k-means rounds.
const KMEANS_ROUNDS: usize = 10;
/// Rows scored against the centroids in one matrix product.
const BLOCK: usize = 1024;
/// The fewest rows a search scans (in lists of average length): on a
/// smaller map the lists are short, and a query's neighbours are spread over
/// more of them than `probe` (1e4 clustered rows make 100 lists: with this,
/// 21 are scanned).
pub const MIN_SCAN_ROWS: usize = 2048;
/// The fewest candidates a search proposes.
const MIN_PROPOSALS: usize = 30;

// Where a row is: its list, its place there (in the list's raw rows when
// `wire`), and a hash of its exact values (what tells that it changed).
// Whether it is raw is the top bit of `slot`: 16 bytes, not 24 (one per
// row of the map).
#[derive(Clone, Copy, Debug)]
struct Place {
    list: u32,
    slot: u32,
    print: u64,
}

// The bit of `Place::slot` that says the row is raw.
const WIRE_BIT: u32 = 1 << 31;

impl Place {
    fn new(list: u32, row: usize, wire: bool, print: u64) -> Self {
        // A list holds at most one row per map node, far fewer than 2^31.
        let row = u32::try_from(row).unwrap_or(u32::MAX) & !WIRE_BIT;
        let slot = if wire { row | WIRE_BIT } else { row };
        Self { list, slot, print }
    }

    // Its place in the list's rows of its kind.
    fn row(&self) -> usize {
        (self.slot & !WIRE_BIT) as usize
    }

    // Whether it is among the list's raw rows.
    fn wire(&self) -> bool {
        self.slot & WIRE_BIT != 0
    }
}

// A row as a list is given it: a raw row's bytes as the query row holds
// them (shared) and the scale of their values, any other's codes on
// ANN_SCALE.
enum AnnRow {
    Wire(Arc<[i8]>, f32),
    Codes(Vec<i8>),
}

impl AnnRow {
    // Row `slot` of `rows`, whose values are `row`.
    fn of(rows: &QueryRows, slot: usize, row: &[f32]) -> Self {
        match rows.wire_codes(slot) {
            Some((codes, scale)) => Self::Wire(codes, scale),
            None => Self::Codes(ann_codes(row)),
        }
    }
}

// One list's rows: those of their own codes one after another (scanned as
// one run of memory), the raw ones by their shared bytes.
#[derive(Clone, Debug, Default)]
struct List {
    ids: Vec<u64>,
    // ids.len() × dim codes on ANN_SCALE.
    codes: Vec<i8>,
    wire_ids: Vec<u64>,
    // Each raw row's bytes and the scale of their values.
    wire: Vec<(Arc<[i8]>, f32)>,
}

// A proposal: its score (ANN_SCALE × its cosine, about) and id; greater is
// better, ties to the lower id.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Proposal(f32, u64);

impl Eq for Proposal {}

impl Ord for Proposal {
    fn cmp(&self, o: &Self) -> Ordering {
        self.0.total_cmp(&o.0).then(o.1.cmp(&self.1))
    }
}

impl PartialOrd for Proposal {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

// The centroids and their lists.
#[derive(Clone, Debug, Default)]
struct Lists {
    dim: usize,
    // lists × dim, unit rows.
    centroids: Vec<f32>,
    // The centroids as codes on ANN_SCALE: what a search scores (a quarter
    // of the memory to read).
    centroid_codes: Vec<i8>,
    lists: Vec<List>,
    at: HashMap<u64, Place>,
}

impl Lists {
    fn insert(&mut self, id: u64, list: u32, held: AnnRow, print: u64) {
        self.remove(id);
        let l = &mut self.lists[list as usize];
        let (row, wire) = match held {
            AnnRow::Codes(codes) => {
                l.ids.push(id);
                l.codes.extend_from_slice(&codes);
                (l.ids.len() - 1, false)
            }
            AnnRow::Wire(bytes, scale) => {
                l.wire_ids.push(id);
                l.wire.push((bytes, scale));
                (l.wire_ids.len() - 1, true)
            }
        };
        self.at.insert(id, Place::new(list, row, wire, print));
    }

    // Takes `id` out of its list (the last row of its kind moves into its
    // place).
    fn remove(&mut self, id: u64) {
        let Some(p) = self.at.remove(&id) else {
            return;
        };
        let dim = self.dim;
        let l = &mut self.lists[p.list as usize];
        let r = p.row();
        let ids = if p.wire() {
            l.wire.swap_remove(r);
            &mut l.wire_ids
        } else {
            let last = l.ids.len() - 1;
            l.codes.copy_within(last * dim..(last + 1) * dim, r * dim);
            l.codes.truncate(last * dim);
            &mut l.ids
        };
        ids.swap_remove(r);
        if let Some(&moved) = ids.get(r)
            && let Some(m) = self.at.get_mut(&moved)
        {
            *m = Place::new(m.list, r, m.wire(), m.print);
        }
    }
}

/// An IVF index that follows a [`QueryIndex`](super::QueryIndex).
pub struct AnnIndex {
    params: AnnParams,
    // Searches read it; a follow writes its changes briefly, or swaps in
    // lists trained again.
    lists: RwLock<Lists>,
    // Taken by `follow` only (one follower at a time).
    seen: Mutex<SeenRows>,
}

impl std::fmt::Debug for AnnIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AnnIndex")
            .field("params", &self.params)
            .field("nodes", &self.len())
            .field("lists", &self.lists())
            .finish()
    }
}

impl AnnIndex {
    /// An empty index (call [`Self::follow`] to fill it).
    pub fn new(params: AnnParams) -> Self {
        Self {
            params,
            lists: RwLock::new(Lists::default()),
            seen: Mutex::new(SeenRows::default()),
        }
    }

    /// Its parameters.
    pub fn params(&self) -> AnnParams {
        self.params
    }

    /// Rows it holds (as of the last follow).
    pub fn len(&self) -> usize {
        self.lists.read().map_or(0, |l| l.at.len())
    }

    /// Whether it holds no row (a search then proposes nothing).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Lists (centroids) as last trained.
    pub fn lists(&self) -> usize {
        self.lists.read().map_or(0, |l| l.lists.len())
    }

    /// Brings the index up to `rows` (a later snapshot of the index it
    /// follows). Takes time in proportion to the rows written since the
    /// last call (all of them, and the training, the first time): run it
    /// off the async threads.
    pub fn follow(&self, rows: &QueryRows) -> FollowStats {
        let Ok(mut seen) = self.seen.lock() else {
            return FollowStats::default();
        };
        let changes = rows.changes_since(&mut seen);
        let Ok(held) = self.lists.read() else {
            return FollowStats::default();
        };
        let gone: Vec<u64> = changes
            .gone
            .iter()
            .copied()
            .filter(|id| held.at.contains_key(id))
            .collect();
        let mut fresh: Vec<(u64, std::borrow::Cow<'_, [f32]>, u64, usize)> = Vec::new();
        for &slot in &changes.slots {
            let Some((id, row)) = rows.row(slot) else {
                continue;
            };
            // What tells a row changed: a hash of its exact values.
            let print = hash_bits(&row);
            if held.at.get(&id).map(|p| p.print) != Some(print) {
                fresh.push((id, row, print, slot));
            }
        }
        let new_ids = fresh.iter().filter(|r| !held.at.contains_key(&r.0)).count();
        let live_after = held.at.len() + new_ids - gone.len();
        // Trained again once the lists the rule asks for are twice or half
        // as many as there are (the square root rule: four times the rows).
        let (want, have) = (self.params.lists_for(live_after), held.lists.len());
        let stale = have == 0 || held.dim != rows.dim() || want >= 2 * have || 2 * want <= have;
        if stale {
            drop(held);
            let built = build(&self.params, rows);
            let n = built.at.len();
            if let Ok(mut slot) = self.lists.write() {
                *slot = built;
            }
            return FollowStats {
                inserted: n,
                removed: gone.len(),
                rebuilt: true,
            };
        }
        // Placed outside the write lock: searches go on meanwhile.
        let feats: Vec<&[f32]> = fresh.iter().map(|r| r.1.as_ref()).collect();
        let nearest = nearest_lists(&held.centroids, held.dim, &feats);
        drop(held);
        let held: Vec<AnnRow> = fresh.iter().map(|r| AnnRow::of(rows, r.3, &r.1)).collect();
        if let Ok(mut lists) = self.lists.write() {
            for id in &gone {
                lists.remove(*id);
            }
            for ((r, list), h) in fresh.iter().zip(nearest).zip(held) {
                lists.insert(r.0, list, h, r.2);
            }
        }
        FollowStats {
            inserted: fresh.len(),
            removed: gone.len(),
            rebuilt: false,
        }
    }

    /// How many candidates a top-`k` query takes: three times `k`, and at
    /// least [`MIN_PROPOSALS`]: near-duplicate features (many views of one
    /// object) are too close for the int8 codes to order, so the exact
    /// ranking picks among more than `k`. Not more: each candidate is a
    /// lookup and a row read from anywhere on the heap. On clustered rows
    /// (`examples/ann_latency`) 30 kept recall@10 at 1.000 at 1e5 and 1e6
    /// rows, as 64 did, and a query at 1e5 took 0.098 to 0.103 ms (p50)
    /// against 0.128 to 0.136 ms.
    pub fn proposals(&self, k: usize) -> usize {
        (3 * k).max(MIN_PROPOSALS)
    }

    /// The candidates for a top-`k` query: up to [`Self::proposals`] node
    /// ids whose codes are nearest `query` (unit norm, the rows' length) in
    /// the `probe` lists whose centroids are nearest it, nearest first (ties
    /// by id); empty before the first follow.
    pub fn candidates(&self, query: &[f32], k: usize) -> Vec<u64> {
        let Ok(lists) = self.lists.read() else {
            return Vec::new();
        };
        if lists.lists.is_empty() || query.len() != lists.dim {
            return Vec::new();
        }
        let q = ann_codes(query);
        let mut scores = vec![0; lists.lists.len()];
        dots_i8(&q, &lists.centroid_codes, &mut scores);
        let mut near: Vec<(i32, usize)> = scores.iter().copied().zip(0..).collect();
        let per_list = (lists.at.len() / near.len()).max(1);
        let probe = self
            .params
            .probe
            .max(MIN_SCAN_ROWS.div_ceil(per_list))
            .min(near.len());
        near.select_nth_unstable_by(probe - 1, |a, b| b.cmp(a));
        let n = self.proposals(k);
        // The worst kept on top.
        let mut best: BinaryHeap<Reverse<Proposal>> = BinaryHeap::with_capacity(n + 1);
        let mut offer = |entry: Reverse<Proposal>| {
            if best.len() < n {
                best.push(entry);
            } else if best.peek().is_some_and(|w| entry < *w) {
                best.pop();
                best.push(entry);
            }
        };
        let mut codes: Vec<&[i8]> = Vec::new();
        for &(_, i) in &near[..probe] {
            let l = &lists.lists[i];
            scores.clear();
            scores.resize(l.ids.len(), 0);
            dots_i8(&q, &l.codes, &mut scores);
            for (&id, &s) in l.ids.iter().zip(&scores) {
                offer(Reverse(Proposal(s as f32 / ANN_SCALE, id)));
            }
            scores.clear();
            scores.resize(l.wire.len(), 0);
            codes.clear();
            codes.extend(l.wire.iter().map(|w| &w.0[..]));
            dots_i8_rows(&q, &codes, &mut scores);
            for ((&id, &s), w) in l.wire_ids.iter().zip(&scores).zip(&l.wire) {
                offer(Reverse(Proposal(s as f32 * w.1, id)));
            }
        }
        let mut out: Vec<Proposal> = best.into_iter().map(|r| r.0).collect();
        out.sort_unstable_by(|a, b| b.cmp(a));
        out.into_iter().map(|p| p.1).collect()
    }
}

// Lists for `rows`: centroids trained on a sample, every row placed.
fn build(params: &AnnParams, rows: &QueryRows) -> Lists {
    let (dim, len) = (rows.dim(), rows.len());
    let n = params.lists_for(len);
    // An evenly spread sample to train on (deterministic: the same rows
    // give the same centroids).
    let take = (n * SAMPLE_PER_LIST).min(len);
    let sample: Vec<_> = (0..take)
        .filter_map(|i| rows.row(i * len / take).map(|r| r.1))
        .collect();
    let sample: Vec<&[f32]> = sample.iter().map(|f| f.as_ref()).collect();
    let centroids = train(&sample, n, dim);
    let mut lists = Lists {
        dim,
        centroid_codes: ann_codes(&centroids),
        centroids,
        lists: vec![List::default(); n],
        at: HashMap::default(),
    };
    if len == 0 || dim == 0 {
        return lists;
    }
    lists.at.reserve(len);
    // A block of rows at a time: a row held as its bytes is made floats
    // here, and only a block of them is held at once.
    for start in (0..len).step_by(BUILD_BLOCK) {
        let block: Vec<_> = (start..len.min(start + BUILD_BLOCK))
            .filter_map(|s| rows.row(s).map(|(id, row)| (s, id, row)))
            .collect();
        let feats: Vec<&[f32]> = block.iter().map(|r| r.2.as_ref()).collect();
        let nearest = nearest_lists(&lists.centroids, dim, &feats);
        for ((slot, id, row), list) in block.iter().zip(nearest) {
            let held = AnnRow::of(rows, *slot, row);
            lists.insert(*id, list, held, hash_bits(row));
        }
    }
    lists
}

/// Rows placed at once by a build.
const BUILD_BLOCK: usize = 16_384;

// `n` unit centroids by spherical k-means on `sample`.
fn train(sample: &[&[f32]], n: usize, dim: usize) -> Vec<f32> {
    if sample.is_empty() || dim == 0 {
        return Vec::new();
    }
    let take = sample.len();
    // Seeded with every (take / n)th sample row.
    let mut centroids: Vec<f32> = (0..n)
        .flat_map(|i| sample[i * take / n].iter().copied())
        .collect();
    for _ in 0..KMEANS_ROUNDS {
        let nearest = nearest_lists(&centroids, dim, sample);
        let mut sums = vec![0.0f32; n * dim];
        let mut counts = vec![0usize; n];
        for (row, &c) in sample.iter().zip(&nearest) {
            let c = c as usize;
            counts[c] += 1;
            for (s, v) in sums[c * dim..(c + 1) * dim].iter_mut().zip(*row) {
                *s += v;
            }
        }
        // An empty list takes a row of the largest one's (then both split
        // what it held in the next round).
        for c in 0..n {
            if counts[c] == 0 {
                let big = (0..n).max_by_key(|&i| counts[i]).unwrap_or(0);
                let Some(pick) = sample
                    .iter()
                    .zip(&nearest)
                    .position(|(_, &l)| l as usize == big)
                else {
                    continue;
                };
                sums[c * dim..(c + 1) * dim].copy_from_slice(sample[pick]);
                counts[c] = 1;
                counts[big] = counts[big].saturating_sub(1);
            }
        }
        for (c, s) in sums.chunks_exact_mut(dim).enumerate() {
            crate::vector::normalize(s);
            if s.iter().any(|v| *v != 0.0) {
                centroids[c * dim..(c + 1) * dim].copy_from_slice(s);
            }
        }
    }
    centroids
}

// The nearest centroid of each row, by blocked matrix products on every core.
fn nearest_lists(centroids: &[f32], dim: usize, rows: &[&[f32]]) -> Vec<u32> {
    let n = centroids.len() / dim.max(1);
    if n == 0 {
        return vec![0; rows.len()];
    }
    rows.par_chunks(BLOCK)
        .flat_map_iter(|block| {
            let a: Vec<f32> = block.iter().flat_map(|r| r.iter().copied()).collect();
            let mut scores = vec![0.0f32; block.len() * n];
            dots_abt(&a, block.len(), centroids, n, dim, &mut scores);
            scores
                .chunks_exact(n)
                .map(|s| {
                    let mut best = 0;
                    for (j, &v) in s.iter().enumerate() {
                        if v > s[best] {
                            best = j;
                        }
                    }
                    best as u32
                })
                .collect::<Vec<u32>>()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::merge::{QueryIndex, ScanMode};
    use rand::{Rng, SeedableRng};
    use std::collections::HashSet;

    // Clustered unit rows: 50 centres plus noise, so that neighbours mean
    // something (on uniform random rows every point is as far as any
    // other); queries are drawn the same way, as a query for an object of
    // the map is near its views.
    struct Clusters(Vec<Vec<f32>>);

    impl Clusters {
        fn new(rng: &mut impl Rng, dim: usize) -> Self {
            Self(
                (0..50)
                    .map(|_| (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect())
                    .collect(),
            )
        }

        fn rows(&self, rng: &mut impl Rng, n: usize) -> Vec<Vec<f32>> {
            (0..n)
                .map(|_| {
                    let c = &self.0[rng.random_range(0..self.0.len())];
                    let mut v: Vec<f32> =
                        c.iter().map(|c| c + rng.random_range(-0.6..0.6)).collect();
                    crate::vector::normalize(&mut v);
                    v
                })
                .collect()
        }
    }

    fn recall(idx: &QueryIndex, ann: &AnnIndex, queries: &[Vec<f32>], k: usize) -> f64 {
        let snap = idx.snapshot();
        let mut hit = 0;
        for q in queries {
            let exact: HashSet<u64> = snap
                .top_k(q, k, None, ScanMode::Exact)
                .iter()
                .map(|s| s.id)
                .collect();
            let slots: Vec<usize> = ann
                .candidates(q, k)
                .iter()
                .filter_map(|&id| idx.slot(id))
                .collect();
            let got = snap.top_k(q, k, Some(&slots), ScanMode::Exact);
            hit += got.iter().filter(|s| exact.contains(&s.id)).count();
        }
        hit as f64 / (k * queries.len()) as f64
    }

    #[test]
    fn a_raw_row_is_held_as_its_own_bytes_and_found_beside_float_rows() {
        use crate::graph::QuantizedFeature;
        use crate::merge::QueryRow;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let dim = 48;
        let data = Clusters::new(&mut rng, dim);
        let mut idx = QueryIndex::default();
        let mut raw = Vec::new();
        // Every other row as the wire carries a raw feature (bytes of at
        // most 127 and a scale), the rest as floats.
        let mut add = |idx: &mut QueryIndex, id: u64, f: &[f32]| {
            if id % 2 == 1 {
                idx.upsert(id, f);
                return;
            }
            let max = f.iter().fold(0.0f32, |m, v| m.max(v.abs()));
            let bytes = f.iter().map(|v| (v / max * 127.0).round() as i8).collect();
            let q = QuantizedFeature::from_wire(max, bytes);
            idx.upsert_row(id, QueryRow::Wire(&q));
            raw.push((id, q));
        };
        for (i, f) in data.rows(&mut rng, 6_000).iter().enumerate() {
            add(&mut idx, i as u64, f);
        }
        let ann = AnnIndex::new(AnnParams::default());
        assert!(ann.follow(&idx.snapshot()).rebuilt);
        // Rows that come after the build are placed one by one.
        for (i, f) in data.rows(&mut rng, 300).iter().enumerate() {
            add(&mut idx, 10_000 + i as u64, f);
        }
        let next = ann.follow(&idx.snapshot());
        assert!(!next.rebuilt && next.inserted >= 300);
        assert_eq!(ann.len(), 6_300);
        let lists = ann.lists.read().unwrap();
        for (id, q) in &raw {
            let p = lists.at[id];
            assert!(p.wire(), "row {id} is held by its bytes");
            let held = &lists.lists[p.list as usize].wire[p.row()];
            assert!(Arc::ptr_eq(&held.0, &q.bytes), "row {id}");
        }
        drop(lists);
        let queries = data.rows(&mut rng, 40);
        assert!(recall(&idx, &ann, &queries, 10) >= 0.95);
        // Raw rows removed, and raw rows made float rows: every place still
        // names its row.
        for id in (0..2_000u64).step_by(4) {
            idx.remove(id);
        }
        let floats = data.rows(&mut rng, 100);
        for (i, f) in floats.iter().enumerate() {
            idx.upsert(2_000 + 2 * i as u64, f);
        }
        ann.follow(&idx.snapshot());
        assert_eq!(ann.len(), 6_300 - 500);
        let lists = ann.lists.read().unwrap();
        for (&id, p) in &lists.at {
            let l = &lists.lists[p.list as usize];
            let ids = if p.wire() { &l.wire_ids } else { &l.ids };
            assert_eq!(ids[p.row()], id);
            assert_eq!(l.codes.len(), l.ids.len() * dim);
        }
        assert!(!lists.at[&2_000].wire() && lists.at[&2_400].wire());
    }

    #[test]
    fn it_follows_inserts_changes_and_removals_and_finds_the_exact_neighbours() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let dim = 48;
        let data = Clusters::new(&mut rng, dim);
        let mut idx = QueryIndex::default();
        for (i, f) in data.rows(&mut rng, 12_000).iter().enumerate() {
            idx.upsert(i as u64, f);
        }
        let ann = AnnIndex::new(AnnParams::default());
        let first = ann.follow(&idx.snapshot());
        assert!(first.rebuilt);
        assert_eq!((first.inserted, ann.len()), (12_000, 12_000));
        // About the square root: a search scans 19 of them (MIN_SCAN_ROWS).
        assert_eq!(ann.lists(), 110);
        let queries = data.rows(&mut rng, 40);
        assert!(recall(&idx, &ann, &queries, 10) >= 0.95);

        // Nothing written: nothing to do.
        assert_eq!(ann.follow(&idx.snapshot()), FollowStats::default());

        // New rows, changed rows and removed rows.
        let more = data.rows(&mut rng, 400);
        for (i, f) in more.iter().enumerate() {
            idx.upsert(100_000 + i as u64, f);
        }
        for id in (0..12_000u64).step_by(40) {
            idx.upsert(id, &more[id as usize % more.len()]);
        }
        for id in 1000..1200u64 {
            idx.remove(id);
        }
        let next = ann.follow(&idx.snapshot());
        assert!(!next.rebuilt);
        assert_eq!(next.removed, 200);
        assert_eq!(next.inserted, 400 + 300 - 5);
        assert_eq!(ann.len(), idx.len());
        assert!(recall(&idx, &ann, &queries, 10) >= 0.95);
        // A removed node is never proposed once followed, and a moved one
        // is proposed once.
        for q in &queries {
            let c = ann.candidates(q, 20);
            assert_eq!(c.len(), ann.proposals(20));
            assert!(c.iter().all(|id| idx.slot(*id).is_some()), "{c:?}");
            assert_eq!(c.iter().collect::<HashSet<_>>().len(), c.len());
        }
    }

    #[test]
    fn a_small_map_is_scanned_in_enough_lists() {
        // 3000 rows make 46 lists (k-means places a list by 64 rows) of 65
        // rows: 32 of them hold MIN_SCAN_ROWS, whatever `probe` says.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let data = Clusters::new(&mut rng, 32);
        let mut idx = QueryIndex::default();
        for (i, f) in data.rows(&mut rng, 3000).iter().enumerate() {
            idx.upsert(i as u64, f);
        }
        let queries = data.rows(&mut rng, 40);
        let ann = AnnIndex::new(AnnParams { lists: 0, probe: 1 });
        ann.follow(&idx.snapshot());
        assert_eq!(ann.lists(), 46);
        assert!(recall(&idx, &ann, &queries, 10) >= 0.99);
    }

    #[test]
    fn the_lists_are_trained_again_when_twice_or_half_as_many_are_asked_for() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let dim = 16;
        let mut idx = QueryIndex::default();
        let ann = AnnIndex::new(AnnParams::default());
        let all = Clusters::new(&mut rng, dim).rows(&mut rng, 20_000);
        let mut rebuilt = Vec::new();
        for upto in [1000, 2000, 4000, 4500, 17_000, 20_000] {
            for (i, f) in all.iter().enumerate().take(upto) {
                idx.upsert(i as u64, f);
            }
            let s = ann.follow(&idx.snapshot());
            rebuilt.push(s.rebuilt);
            assert_eq!(ann.len(), upto);
        }
        // Lists asked for: 15 (a list by 64 rows), 31, 62, 67, 130 (the
        // square root), 141.
        assert_eq!(rebuilt, [true, true, true, false, true, false]);
        assert_eq!(ann.lists(), 130);
        // A fifth left: 62 asked for, trained again.
        for id in 4000..20_000u64 {
            idx.remove(id);
        }
        assert!(ann.follow(&idx.snapshot()).rebuilt);
        assert_eq!((ann.len(), ann.lists()), (4000, 62));
    }

    #[test]
    fn a_set_number_of_lists_is_reached_as_the_rows_grow() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let all = Clusters::new(&mut rng, 16).rows(&mut rng, 3000);
        let mut idx = QueryIndex::default();
        let ann = AnnIndex::new(AnnParams {
            lists: 40,
            probe: 4,
        });
        let mut lists = Vec::new();
        for upto in [1000, 3000] {
            for (i, f) in all.iter().enumerate().take(upto) {
                idx.upsert(i as u64, f);
            }
            ann.follow(&idx.snapshot());
            lists.push(ann.lists());
        }
        // 1000 rows place 15 lists; 3000 the 40 asked for.
        assert_eq!(lists, [15, 40]);
    }

    #[test]
    fn settings_out_of_range_are_refused() {
        let p = AnnParams { lists: 0, probe: 0 };
        assert!(p.check().unwrap_err().contains("probe"));
        let p = AnnParams {
            lists: MAX_LISTS + 1,
            probe: 4,
        };
        assert!(p.check().unwrap_err().contains("lists"));
        assert_eq!(AnnParams::default().check(), Ok(()));
    }
}

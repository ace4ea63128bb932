//! [`AnnIndex`]: an HNSW graph (the `hnsw_rs` crate) over the global nodes'
//! int8 query codes, which proposes candidates for a query on a large map;
//! the exact scan then ranks only those ([`super::MapQuery::only`]).
//!
//! - It follows the [`QueryIndex`](super::QueryIndex) by snapshots
//!   ([`AnnIndex::follow`]): only the chunks written since the last one are
//!   read (known by their stamps, so it holds no rows of its own), a row whose codes changed is inserted again, and a removed one
//!   is forgotten. HNSW cannot delete, so the graph keeps such dead points;
//!   they only propose a node the exact scan no longer finds (or finds with
//!   its new feature), and once they outnumber the live ones the graph is
//!   built again from the rows and swapped in whole.
//! - Candidates are node ids, never scores: the score a query answers is
//!   the exact one of the node as it is, so a lagging graph costs recall
//!   (a node added since the last follow is not proposed), never a wrong
//!   score.
//! - The graph holds the rows as int8 codes on one scale (a quarter of the
//!   f32 rows) and compares them by their dot product, with the query
//!   scan's own SIMD loop (`query_index::dots_i8_one`).

use std::collections::{HashMap, HashSet};
use std::hash::{Hash, Hasher};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, RwLock};

use hnsw_rs::anndists::dist::Distance;
use hnsw_rs::hnsw::Hnsw;

use super::query_index::{QueryRows, SeenRows, dots_i8_one};

/// HNSW parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AnnParams {
    /// Links per point and layer (HNSW's M; layer 0 keeps twice as many).
    pub m: usize,
    /// Candidates explored when a point is inserted.
    pub ef_construction: usize,
    /// Candidates explored by a search (at least the number asked for).
    pub ef_search: usize,
}

impl Default for AnnParams {
    fn default() -> Self {
        Self {
            m: 16,
            ef_construction: 100,
            ef_search: 32,
        }
    }
}

impl AnnParams {
    /// Why these parameters cannot be used, if so (`hnsw_rs` exits the
    /// process on an M over 256; smaller bounds keep the graph sane).
    pub fn check(&self) -> Result<(), String> {
        if !(2..=128).contains(&self.m) {
            return Err(format!("m = {} must be within 2..=128", self.m));
        }
        if self.ef_construction == 0 || self.ef_search == 0 {
            return Err("ef_construction and ef_search must be positive".into());
        }
        Ok(())
    }
}

/// What one [`AnnIndex::follow`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FollowStats {
    /// Points inserted (new rows and rows whose codes changed).
    pub inserted: usize,
    /// Rows forgotten (removed from the map).
    pub removed: usize,
    /// Whether the graph was built again from every row.
    pub rebuilt: bool,
}

/// The graph's codes: every row on one scale ([`ANN_SCALE`]), so that the
/// dot product of two codes is their cosine times a constant and a distance
/// needs no norms (the rows are unit vectors, whose components stay well
/// inside ±0.4; a larger one is clamped, which only blurs a candidate).
const ANN_SCALE: f32 = 127.0 / 0.4;

fn ann_codes(x: &[f32]) -> Vec<i8> {
    x.iter()
        .map(|v| (v * ANN_SCALE).round().clamp(-127.0, 127.0) as i8)
        .collect()
}

/// 1 - the cosine of two code rows, up to the codes' rounding.
#[derive(Clone, Copy, Debug, Default)]
struct CosineI8;

impl Distance<i8> for CosineI8 {
    fn eval(&self, a: &[i8], b: &[i8]) -> f32 {
        // Never below 0 (`hnsw_rs` asserts it), which rounding could give
        // a pair of nearly equal rows.
        (1.0 - dots_i8_one(a, b) as f32 / (ANN_SCALE * ANN_SCALE)).max(0.0)
    }
}

type Graph = Hnsw<'static, i8, CosineI8>;

// What the follower knows: what it last saw of the rows (stamps and ids,
// not the rows, so that a write does not copy a chunk for it), and the
// points in the graph, live or dead.
#[derive(Default)]
struct Followed {
    seen: SeenRows,
    points: usize,
}

/// An HNSW graph that follows a [`QueryIndex`](super::QueryIndex).
pub struct AnnIndex {
    params: AnnParams,
    // Swapped whole when it is built again; a search holds its own `Arc`.
    graph: RwLock<Option<Arc<Graph>>>,
    // Each live row's fingerprint of its codes as the graph holds them: a
    // search passes over the others (dead points). Written briefly by
    // `follow`, read by searches.
    live: RwLock<HashMap<u64, u64>>,
    // Taken by `follow` only (one follower at a time).
    followed: Mutex<Followed>,
    // Points in the graph, live or dead (as `Followed::points`, for searches).
    points: AtomicUsize,
}

impl std::fmt::Debug for AnnIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AnnIndex")
            .field("params", &self.params)
            .field("nodes", &self.len())
            .finish()
    }
}

/// Rows at least this many are inserted on every core; fewer on one, so a
/// follow beside ingest takes one core at most.
const PARALLEL_INSERT: usize = 10_000;

impl AnnIndex {
    /// An empty index (call [`Self::follow`] to fill it).
    pub fn new(params: AnnParams) -> Self {
        Self {
            params,
            graph: RwLock::new(None),
            live: RwLock::new(HashMap::new()),
            followed: Mutex::new(Followed::default()),
            points: AtomicUsize::new(0),
        }
    }

    /// Its parameters.
    pub fn params(&self) -> AnnParams {
        self.params
    }

    /// Live rows the graph holds (as of the last follow).
    pub fn len(&self) -> usize {
        self.live.read().map_or(0, |l| l.len())
    }

    /// Whether it holds no row (a search then proposes nothing).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Points in the graph, dead ones included.
    pub fn points(&self) -> usize {
        self.points.load(Ordering::Relaxed)
    }

    /// Brings the graph up to `rows` (a later snapshot of the index it
    /// follows). Takes time in proportion to the rows written since the
    /// last call (all of them the first time): run it off the async threads.
    pub fn follow(&self, rows: &QueryRows) -> FollowStats {
        let (Ok(mut f), Ok(live)) = (self.followed.lock(), self.live.read()) else {
            return FollowStats::default();
        };
        let changes = rows.changes_since(&mut f.seen);
        let mut stats = FollowStats::default();
        let gone: Vec<u64> = changes
            .gone
            .iter()
            .copied()
            .filter(|id| live.contains_key(id))
            .collect();
        stats.removed = gone.len();
        let mut fresh: Vec<(u64, Vec<i8>, u64)> = Vec::new();
        for &slot in &changes.slots {
            let Some((id, row)) = rows.row(slot) else {
                continue;
            };
            let print = fingerprint(row);
            if live.get(&id) != Some(&print) {
                fresh.push((id, ann_codes(row), print));
            }
        }
        let new_ids = fresh.iter().filter(|r| !live.contains_key(&r.0)).count();
        let live_after = live.len() + new_ids - gone.len();
        drop(live);
        let dead = (f.points + fresh.len()).saturating_sub(live_after);
        let graph = self.graph.read().ok().and_then(|g| g.clone());
        let rebuilt = match graph {
            Some(g) if dead <= live_after.max(1000) => {
                // Forget first, so that no search proposes a removed node.
                self.mark(&gone, &[]);
                insert(&g, fresh.iter().map(|r| (r.0, r.1.as_slice())));
                self.mark(&[], &fresh);
                f.points += fresh.len();
                stats.inserted = fresh.len();
                false
            }
            _ => {
                // No graph yet, or more dead points than live: build one from
                // every row and swap it in.
                let all: Vec<(u64, Vec<i8>, u64)> = (0..rows.len())
                    .filter_map(|s| rows.row(s))
                    .map(|(id, row)| (id, ann_codes(row), fingerprint(row)))
                    .collect();
                let g = Arc::new(Graph::new(
                    self.params.m,
                    all.len().max(1),
                    16,
                    self.params.ef_construction,
                    CosineI8,
                ));
                insert(&g, all.iter().map(|r| (r.0, r.1.as_slice())));
                if let (Ok(mut slot), Ok(mut live)) = (self.graph.write(), self.live.write()) {
                    *slot = Some(g);
                    *live = all.iter().map(|r| (r.0, r.2)).collect();
                }
                f.points = all.len();
                stats.inserted = all.len();
                true
            }
        };
        stats.rebuilt = rebuilt;
        self.points.store(f.points, Ordering::Relaxed);
        stats
    }

    // Forgets `gone` and records `fresh` as live.
    fn mark(&self, gone: &[u64], fresh: &[(u64, Vec<i8>, u64)]) {
        if let Ok(mut live) = self.live.write() {
            for id in gone {
                live.remove(id);
            }
            live.extend(fresh.iter().map(|r| (r.0, r.2)));
        }
    }

    /// How many candidates a top-`k` query takes: every one the search
    /// explored (`ef_search`), and at least twice `k`. Ranking them exactly
    /// costs microseconds, and near-duplicate features (many views of one
    /// object) are too close for the int8 codes to order: measured at 1e6
    /// clustered nodes, 20 candidates of a search of 256 gave recall@10
    /// 0.91.
    pub fn proposals(&self, k: usize) -> usize {
        (2 * k).max(self.params.ef_search)
    }

    /// The candidates for a top-`k` query: up to [`Self::proposals`]
    /// distinct node ids whose codes are nearest `query` (unit norm, the
    /// rows' length) by the graph, nearest first; empty before the first
    /// follow.
    pub fn candidates(&self, query: &[f32], k: usize) -> Vec<u64> {
        let n = self.proposals(k);
        let Some(g) = self.graph.read().ok().and_then(|g| g.clone()) else {
            return Vec::new();
        };
        let q = ann_codes(query);
        let Ok(live) = self.live.read() else {
            return Vec::new();
        };
        // Dead points and the repeats of a node whose codes changed take
        // places in the answer: ask for as many more as there are. (Not a
        // filter in the search: `hnsw_rs` then walks most of the graph.)
        let points = self.points.load(Ordering::Relaxed).max(live.len());
        let extra = n * (points - live.len()) / live.len().max(1);
        let want = n + n / 4 + extra;
        let mut seen = HashSet::with_capacity(want);
        g.search(&q, want, self.params.ef_search.max(want))
            .into_iter()
            .map(|nb| nb.d_id as u64)
            .filter(|id| live.contains_key(id) && seen.insert(*id))
            .take(n)
            .collect()
    }
}

fn insert<'a>(g: &Graph, rows: impl ExactSizeIterator<Item = (u64, &'a [i8])>) {
    if rows.len() >= PARALLEL_INSERT {
        let batch: Vec<(&[i8], usize)> = rows.map(|(id, c)| (c, id as usize)).collect();
        g.parallel_insert_slice(&batch);
    } else {
        for (id, codes) in rows {
            g.insert_slice((codes, id as usize));
        }
    }
}

// What tells a row changed: a hash of its exact values.
fn fingerprint(row: &[f32]) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for v in row {
        v.to_bits().hash(&mut h);
    }
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::merge::{QueryIndex, ScanMode};
    use rand::{Rng, SeedableRng};

    // Clustered unit rows: centres plus noise, so that neighbours mean
    // something (on uniform random rows every point is as far as any other).
    fn rows(rng: &mut impl Rng, n: usize, dim: usize) -> Vec<Vec<f32>> {
        let centres: Vec<Vec<f32>> = (0..50)
            .map(|_| (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        (0..n)
            .map(|i| {
                let mut v: Vec<f32> = centres[i % centres.len()]
                    .iter()
                    .map(|c| c + rng.random_range(-0.6..0.6))
                    .collect();
                crate::vector::normalize(&mut v);
                v
            })
            .collect()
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
                .candidates(q, 4 * k)
                .iter()
                .filter_map(|&id| idx.slot(id))
                .collect();
            let got = snap.top_k(q, k, Some(&slots), ScanMode::Exact);
            hit += got.iter().filter(|s| exact.contains(&s.id)).count();
        }
        hit as f64 / (k * queries.len()) as f64
    }

    #[test]
    fn it_follows_inserts_changes_and_removals_and_finds_the_exact_neighbours() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let dim = 48;
        let mut idx = QueryIndex::default();
        for (i, f) in rows(&mut rng, 3000, dim).iter().enumerate() {
            idx.upsert(i as u64, f);
        }
        let ann = AnnIndex::new(AnnParams::default());
        let first = ann.follow(&idx.snapshot());
        assert!(first.rebuilt);
        assert_eq!((first.inserted, ann.len()), (3000, 3000));
        let queries = rows(&mut rng, 40, dim);
        assert!(recall(&idx, &ann, &queries, 10) >= 0.95);

        // Nothing written: nothing to do.
        assert_eq!(ann.follow(&idx.snapshot()), FollowStats::default());

        // New rows, changed rows and removed rows.
        let more = rows(&mut rng, 400, dim);
        for (i, f) in more.iter().enumerate() {
            idx.upsert(10_000 + i as u64, f);
        }
        for id in (0..3000u64).step_by(10) {
            idx.upsert(id, &more[id as usize % more.len()]);
        }
        for id in 1000..1200u64 {
            idx.remove(id);
        }
        let next = ann.follow(&idx.snapshot());
        assert!(!next.rebuilt);
        assert_eq!(next.removed, 200);
        assert_eq!(next.inserted, 400 + 300 - 20);
        assert_eq!(ann.len(), idx.len());
        assert!(ann.points() > ann.len());
        assert!(recall(&idx, &ann, &queries, 10) >= 0.95);
        // A removed node is never proposed once followed.
        for q in &queries {
            let c = ann.candidates(q, 20);
            assert_eq!(c.len(), ann.proposals(20));
            assert!(c.iter().all(|id| idx.slot(*id).is_some()), "{c:?}");
        }
    }

    #[test]
    fn more_dead_points_than_live_ones_build_the_graph_again() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let dim = 16;
        let mut idx = QueryIndex::default();
        let ann = AnnIndex::new(AnnParams::default());
        for round in 0..4 {
            for (i, f) in rows(&mut rng, 1500, dim).iter().enumerate() {
                idx.upsert(i as u64, f);
            }
            let s = ann.follow(&idx.snapshot());
            assert_eq!(s.rebuilt, round == 0 || round == 2, "round {round}: {s:?}");
            assert_eq!(ann.len(), 1500);
        }
    }

    #[test]
    fn the_distance_is_one_minus_the_cosine_of_the_codes() {
        let d = CosineI8;
        let unit = |v: &[f32]| {
            let mut v = v.to_vec();
            crate::vector::normalize(&mut v);
            ann_codes(&v)
        };
        let (a, b) = (unit(&[0.3, 0.1, 0.2]), unit(&[0.1, 0.3, -0.2]));
        let want = 1.0 - crate::vector::cosine(&[0.3, 0.1, 0.2], &[0.1, 0.3, -0.2]);
        // Components above 0.4 are clamped: compare rows that stay below.
        let long: Vec<f32> = (0..70).map(|i| ((i % 17) as f32 - 8.0) / 60.0).collect();
        let other: Vec<f32> = (0..70).map(|i| ((i % 13) as f32 - 6.0) / 60.0).collect();
        let (l, o) = (unit(&long), unit(&other));
        let want_long = 1.0 - crate::vector::cosine(&long, &other);
        assert!(
            (d.eval(&l, &o) - want_long).abs() < 0.02,
            "{}",
            d.eval(&l, &o)
        );
        assert!(d.eval(&l, &l).abs() < 0.02);
        assert!(
            d.eval(&a, &b) > want - 0.3,
            "clamped rows still order sensibly"
        );
    }
}

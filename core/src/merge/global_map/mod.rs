//! [`GlobalMap`]: the nodes fused from every aligned robot, in the global frame.
//!
//! `saved.rs`: its saved form, chunk by chunk of ids, its features told by
//! how they are had back.

mod saved;

pub(crate) use saved::{Derived, LoadedChunk, LoadedHead, Space};

use std::collections::BTreeMap;

use crate::merge::spatial::Spatial;
use rstar::primitives::GeomWithData;
use serde::{Deserialize, Serialize};

use super::MatchIndex;
use super::edit_stamp::next_edit;
use super::feature_index::HeldRow;
use super::query_index::{QueryIndex, QueryRow, QueryRows, ScanMode};
use crate::graph::{NodeId, RobotName};
use crate::vector::normalize;

/// A global node's id; never reused, so clients can follow a node over time.
pub type GlobalNodeId = u64;

/// One robot's node that a global node was fused from.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Member {
    /// The robot.
    pub robot: RobotName,
    /// Its node id.
    pub node: NodeId,
}

/// An object of the global map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GlobalNode {
    /// Stable id.
    pub id: GlobalNodeId,
    /// Centre in the global frame: the mean of the members' centres.
    pub position: [f32; 3],
    /// Axis-aligned box size: the mean of the members' sizes.
    pub size: [f32; 3],
    /// The members' majority label.
    pub label: String,
    /// The robots' nodes fused into this one, in the order they joined.
    pub members: Vec<Member>,
}

impl GlobalNode {
    /// Whether `robot` contributed to this node.
    pub fn has_member_of(&self, robot: &RobotName) -> bool {
        self.members.iter().any(|m| &m.robot == robot)
    }
}

type Point = GeomWithData<[f32; 3], GlobalNodeId>;

// Squared distance, as `within` measures it.
fn distance2(a: [f32; 3], b: [f32; 3]) -> f32 {
    a.iter().zip(&b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// The grid (metres) the spatial index holds centres on: a fused node's
/// centre moves by millimetres each time a member is seen again, and on the
/// grid most of those moves leave the index as it is.
const GRID: f32 = 0.1;

/// Coordinates (metres) beyond which a centre is held as it is: an `f32`
/// step there (1 mm at 10 km, half a metre at UTM's 4,500 km) would make the
/// grid's rounding unbounded by [`GRID_REACH`].
const GRID_SPAN: f32 = 1.0e4;

/// How far a centre can lie from its point on the grid, at most: half a
/// cell's diagonal (0.087 m) with room for rounding within [`GRID_SPAN`].
const GRID_REACH: f32 = GRID;

/// Where the spatial index holds the centre `p`: on the [`GRID`], each
/// coordinate within [`GRID_SPAN`].
fn on_grid(p: [f32; 3]) -> [f32; 3] {
    p.map(|x| {
        if x.abs() <= GRID_SPAN {
            (x / GRID).round() * GRID
        } else {
            x
        }
    })
}

/// The spatial index's entry of the node `id` centred at `p`.
fn point(p: [f32; 3], id: GlobalNodeId) -> Point {
    Point::new(on_grid(p), id)
}

/// The global map: nodes, a spatial index over their centres, and edges
/// counted by how many robot edges support them.
#[derive(Clone, Debug, Default)]
pub struct GlobalMap {
    // Boxed, as a graph's nodes are (`graph::Nodes`): ids come in
    // ascending order, which leaves the B-tree's leaves half full.
    nodes: BTreeMap<GlobalNodeId, Box<GlobalNode>>,
    next_id: GlobalNodeId,
    // Each node's unit-norm mean of its members' unit features (what
    // queries rank by), the one copy, as rows that a query scans from a
    // snapshot ([`GlobalMap::query_plan`]).
    features: QueryIndex,
    // Centres for radius look-ups (fusion and `near` queries), each on the
    // grid (`point`); kept in step with `nodes` by every mutation below. Not
    // saved: its shape is never seen (`within` measures the centres
    // themselves and sorts), so a loaded map builds it again.
    index: Spatial<Point>,
    // (low, high) → number of robot edges that map onto it; the edge exists
    // while the count is positive, so removing one robot's edge keeps another's.
    edges: BTreeMap<(GlobalNodeId, GlobalNodeId), u32>,
    // Each node's feature in the matching space (what fusion and recognition
    // compare), bucketed by label, each bucket one matrix, so a batch of
    // robot nodes meets the buckets it can match in matrix products.
    matching: MatchIndex,
    // Chunk of ids (`saved::chunk_of`) → the edit stamp it took when a node
    // of it or an edge from one (its low end) last changed: every mutation
    // below takes one, so a chunk with the stamp it was saved with is the
    // chunk saved (`saved.rs`).
    stamps: BTreeMap<u64, u64>,
    // The stamp the head (the next id, the query rows' order, the matching
    // buckets) took when it last changed: by every mutation that inserts,
    // removes or sets a feature.
    head_stamp: u64,
    // Each chunk's robots with a member in it, as of the chunk's stamp
    // (`saved.rs`): a save asks for every chunk's, and a chunk unchanged
    // since is not walked again.
    robots_by_chunk: saved::RobotsByChunk,
}

/// A ranked query over the global map.
#[derive(Clone, Debug, PartialEq)]
pub struct MapQuery {
    /// The query feature (any norm but zero).
    pub embedding: Vec<f32>,
    /// Results wanted.
    pub k: usize,
    /// Only nodes this robot contributed to.
    pub robot: Option<RobotName>,
    /// Only nodes whose centre is within `radius` metres of `center`.
    pub near: Option<([f32; 3], f32)>,
    /// How the rows are scored.
    pub scan: ScanMode,
    /// Only these nodes (the candidates an ANN index proposed); with the
    /// filters above, the nodes that pass them all.
    pub only: Option<Vec<GlobalNodeId>>,
}

/// A query ready to run without the map: the rows as they were when it was
/// planned, and the slots its filters leave (None: every row).
#[derive(Clone, Debug)]
pub struct QueryPlan {
    rows: QueryRows,
    slots: Option<Vec<usize>>,
    embedding: Vec<f32>,
    k: usize,
    scan: ScanMode,
}

impl QueryPlan {
    /// The `k` best hits, best first (ties by id). Takes time in proportion
    /// to the rows: run it off the async threads.
    pub fn run(&self) -> Vec<QueryHit> {
        self.rows
            .top_k(&self.embedding, self.k, self.slots.as_deref(), self.scan)
            .into_iter()
            .map(|s| QueryHit {
                node: s.id,
                score: s.score,
            })
            .collect()
    }
}

/// One query result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QueryHit {
    /// The global node.
    pub node: GlobalNodeId,
    /// Cosine between the query and the node's feature.
    pub score: f32,
}

impl GlobalMap {
    /// Nodes in id order.
    pub fn nodes(&self) -> impl Iterator<Item = &GlobalNode> {
        self.nodes.values().map(|n| &**n)
    }

    /// The node `id`.
    pub fn node(&self, id: GlobalNodeId) -> Option<&GlobalNode> {
        self.nodes.get(&id).map(|n| &**n)
    }

    /// The node's feature (what queries rank by).
    pub fn feature(&self, id: GlobalNodeId) -> Option<std::borrow::Cow<'_, [f32]>> {
        self.features.get(id)
    }

    /// The node's feature in the matching space.
    pub fn match_feature(&self, id: GlobalNodeId) -> Option<Vec<f32>> {
        self.matching.get(id)
    }

    /// The cosine of unit `query` (in the matching space) with the node's
    /// matching feature ([`MatchIndex::score`]).
    pub fn match_score(&self, id: GlobalNodeId, query: &[f32]) -> Option<f32> {
        self.matching.score(id, query)
    }

    /// The query rows' index.
    #[cfg(test)]
    pub(crate) fn query_index(&self) -> &QueryIndex {
        &self.features
    }

    /// The index of matching features (for batched comparisons).
    pub fn matching_index(&self) -> &MatchIndex {
        &self.matching
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the map has no node.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Edges as (low, high), sorted.
    pub fn edges(&self) -> impl Iterator<Item = (GlobalNodeId, GlobalNodeId)> + '_ {
        self.edges.keys().copied()
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Ids of the nodes whose centre is within `radius` of `center`, sorted.
    pub fn within(&self, center: [f32; 3], radius: f32) -> Vec<GlobalNodeId> {
        // The index holds centres on the grid: look as much further, then
        // measure each centre itself.
        let reach = radius + GRID_REACH;
        let mut ids: Vec<GlobalNodeId> = self
            .index
            .locate_within_distance(center, reach * reach)
            .map(|p| p.data)
            .filter(|id| {
                self.nodes
                    .get(id)
                    .is_some_and(|n| distance2(n.position, center) <= radius * radius)
            })
            .collect();
        ids.sort_unstable();
        ids
    }

    /// The `k` nodes whose feature is most similar to the query, best first
    /// (ties by id).
    pub fn query(&self, q: &MapQuery) -> Vec<QueryHit> {
        self.query_plan(q).run()
    }

    /// What [`Self::query`] runs, taken from the map now and run later
    /// without it: the caller may release the map's lock before
    /// [`QueryPlan::run`]. The filters are applied here (they read the
    /// spatial index and the members).
    pub fn query_plan(&self, q: &MapQuery) -> QueryPlan {
        let mut embedding = q.embedding.clone();
        normalize(&mut embedding);
        let keep = |id: &GlobalNodeId| {
            q.robot
                .as_ref()
                .is_none_or(|r| self.nodes.get(id).is_some_and(|n| n.has_member_of(r)))
        };
        let ids: Option<Vec<GlobalNodeId>> = match (&q.only, q.near) {
            (Some(only), near) => {
                // Each node once, whatever the list repeats.
                let only: std::collections::BTreeSet<GlobalNodeId> = only.iter().copied().collect();
                Some(
                    only.into_iter()
                        .filter(|id| {
                            near.is_none_or(|(center, radius)| {
                                self.nodes.get(id).is_some_and(|n| {
                                    distance2(n.position, center) <= radius * radius
                                })
                            })
                        })
                        .collect(),
                )
            }
            (None, Some((center, radius))) => Some(self.within(center, radius)),
            (None, None) => q
                .robot
                .is_some()
                .then(|| self.nodes.keys().copied().collect()),
        };
        let slots = ids.map(|ids| {
            ids.into_iter()
                .filter(keep)
                .filter_map(|id| self.features.slot(id))
                .collect()
        });
        QueryPlan {
            rows: self.features.snapshot(),
            slots,
            embedding,
            k: q.k,
            scan: q.scan,
        }
    }

    /// The query rows as they are now (what an ANN index follows).
    pub fn query_rows(&self) -> QueryRows {
        self.features.snapshot()
    }

    /// The same ranking in the matching space: `q.embedding` must already be
    /// projected into it ([`super::TeamMap::query`] does that).
    pub fn query_matching(&self, q: &MapQuery) -> Vec<QueryHit> {
        let mut e = q.embedding.clone();
        normalize(&mut e);
        let only: Option<std::collections::HashSet<GlobalNodeId>> =
            q.only.as_ref().map(|o| o.iter().copied().collect());
        let keep = |n: &&GlobalNode| {
            q.robot.as_ref().is_none_or(|r| n.has_member_of(r))
                && only.as_ref().is_none_or(|o| o.contains(&n.id))
        };
        let score = |n: &GlobalNode| QueryHit {
            node: n.id,
            score: self.matching.score(n.id, &e).unwrap_or(-1.0),
        };
        let mut hits: Vec<QueryHit> = match q.near {
            Some((center, radius)) => self
                .within(center, radius)
                .into_iter()
                .filter_map(|id| self.node(id))
                .filter(keep)
                .map(score)
                .collect(),
            None => self.nodes().filter(keep).map(score).collect(),
        };
        let order =
            |a: &QueryHit, b: &QueryHit| b.score.total_cmp(&a.score).then(a.node.cmp(&b.node));
        // Select the k best first, so a large map is not sorted whole.
        if q.k < hits.len() {
            hits.select_nth_unstable_by(q.k, order);
            hits.truncate(q.k);
        }
        hits.sort_by(order);
        hits
    }

    /// Adds a node with a fresh id and returns the id.
    pub(crate) fn insert(
        &mut self,
        mut node: GlobalNode,
        feature: QueryRow<'_>,
        match_feature: &HeldRow,
    ) -> GlobalNodeId {
        let id = self.next_id;
        self.next_id += 1;
        self.touch(id);
        self.head_stamp = next_edit();
        node.id = id;
        self.features.upsert_row(id, feature);
        self.matching.upsert_held(id, &node.label, match_feature);
        self.index.insert(point(node.position, id));
        self.nodes.insert(id, Box::new(node));
        id
    }

    /// Mutable access to a node's members (the caller recomputes the rest).
    pub(crate) fn members_mut(&mut self, id: GlobalNodeId) -> Option<&mut Vec<Member>> {
        self.touch(id);
        self.nodes.get_mut(&id).map(|n| &mut n.members)
    }

    /// Sets what a node's members add up to but its query feature
    /// ([`Self::set_feature`]), moving it in the index.
    pub(crate) fn set_summary(
        &mut self,
        id: GlobalNodeId,
        position: [f32; 3],
        size: [f32; 3],
        label: String,
        match_feature: &[f32],
    ) {
        if !self.nodes.contains_key(&id) {
            return;
        }
        self.touch(id);
        self.head_stamp = next_edit();
        let Some(n) = self.nodes.get_mut(&id) else {
            return;
        };
        self.matching.upsert(id, &label, match_feature);
        if on_grid(n.position) != on_grid(position) {
            self.index.remove(&point(n.position, id));
            self.index.insert(point(position, id));
        }
        n.position = position;
        n.size = size;
        n.label = label;
    }

    /// Sets a node's query feature.
    pub(crate) fn set_feature(&mut self, id: GlobalNodeId, feature: &[f32]) {
        if self.nodes.contains_key(&id) {
            self.touch(id);
            self.head_stamp = next_edit();
            self.features.upsert(id, feature);
        }
    }

    /// Removes a node (its edges must already be gone).
    pub(crate) fn remove(&mut self, id: GlobalNodeId) -> Option<GlobalNode> {
        let n = *self.nodes.remove(&id)?;
        self.touch(id);
        self.head_stamp = next_edit();
        self.index.remove(&point(n.position, id));
        self.features.remove(id);
        self.matching.remove(id);
        Some(n)
    }

    /// Counts one more robot edge onto (a, b); true when the edge is new.
    pub(crate) fn add_edge(&mut self, a: GlobalNodeId, b: GlobalNodeId) -> bool {
        self.touch(a.min(b));
        let c = self.edges.entry((a.min(b), a.max(b))).or_insert(0);
        *c += 1;
        *c == 1
    }

    /// Counts one robot edge off (a, b); true when the edge is gone.
    pub(crate) fn remove_edge(&mut self, a: GlobalNodeId, b: GlobalNodeId) -> bool {
        let key = (a.min(b), a.max(b));
        self.touch(key.0);
        match self.edges.get_mut(&key) {
            Some(c) if *c > 1 => {
                *c -= 1;
                false
            }
            Some(_) => {
                self.edges.remove(&key);
                true
            }
            None => false,
        }
    }

    // Marks the chunk of `id` changed.
    fn touch(&mut self, id: GlobalNodeId) {
        self.stamps.insert(saved::chunk_of(id), next_edit());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    // `within` holds centres on the grid but answers by the centres
    // themselves: the same ids a scan of every node gives, as nodes move by
    // millimetres (most moves stay in their cell) and by metres.
    #[test]
    fn within_answers_by_the_centres_whatever_the_grid_holds() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut map = GlobalMap::default();
        let feature = [1.0f32, 0.0, 0.0];
        let row = HeldRow::of(&feature);
        let at = |rng: &mut rand_chacha::ChaCha8Rng| -> [f32; 3] {
            [(); 3].map(|_| rng.random_range(-3.0f32..3.0))
        };
        let add = |map: &mut GlobalMap, position: [f32; 3]| {
            let node = GlobalNode {
                id: 0,
                position,
                size: [0.1; 3],
                label: "chair".into(),
                members: Vec::new(),
            };
            map.insert(node, QueryRow::Floats(&feature), &row)
        };
        let ids: Vec<GlobalNodeId> = (0..300).map(|_| add(&mut map, at(&mut rng))).collect();
        let scan = |map: &GlobalMap, center: [f32; 3], radius: f32| -> Vec<GlobalNodeId> {
            map.nodes()
                .filter(|n| distance2(n.position, center) <= radius * radius)
                .map(|n| n.id)
                .collect()
        };
        for round in 0..400 {
            let id = ids[rng.random_range(0..ids.len())];
            let Some(was) = map.node(id).map(|n| n.position) else {
                continue;
            };
            let step = if round % 10 == 0 { 1.0 } else { 0.004 };
            let to = was.map(|x| x + rng.random_range(-step..step));
            map.set_summary(id, to, [0.1; 3], "chair".into(), &feature);
            let center = at(&mut rng);
            // Radii down to far less than a cell, and one node's own centre.
            for (c, r) in [(center, 0.5f32), (center, 0.03), (to, 0.0), (to, 0.051)] {
                assert_eq!(map.within(c, r), scan(&map, c, r), "round {round}");
            }
        }
        // Far from the origin (UTM-like coordinates, beyond the grid's span,
        // and either side of its edge) the same.
        for base in [4.5e6f32, 1.0e6, 2.0e5, 1.0e4, -1.0e4] {
            let far: Vec<GlobalNodeId> = (0..50)
                .map(|_| add(&mut map, at(&mut rng).map(|x| base + 0.2 * x)))
                .collect();
            for &id in &far {
                let Some(to) = map.node(id).map(|n| n.position.map(|x| x + 0.003)) else {
                    continue;
                };
                map.set_summary(id, to, [0.1; 3], "chair".into(), &feature);
                for r in [0.0f32, 0.05, 0.5] {
                    assert_eq!(map.within(to, r), scan(&map, to, r), "base {base}");
                }
            }
            for id in far {
                map.remove(id);
            }
        }
        // Removed nodes leave the index.
        for &id in &ids[..100] {
            map.remove(id);
        }
        assert_eq!(map.within([0.0; 3], 10.0), scan(&map, [0.0; 3], 10.0));
        assert_eq!(map.within([0.0; 3], 10.0).len(), 200);
    }
}

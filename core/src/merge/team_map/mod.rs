//! [`TeamMap`]: the robots' graphs, their alignments, and the global map
//! fused from them, updated delta by delta.
//!
//! - this file: the types, and [`TeamMap::apply`], which applies a delta and
//!   keeps the global map in step with it;
//! - [`links`]: the evidence between two robots' graphs (their feature
//!   matches, cached; the vote; the verdict), a function of the two robots'
//!   evidence (their graphs, each node's centre within `evidence_move`);
//! - [`evidence`]: negative evidence, what a hypothesis puts where the other
//!   robot mapped something else;
//! - [`alignment`]: the alignments the links give (a spanning tree from the
//!   anchor), and the decisions that move the map there;
//! - [`fusion`]: fusing a robot's nodes into global nodes and taking them out.

mod alignment;
mod evidence;
mod fusion;
mod links;
mod robots;
mod saved_bytes;
mod snapshot;

pub use saved_bytes::{PieceKey, SavedBytes, SavedPiece, Segments};
pub use snapshot::SnapshotError;

use std::collections::{BTreeMap, BTreeSet};

use rustc_hash::FxHashSet as HashSet;

use rstar::primitives::GeomWithData;
use serde::{Deserialize, Serialize};

use super::feature_index::HeldRow;
use super::{FeatureIndex, GlobalMap, GlobalNodeId, MapQuery, MatchIndex, MergeConfig, Transform};
use crate::codec::FeatureCodec;
use crate::graph::{CoGraph, Edge, Feature, GraphDelta, GraphError, Node, NodeId, RobotName};
use crate::merge::spatial::Spatial;

/// How a robot's frame was tied to the global frame, and on what evidence.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// Robot frame → global frame.
    pub transform: Transform,
    /// Feature matches the estimate started from.
    pub matched_pairs: usize,
    /// Matches that agree with the transform.
    pub inliers: usize,
    /// Inliers of the best hypothesis that contradicted it (negative
    /// evidence not ruling it out); 0 for the anchor.
    #[serde(default)]
    pub runner_up: usize,
    /// The other robot's nodes and this robot's that the transform puts
    /// where the other observed and mapped something else (negative
    /// evidence; a few, as missed and false detections make).
    #[serde(default)]
    pub conflicts: usize,
}

impl Alignment {
    /// The anchor's: the global frame itself, on no evidence.
    pub const ANCHOR: Self = Self {
        transform: Transform::IDENTITY,
        matched_pairs: 0,
        inliers: 0,
        runner_up: 0,
        conflicts: 0,
    };
}

/// Why an alignment was decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlignmentKind {
    /// The robot's frame is the global frame.
    Anchor,
    /// Recognized in an aligned robot's graph (`via`).
    Recognized,
    /// Its pending group joined the map through another member (`via`:
    /// the member it is linked to).
    Joined,
    /// An aligned robot's transform, re-estimated from its current evidence.
    Realigned,
    /// Its alignment no longer wins clearly (contradicted, or its link's
    /// robot withdrawn): its nodes left the map, and it is pending again.
    Withdrawn,
}

impl AlignmentKind {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Anchor => "anchor",
            Self::Recognized => "recognized",
            Self::Joined => "joined",
            Self::Realigned => "realigned",
            Self::Withdrawn => "withdrawn",
        }
    }

    /// Parses [`Self::as_str`].
    pub fn parse(s: &str) -> Option<Self> {
        [
            Self::Anchor,
            Self::Recognized,
            Self::Joined,
            Self::Realigned,
            Self::Withdrawn,
        ]
        .into_iter()
        .find(|k| k.as_str() == s)
    }
}

/// A decision to align `robot`, taken while its graph was at `robot_version`.
/// Stored, so that a restart replays it instead of searching again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignmentDecision {
    /// The robot aligned.
    pub robot: RobotName,
    /// Its graph's version when the decision was taken.
    pub robot_version: u64,
    /// The alignment (for [`AlignmentKind::Withdrawn`]: the one withdrawn).
    pub alignment: Alignment,
    /// Why.
    pub kind: AlignmentKind,
    /// For [`AlignmentKind::Recognized`] and [`AlignmentKind::Joined`]: the
    /// robot whose graph the link that placed it goes to.
    pub via: Option<RobotName>,
}

/// Whether [`TeamMap::apply`] searches for alignments or replays stored ones.
#[derive(Clone, Debug, PartialEq)]
pub enum AlignMode {
    /// Run place recognition for pending robots (live ingest).
    Search,
    /// Apply exactly these decisions, taken when the delta first arrived.
    Replay(Vec<AlignmentDecision>),
}

/// What changed in the global map during one [`TeamMap::apply`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MapChanges {
    /// Nodes created or changed.
    pub upserted: BTreeSet<GlobalNodeId>,
    /// Nodes removed.
    pub removed: BTreeSet<GlobalNodeId>,
    /// Edges that appeared.
    pub added_edges: BTreeSet<(GlobalNodeId, GlobalNodeId)>,
    /// Edges that disappeared.
    pub removed_edges: BTreeSet<(GlobalNodeId, GlobalNodeId)>,
}

impl MapChanges {
    /// Whether nothing changed.
    pub fn is_empty(&self) -> bool {
        self.upserted.is_empty()
            && self.removed.is_empty()
            && self.added_edges.is_empty()
            && self.removed_edges.is_empty()
    }

    fn upsert(&mut self, id: GlobalNodeId) {
        self.upserted.insert(id);
    }

    fn remove(&mut self, id: GlobalNodeId) {
        self.upserted.remove(&id);
        self.removed.insert(id);
    }

    fn edge_added(&mut self, e: (GlobalNodeId, GlobalNodeId)) {
        if !self.removed_edges.remove(&e) {
            self.added_edges.insert(e);
        }
    }

    fn edge_removed(&mut self, e: (GlobalNodeId, GlobalNodeId)) {
        if !self.added_edges.remove(&e) {
            self.removed_edges.insert(e);
        }
    }
}

/// The first-tier codes the coded nodes of a delta carried, by node id (a
/// first-tier code itself, or the anchor ahead of a higher tier's code in an
/// anchored [`crate::codec::CodecLadder`]), and the codec that made them.
/// When that codec is the matching codec, such a node is compared by its
/// code decoded: what a raw feature encoded by it would be compared by, with
/// no second codec pass. Its decoded tier feature, projected, would land
/// elsewhere for the nodes near the code's boundaries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Anchors {
    /// The codec of the anchors.
    pub codec: Option<crate::graph::CodecTag>,
    /// Anchor codes by node id.
    pub codes: BTreeMap<NodeId, Vec<i8>>,
}

/// The result of one accepted delta.
#[derive(Clone, Debug, PartialEq)]
pub struct IngestOutcome {
    /// The robot that sent the delta.
    pub robot: RobotName,
    /// The robot's new version.
    pub version: u64,
    /// Global nodes created from this robot's nodes.
    pub created: usize,
    /// This robot's nodes fused into existing global nodes.
    pub merged: usize,
    /// Alignment decisions taken during this delta (about this robot, and
    /// about any robot whose links it changed: alignments, re-alignments,
    /// withdrawals), in order.
    pub decisions: Vec<AlignmentDecision>,
    /// What changed in the global map.
    pub changes: MapChanges,
    /// The delta's nodes sent exactly as the robot's graph held them, with
    /// the matching feature they had (ascending): nothing about them
    /// changed, so the store keeps their rows as they are, and a replay
    /// without them builds the same map.
    pub unchanged: Vec<NodeId>,
}

impl IngestOutcome {
    // Counts one fusion of the delta's robot: Some(true) merged, Some(false) created.
    fn count(&mut self, fused: Option<bool>) {
        match fused {
            Some(true) => self.merged += 1,
            Some(false) => self.created += 1,
            None => {}
        }
    }
}

/// Why a delta cannot be merged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MergeError {
    /// The delta does not apply to the robot's graph.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// Merging needs dense features; codes must be decoded first.
    #[error("nodes[{0}].feature: a code; decode it before merging")]
    Coded(NodeId),
}

// A robot's node centres in its own frame, by node (what negative evidence
// looks up; saved with the robot).
pub(super) type Centres = Spatial<GeomWithData<[f32; 3], NodeId>>;

/// One robot as the team map knows it (saved by [`snapshot`]).
#[derive(Clone, Debug)]
pub struct RobotState {
    graph: CoGraph,
    heading: Option<f32>,
    alignment: Option<Alignment>,
    // Evidence of the latest failed attempt (matches, best inliers, runner-up
    // inliers), reported while the robot is pending.
    last_attempt: (usize, usize, usize),
    // Robot node → the global node it is fused into (aligned robots only).
    assigned: BTreeMap<NodeId, GlobalNodeId>,
    // Robot node → its feature in the matching space (see `TeamMap::new`),
    // bucketed by label: what other robots' nodes search (links), and the
    // one copy of each node's matching feature ([`RobotState::matching`]).
    index: MatchIndex,
    // Node centres in its own frame as the evidence holds them
    // (`evidence_at`): what negative evidence looks up.
    spatial: Centres,
    // Per node, the graph version at which its evidence last changed and
    // its centre then: what the links read. A node's evidence changes when
    // it is new, its label or matching feature changes, or it has moved
    // more than `evidence_move` from that centre; a smaller move (a
    // segmenter refining a box by millimetres) leaves every link as it is.
    evidence_at: BTreeMap<NodeId, (u64, [f32; 3])>,
    // The graph version of the robot's latest evidence change (a node's, a
    // removal, new explored cells, a new heading): links are cached by it.
    evidence: u64,
    // The kind of the latest decision about it (live or replayed).
    last_decision: Option<AlignmentKind>,
    // At least the distance of every node's centre from the robot's origin
    // (never lowered; made again from the graph on a load): the re-alignment
    // check's bound (`Transform::disagreement_bound`), so that a transform
    // moved by less than it needs leaves the robot's nodes unread.
    reach: f32,
    // Taken anew whenever the state can have changed (`robots.rs`).
    edit: u64,
}

/// The farthest of `nodes`' centres from the origin, or `from` if farther.
pub(super) fn reach<'a>(nodes: impl Iterator<Item = &'a crate::graph::Node>, from: f32) -> f32 {
    nodes
        .map(|n| nalgebra::Vector3::from(n.position).norm())
        .fold(from, f32::max)
}

impl RobotState {
    // Applies a checked delta to the graph and keeps the matching features,
    // their index, and the evidence (`evidence_at`, `spatial`, `evidence`)
    // in step. `heading_changed`: the delta sent a different heading.
    fn apply(
        &mut self,
        delta: &GraphDelta,
        matching: Vec<Vec<f32>>,
        evidence_move: f32,
        heading_changed: bool,
    ) -> Result<(), GraphError> {
        // Whether each node keeps the label it had: new evidence per node is
        // decided against the graph before it took the delta whole.
        let same_label: Vec<bool> = delta
            .nodes
            .iter()
            .map(|n| {
                self.graph
                    .nodes()
                    .get(&n.id)
                    .is_some_and(|o| o.label == n.label)
            })
            .collect();
        let explored = self.graph.explored().len();
        self.graph.apply(delta)?;
        self.reach = reach(delta.nodes.iter(), self.reach);
        let mut changed = heading_changed
            || !delta.removed_nodes.is_empty()
            || self.graph.explored().len() != explored;
        for id in &delta.removed_nodes {
            self.index.remove(u64::from(*id));
            if let Some((_, p)) = self.evidence_at.remove(id) {
                self.spatial.remove(&GeomWithData::new(p, *id));
            }
        }
        for ((n, m), same_label) in delta.nodes.iter().zip(matching).zip(same_label) {
            let same =
                same_label && self.index.get(u64::from(n.id)).as_deref() == Some(m.as_slice());
            let anchor = self.evidence_at.get(&n.id).map(|&(_, p)| p);
            let near = anchor.is_some_and(|p| distance(p, n.position) <= evidence_move);
            // The same feature under the same label is left as it is: an
            // upsert would move the bucket's sum by rounding, so a replay
            // without the unchanged nodes would build another one.
            if !same {
                self.index.upsert(u64::from(n.id), &n.label, &m);
            }
            if same && near {
                continue;
            }
            if let Some(p) = anchor {
                self.spatial.remove(&GeomWithData::new(p, n.id));
            }
            self.spatial.insert(GeomWithData::new(n.position, n.id));
            self.evidence_at.insert(n.id, (delta.seq, n.position));
            changed = true;
        }
        if changed {
            self.evidence = delta.seq;
        }
        Ok(())
    }

    // Every node's evidence taken where the graph has it now, as a new
    // version: what a robot whose nodes never moved would hold.
    fn settle(&mut self) {
        let version = self.graph.version() + 1;
        self.evidence_at = self
            .graph
            .nodes()
            .values()
            .map(|n| (n.id, (version, n.position)))
            .collect();
        self.spatial = Spatial::bulk_load_with_params(
            self.evidence_at
                .iter()
                .map(|(&id, &(_, p))| GeomWithData::new(p, id))
                .collect(),
        );
        self.evidence = version;
    }

    // Node `id`'s centre as the evidence holds it (within `evidence_move`
    // of the graph's).
    fn evidence_position(&self, id: NodeId) -> Option<[f32; 3]> {
        self.evidence_at.get(&id).map(|&(_, p)| p)
    }

    // Node `id`'s feature in the matching space.
    fn matching(&self, id: NodeId) -> Option<Vec<f32>> {
        self.index.get(u64::from(id))
    }

    // Node `id`'s matching row, for the global map to hold too.
    fn matching_row(&self, id: NodeId) -> Option<HeldRow> {
        self.index.held(u64::from(id))
    }

    // Whether node `id` has a feature in the matching space.
    fn has_matching(&self, id: NodeId) -> bool {
        self.index.contains(u64::from(id))
    }

    /// The robot's graph (features unit-norm, dense) in its own frame.
    pub fn graph(&self) -> &CoGraph {
        &self.graph
    }

    /// The latest compass heading the robot sent.
    pub fn heading(&self) -> Option<f32> {
        self.heading
    }

    /// Its alignment, once aligned.
    pub fn alignment(&self) -> Option<&Alignment> {
        self.alignment.as_ref()
    }

    /// (matched pairs, best inliers, runner-up inliers) of the latest failed
    /// alignment attempt.
    pub fn last_attempt(&self) -> (usize, usize, usize) {
        self.last_attempt
    }

    /// The kind of the latest alignment decision about it (`Withdrawn`
    /// while it is pending again after one).
    pub fn last_decision(&self) -> Option<AlignmentKind> {
        self.last_decision
    }

    /// The global node that robot node `id` is fused into.
    pub fn global_node_of(&self, id: NodeId) -> Option<GlobalNodeId> {
        self.assigned.get(&id).copied()
    }
}

/// Every robot's graph and the global map derived from them.
#[derive(Clone, Debug)]
pub struct TeamMap {
    config: MergeConfig,
    robots: robots::Robots,
    map: GlobalMap,
    // The robot whose frame is the global frame, once one is aligned.
    anchor: Option<RobotName>,
    // Features are compared in this codec's decoded space, so that raw and
    // coded nodes of one object agree: raw views of one class are far apart
    // (median cosine 0.51), decoded ones close (0.99). A raw feature takes a
    // pass through it (encode, then decode); a coded node is its first-tier
    // code decoded.
    matching_codec: Option<FeatureCodec>,
    // The evidence between each pair of robots (lower name first), cached
    // with the evidence versions it is of. Only live search uses it: replay
    // has the decisions.
    links: BTreeMap<(RobotName, RobotName), links::PairLink>,
    // What live search keeps between deltas beside the links.
    cache: alignment::SearchCache,
    // Global nodes whose query feature is due: refreshed once when a delta
    // is done, however often its fusion touched them (only matching
    // features steer fusion). Empty between deltas.
    query_stale: BTreeSet<GlobalNodeId>,
}

impl TeamMap {
    /// An empty team map that compares features as they are.
    pub fn new(config: MergeConfig) -> Self {
        Self {
            config,
            robots: robots::Robots::default(),
            map: GlobalMap::default(),
            anchor: None,
            matching_codec: None,
            links: BTreeMap::new(),
            cache: alignment::SearchCache::default(),
            query_stale: BTreeSet::new(),
        }
    }

    /// An empty team map that compares features in the decoded space of
    /// `codec`: a raw feature encoded and decoded, a coded node's first-tier
    /// code decoded.
    pub fn with_matching_codec(config: MergeConfig, codec: FeatureCodec) -> Self {
        Self {
            matching_codec: Some(codec),
            ..Self::new(config)
        }
    }

    // Each node's feature in the matching space, in `nodes` order. A node
    // that carried a code of the matching codec is matched by it decoded. A
    // node the robot sends again with the very feature its graph holds keeps
    // the matching feature it has. Only raw features are projected. Each is
    // given as the matching index holds it (`FeatureIndex::held_form`), so
    // what is compared with the held one is what would be held.
    fn matching_features(&self, delta: &GraphDelta, anchors: &Anchors) -> Vec<Vec<f32>> {
        let state = self.robots.get(&delta.robot);
        let known = |n: &Node| -> Option<Vec<f32>> {
            let state = state?;
            let held = state.graph.nodes().get(&n.id)?;
            (held.feature == n.feature).then(|| state.matching(n.id))?
        };
        let mut out: Vec<Option<Vec<f32>>> = vec![None; delta.nodes.len()];
        self.decode_anchors(delta, anchors, &mut out);
        // A known node's matching feature is held already: its held form is
        // itself, bit for bit, so it is not rounded to codes again.
        let mut held = vec![false; delta.nodes.len()];
        for ((m, n), h) in out.iter_mut().zip(&delta.nodes).zip(&mut held) {
            if m.is_none() {
                *m = known(n);
                *h = m.is_some();
            }
        }
        let fresh: Vec<std::borrow::Cow<'_, [f32]>> = delta
            .nodes
            .iter()
            .zip(&out)
            .filter(|(_, m)| m.is_none())
            .filter_map(|(n, _)| n.feature.dense())
            .collect();
        let fresh: Vec<&[f32]> = fresh.iter().map(|f| f.as_ref()).collect();
        let mut fresh = self.project(&fresh).into_iter();
        for m in &mut out {
            if m.is_none() {
                *m = fresh.next();
            }
        }
        out.into_iter()
            .zip(held)
            .filter_map(|(m, h)| m.map(|m| if h { m } else { FeatureIndex::held_form(&m) }))
            .collect()
    }

    // Fills `out` (in `delta.nodes` order) with the decoded anchors of the
    // nodes that carried one of the matching codec: already in its decoded
    // space, so not projected again.
    fn decode_anchors(&self, delta: &GraphDelta, anchors: &Anchors, out: &mut [Option<Vec<f32>>]) {
        let Some(codec) = &self.matching_codec else {
            return;
        };
        if anchors.codes.is_empty() || anchors.codec.as_ref() != Some(codec.tag()) {
            return;
        }
        let at: Vec<usize> = (0..delta.nodes.len())
            .filter(|&i| anchors.codes.contains_key(&delta.nodes[i].id))
            .collect();
        let flat: Vec<i8> = at
            .iter()
            .flat_map(|&i| anchors.codes[&delta.nodes[i].id].iter().copied())
            .collect();
        // Anchors of another length than the codec's are not its codes.
        let Ok(decoded) = codec.decode_batch(codec.tag(), &flat, at.len()) else {
            return;
        };
        for (&i, m) in at.iter().zip(decoded.chunks_exact(codec.dim())) {
            out[i] = Some(m.to_vec());
        }
    }

    // `features` in the matching space: through the matching codec when
    // there is one and they fit it, as they are otherwise.
    fn project(&self, features: &[&[f32]]) -> Vec<Vec<f32>> {
        let plain = || features.iter().map(|f| f.to_vec()).collect();
        let Some(codec) = &self.matching_codec else {
            return plain();
        };
        if features.is_empty() || features.iter().any(|f| f.len() != codec.dim()) {
            return plain();
        }
        let flat: Vec<f32> = features.iter().flat_map(|f| f.iter().copied()).collect();
        let decoded = codec
            .encode_batch(&flat, features.len())
            .and_then(|c| codec.decode_batch(codec.tag(), &c, features.len()));
        match decoded {
            Ok(d) => d.chunks_exact(codec.dim()).map(<[f32]>::to_vec).collect(),
            Err(_) => plain(),
        }
    }

    /// The thresholds in use.
    pub fn config(&self) -> &MergeConfig {
        &self.config
    }

    /// The global map.
    pub fn map(&self) -> &GlobalMap {
        &self.map
    }

    /// Robots by name.
    pub fn robots(&self) -> &BTreeMap<RobotName, RobotState> {
        &self.robots
    }

    /// One robot.
    pub fn robot(&self, name: &RobotName) -> Option<&RobotState> {
        self.robots.get(name)
    }

    /// The robot whose frame is the global frame.
    pub fn anchor(&self) -> Option<&RobotName> {
        self.anchor.as_ref()
    }

    /// The pending robots each pending robot is linked with (its pending
    /// group, without itself), by name.
    pub fn pending_group(&self, robot: &RobotName) -> Vec<RobotName> {
        if self.robots.get(robot).is_none_or(|s| s.alignment.is_some()) {
            return Vec::new();
        }
        let mut group = self.group_of(robot);
        group.retain(|r| r != robot);
        group
    }

    /// Ranks the global map against `q`. With a matching codec the query is
    /// projected through it and compared with the nodes' matching features,
    /// so raw and coded nodes score on one scale (a decoded feature sits near
    /// its class centre and would outscore raw views in the raw space).
    pub fn query(&self, q: &MapQuery) -> Vec<super::QueryHit> {
        let Some(codec) = &self.matching_codec else {
            return self.map.query(q);
        };
        let projected = codec
            .encode(&q.embedding)
            .and_then(|c| codec.decode(codec.tag(), &c));
        match projected {
            Ok(embedding) => self.map.query_matching(&MapQuery {
                embedding,
                ..q.clone()
            }),
            Err(_) => self.map.query(q),
        }
    }

    /// Everything [`Self::apply`] could reject `delta` for, checked without
    /// changing anything.
    pub fn check(&self, delta: &GraphDelta) -> Result<(), MergeError> {
        if let Some(n) = delta
            .nodes
            .iter()
            .find(|n| matches!(n.feature, Feature::Code(_)))
        {
            return Err(MergeError::Coded(n.id));
        }
        match self.robots.get(&delta.robot) {
            Some(r) => r.graph.check(delta)?,
            None => CoGraph::new(delta.robot.clone()).check(delta)?,
        }
        Ok(())
    }

    /// Applies one robot's delta (dense features) whole or not at all, fuses
    /// the change into the global map when the robot is aligned, and then
    /// aligns and re-aligns what the evidence allows, as `mode` says.
    pub fn apply(
        &mut self,
        delta: &GraphDelta,
        mode: AlignMode,
    ) -> Result<IngestOutcome, MergeError> {
        self.apply_anchored(delta, mode, &Anchors::default())
    }

    /// [`Self::apply`], with the anchors some of the delta's nodes carried
    /// (their matching features, decoded by the matching codec).
    pub fn apply_anchored(
        &mut self,
        delta: &GraphDelta,
        mode: AlignMode,
        anchors: &Anchors,
    ) -> Result<IngestOutcome, MergeError> {
        self.check(delta)?;
        let mut delta = delta.clone();
        // Node order must not matter (the wire format groups coded and raw
        // nodes, a stored delta comes back by id): fusing in id order makes
        // live ingest and replay hand out the same global ids.
        delta.nodes.sort_by_key(|n| n.id);
        for n in &mut delta.nodes {
            n.feature.normalize();
        }
        let matching = self.matching_features(&delta, anchors);
        let robot = delta.robot.clone();
        let mut out = IngestOutcome {
            robot: robot.clone(),
            version: delta.seq,
            created: 0,
            merged: 0,
            decisions: Vec::new(),
            changes: MapChanges::default(),
            unchanged: Vec::new(),
        };
        let state = self.robots.get_or_insert_with(&robot, || RobotState {
            graph: CoGraph::new(robot.clone()),
            heading: None,
            alignment: None,
            last_attempt: (0, 0, 0),
            assigned: BTreeMap::new(),
            index: MatchIndex::default(),
            spatial: Spatial::new_with_params(),
            evidence_at: BTreeMap::new(),
            evidence: 0,
            last_decision: None,
            reach: 0.0,
            edit: 0,
        });
        let heading_changed = delta.heading.is_some() && delta.heading != state.heading;
        if delta.heading.is_some() {
            state.heading = delta.heading;
        }
        let aligned = state.alignment.is_some();
        // Nodes sent exactly as the graph holds them (a still object seen
        // again on the wire's centimetre grid), matched as before: nothing
        // about them changes, so they stay fused where they are, under the
        // same global ids.
        out.unchanged = delta
            .nodes
            .iter()
            .zip(&matching)
            .filter(|(n, m)| {
                state.graph.nodes().get(&n.id) == Some(*n)
                    && state.matching_row(n.id).is_some_and(|r| r.holds(m))
            })
            .map(|(n, _)| n.id)
            .collect();
        let unchanged: HashSet<NodeId> = out.unchanged.iter().copied().collect();
        // Added edges the graph lacked (or drops first): the ones to map anew.
        let fresh_edges: Vec<Edge> = delta
            .added_edges
            .iter()
            .filter(|e| !state.graph.edges().contains(e) || delta.removed_edges.contains(e))
            .copied()
            .collect();
        if aligned {
            self.unmap_delta(&delta, &unchanged, &mut out);
        }
        if let Some(state) = self.robots.get_mut(&robot) {
            state.apply(&delta, matching, self.config.evidence_move, heading_changed)?;
        }
        if aligned {
            self.remap_delta(&delta, &unchanged, &fresh_edges, &mut out);
        }
        match mode {
            AlignMode::Search => self.search(&robot, &mut out),
            AlignMode::Replay(decisions) => {
                for d in decisions {
                    self.enact(&d, &mut out);
                    out.decisions.push(d);
                }
            }
        }
        self.refresh_query_features();
        Ok(out)
    }

    // Before an aligned robot's delta: takes the nodes it removes or updates
    // (all it sends but the `unchanged`) out of their global nodes, and the
    // edges they touch off the map.
    fn unmap_delta(
        &mut self,
        delta: &GraphDelta,
        unchanged: &HashSet<NodeId>,
        out: &mut IngestOutcome,
    ) {
        let robot = &delta.robot;
        let Some(state) = self.robots.get(robot) else {
            return;
        };
        let affected: HashSet<NodeId> = delta
            .nodes
            .iter()
            .map(|n| n.id)
            .filter(|id| state.graph.nodes().contains_key(id) && !unchanged.contains(id))
            .chain(delta.removed_nodes.iter().copied())
            .collect();
        let mut unmapped: BTreeSet<Edge> = delta.removed_edges.iter().copied().collect();
        unmapped.extend(
            state
                .graph
                .edges()
                .iter()
                .filter(|e| affected.contains(&e.low()) || affected.contains(&e.high())),
        );
        for e in unmapped {
            self.unmap_edge(robot, e, &mut out.changes);
        }
        for id in affected {
            self.detach(robot, id, &mut out.changes);
        }
    }

    // After an aligned robot's delta: fuses its new and updated nodes (all
    // it sends but the `unchanged`) and maps the edges that touch them, and
    // its new edges.
    fn remap_delta(
        &mut self,
        delta: &GraphDelta,
        unchanged: &HashSet<NodeId>,
        fresh_edges: &[Edge],
        out: &mut IngestOutcome,
    ) {
        let robot = &delta.robot;
        let touched: HashSet<NodeId> = delta
            .nodes
            .iter()
            .map(|n| n.id)
            .filter(|id| !unchanged.contains(id))
            .collect();
        for n in &delta.nodes {
            if touched.contains(&n.id) {
                let fused = self.fuse(robot, n.id, &mut out.changes);
                out.count(fused);
            }
        }
        let Some(state) = self.robots.get(robot) else {
            return;
        };
        let mut remapped: BTreeSet<Edge> = fresh_edges.iter().copied().collect();
        remapped.extend(
            state
                .graph
                .edges()
                .iter()
                .filter(|e| touched.contains(&e.low()) || touched.contains(&e.high())),
        );
        for e in remapped {
            self.map_edge(robot, e, &mut out.changes);
        }
    }
}

// Euclidean distance between two points.
fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>().sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulation::{SimConfig, Simulation};

    /// A node sent again with the feature its graph holds keeps its
    /// matching feature bit for bit (no codec pass, whatever the delta's
    /// size); a node sent with a new feature gets that feature's projection.
    #[test]
    fn a_node_sent_again_with_its_feature_keeps_its_matching_feature() {
        let codec = crate::shipped::codec(crate::shipped::DEFAULT_CODEC)
            .and_then(Result::ok)
            .expect("the shipped codec");
        let sim = Simulation::generate(&crate::shipped::table(), &SimConfig::default());
        let first = sim.final_delta(0);
        assert!(
            first.nodes.len() >= 20,
            "a delta the codec's GEMM path takes"
        );
        let mut team = TeamMap::with_matching_codec(MergeConfig::default(), codec);
        team.apply(&first, AlignMode::Search).unwrap();
        let robot = first.robot.clone();
        let held = |team: &TeamMap, id| team.robots[&robot].matching(id).unwrap().to_vec();
        let (a, b) = (first.nodes[0].clone(), first.nodes[1].clone());
        let (before_a, before_b) = (held(&team, a.id), held(&team, b.id));
        // One node again, moved; the other with another node's feature.
        let mut again = GraphDelta::new(robot.clone(), 2);
        let mut moved = a.clone();
        moved.position[0] += 0.003;
        let mut changed = b.clone();
        changed.feature = first.nodes[2].feature.clone();
        again.nodes = vec![moved, changed.clone()];
        team.apply(&again, AlignMode::Search).unwrap();
        let bits = |f: &[f32]| f.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&held(&team, a.id)), bits(&before_a));
        assert_ne!(bits(&held(&team, b.id)), bits(&before_b));
        let Feature::Dense(mut f) = changed.feature else {
            panic!("the simulator sends dense features")
        };
        crate::vector::normalize(&mut f);
        let projected = FeatureIndex::held_form(&team.project(&[&f])[0]);
        assert_eq!(bits(&held(&team, b.id)), bits(&projected));
    }

    /// A coded node is compared by its first-tier code decoded, whatever
    /// tier it came at: a node at a higher tier of an anchored ladder
    /// matches as the same node sent at the first tier, bit for bit, and as
    /// its raw feature (which encodes to that code) does; its decoded tier
    /// feature, projected again, lands elsewhere.
    #[test]
    fn a_coded_node_is_matched_by_its_first_tier_code() {
        use crate::codec::{CodecLadder, CompressionPolicy, Compressor};
        let codec = crate::shipped::codec(crate::shipped::DEFAULT_CODEC)
            .and_then(Result::ok)
            .expect("the shipped codec");
        let ladder = crate::shipped::ladder(crate::shipped::DEFAULT_LADDER)
            .and_then(Result::ok)
            .expect("the shipped ladder");
        let sim = Simulation::generate(&crate::shipped::table(), &SimConfig::default());
        let raw = sim.final_delta(0);
        let mut coded = raw.clone();
        let stats = Compressor::new(&ladder, CompressionPolicy::default())
            .compress(&mut coded)
            .unwrap();
        assert!(stats.tiers[1..].iter().sum::<usize>() > 0, "{stats:?}");
        // The service's decode: each code to its tier's feature, the
        // first-tier codes aside.
        let decode = |delta: &GraphDelta, ladder: &CodecLadder| {
            let mut anchors = Anchors {
                codec: Some(codec.tag().clone()),
                ..Anchors::default()
            };
            let mut dense = delta.clone();
            for n in &mut dense.nodes {
                if let Feature::Code(c) = &n.feature {
                    anchors
                        .codes
                        .insert(n.id, ladder.anchor_of(c).unwrap().to_vec());
                    let f = ladder.decode_codes(ladder.tag(), &[c.as_slice()]).unwrap();
                    n.feature = Feature::Dense(f[0].clone());
                }
            }
            dense.codec = None;
            (dense, anchors)
        };
        let (dense, anchors) = decode(&coded, &ladder);
        let higher: Vec<NodeId> = coded
            .nodes
            .iter()
            .filter(|n| n.feature.code().is_some_and(|c| c.len() > codec.code_len()))
            .map(|n| n.id)
            .collect();
        // The same nodes as if each had come at the first tier.
        let mut first = coded.clone();
        for n in &mut first.nodes {
            if let Some(a) = anchors.codes.get(&n.id) {
                n.feature = Feature::Code(a.clone());
            }
        }
        let (first, first_anchors) = decode(&first, &ladder);
        let team = |delta: &GraphDelta, anchors: &Anchors| {
            let mut t = TeamMap::with_matching_codec(MergeConfig::default(), codec.clone());
            t.apply_anchored(delta, AlignMode::Search, anchors).unwrap();
            t
        };
        let at_first = team(&first, &first_anchors);
        let anchored = team(&dense, &anchors);
        let plain = team(&dense, &Anchors::default());
        let from_raw = team(&raw, &Anchors::default());
        let robot = raw.robot.clone();
        let held = |t: &TeamMap, id| t.robots[&robot].matching(id).unwrap().to_vec();
        let cos = |a: &[f32], b: &[f32]| crate::vector::cosine(a, b);
        let (mut moved, mut as_raw) = (0, 0);
        for id in &higher {
            let want = held(&at_first, *id);
            assert_eq!(held(&anchored, *id), want, "node {id}");
            moved += usize::from(cos(&held(&plain, *id), &want) < 0.999);
            as_raw += usize::from(cos(&held(&from_raw, *id), &want) > 0.99999);
        }
        assert!(
            moved > 0,
            "without anchors some tier nodes would match elsewhere"
        );
        // The raw features are encoded in another batch than the robot's, so
        // a code may round otherwise now and then.
        assert!(
            as_raw * 10 >= higher.len() * 9,
            "{as_raw} of {} match as raw",
            higher.len()
        );
    }

    /// A global node of one raw robot node holds that node's very bytes as
    /// its query row and its very matching row, not copies of them: as it is
    /// fused, and after a save and a load.
    #[test]
    fn a_node_of_one_member_holds_its_members_rows_themselves() {
        use crate::wire::{AcceptRules, DeltaBody, accept_delta, encode_delta};
        use std::sync::Arc;
        let codec = crate::shipped::codec(crate::shipped::DEFAULT_CODEC)
            .and_then(Result::ok)
            .expect("the shipped codec");
        let grid = RobotName::new("grid").unwrap();
        let (rules, vocabulary) = (AcceptRules::shipped(), crate::shipped::vocabulary());
        let mut team = TeamMap::with_matching_codec(MergeConfig::default(), codec.clone());
        let table = crate::shipped::table();
        for d in crate::simulation::grid_robot(&table, &grid, 600, 200) {
            let bytes = encode_delta(&d, &vocabulary).unwrap();
            let d = accept_delta(DeltaBody::Protobuf(&bytes), Some("grid"), &rules).unwrap();
            team.apply(&d, AlignMode::Search).unwrap();
        }
        let check = |t: &TeamMap| {
            assert_eq!(t.map.len(), 600);
            let s = &t.robots[&grid];
            for n in t.map.nodes() {
                let m = n.members[0].node;
                let Feature::Quantized(q) = &s.graph.nodes()[&m].feature else {
                    panic!("node {m} came as the wire's bytes")
                };
                let wire = t.map.query_index().wire_bytes(n.id).expect("a raw row");
                assert!(Arc::ptr_eq(wire, &q.bytes), "query row of {}", n.id);
                let (global, own) = (t.map.matching_index().held(n.id), s.matching_row(m));
                let (global, own) = (global.expect("global row"), own.expect("robot row"));
                assert!(
                    Arc::ptr_eq(&global.codes, &own.codes),
                    "matching row of {}",
                    n.id
                );
                assert_eq!(global.scale.to_bits(), own.scale.to_bits());
            }
        };
        check(&team);
        let bytes = team.save().unwrap().to_vec().unwrap();
        let loaded = TeamMap::load(MergeConfig::default(), Some(codec), &bytes).unwrap();
        check(&loaded);
    }

    /// A node sent again exactly as the graph holds it changes nothing: no
    /// global node is made, merged or announced, and it keeps its global
    /// id; the same node moved is fused again.
    #[test]
    fn a_node_sent_again_unchanged_changes_nothing() {
        let sim = Simulation::generate(&crate::shipped::table(), &SimConfig::default());
        let first = sim.final_delta(0);
        let mut team = TeamMap::new(MergeConfig::default());
        team.apply(&first, AlignMode::Search).unwrap();
        let robot = first.robot.clone();
        assert!(team.robots[&robot].alignment().is_some(), "the anchor");
        let n = first.nodes[0].clone();
        let gid = team.robots[&robot].global_node_of(n.id).unwrap();
        let mut again = GraphDelta::new(robot.clone(), 2);
        again.nodes = vec![n.clone()];
        let out = team.apply(&again, AlignMode::Search).unwrap();
        assert_eq!((out.created, out.merged), (0, 0));
        assert!(out.changes.is_empty(), "{:?}", out.changes);
        assert_eq!(team.robots[&robot].global_node_of(n.id), Some(gid));
        assert_eq!(team.robots[&robot].graph().version(), 2);
        let mut moved = n;
        moved.position[0] += 0.01;
        let mut d3 = GraphDelta::new(robot.clone(), 3);
        d3.nodes = vec![moved];
        let out = team.apply(&d3, AlignMode::Search).unwrap();
        assert_eq!(out.created + out.merged, 1);
        assert!(!out.changes.is_empty());
    }
}

//! [`TeamMap`]: the robots' graphs, their alignments, and the global map
//! fused from them, updated delta by delta.

use std::collections::{BTreeMap, BTreeSet, HashSet};

use serde::{Deserialize, Serialize};

use super::{
    GlobalMap, GlobalNode, GlobalNodeId, MapQuery, Member, MergeConfig, Observation,
    PlaceRecognizer, Transform,
};
use crate::codec::FeatureCodec;
use crate::graph::{CoGraph, Edge, Feature, GraphDelta, GraphError, NodeId, RobotName};
use crate::vector::{dot, normalize};

/// How a robot's frame was tied to the global frame, and on what evidence.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    /// Robot frame → global frame.
    pub transform: Transform,
    /// Feature matches the estimate started from.
    pub matched_pairs: usize,
    /// Matches that agree with the transform.
    pub inliers: usize,
}

/// A decision to align `robot`, taken while its graph was at `robot_version`.
/// Stored, so that a restart replays it instead of searching again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignmentDecision {
    /// The robot aligned.
    pub robot: RobotName,
    /// Its graph's version when the decision was taken.
    pub robot_version: u64,
    /// The alignment.
    pub alignment: Alignment,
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
    /// Alignments decided during this delta (of this robot or of pending
    /// robots that the grown map now explains), in order.
    pub decisions: Vec<AlignmentDecision>,
    /// What changed in the global map.
    pub changes: MapChanges,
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

/// One robot as the team map knows it.
#[derive(Clone, Debug)]
pub struct RobotState {
    graph: CoGraph,
    heading: Option<f32>,
    alignment: Option<Alignment>,
    // Evidence of the latest failed attempt (matches, best inliers), reported
    // while the robot is pending.
    last_attempt: (usize, usize),
    // Robot node → the global node it is fused into (aligned robots only).
    assigned: BTreeMap<NodeId, GlobalNodeId>,
    // Robot node → its feature in the matching space (see `TeamMap::new`).
    matching: BTreeMap<NodeId, Vec<f32>>,
}

impl RobotState {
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

    /// (matched pairs, inliers) of the latest failed alignment attempt.
    pub fn last_attempt(&self) -> (usize, usize) {
        self.last_attempt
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
    robots: BTreeMap<RobotName, RobotState>,
    map: GlobalMap,
    // The robot whose frame is the global frame, once one is aligned.
    anchor: Option<RobotName>,
    // Features are compared after a pass through this codec (encode, then
    // decode), so that raw and coded nodes of one object agree: raw views of
    // one class are far apart (median cosine 0.51), decoded ones close (0.99).
    matching_codec: Option<FeatureCodec>,
}

impl TeamMap {
    /// An empty team map that compares features as they are.
    pub fn new(config: MergeConfig) -> Self {
        Self {
            config,
            robots: BTreeMap::new(),
            map: GlobalMap::default(),
            anchor: None,
            matching_codec: None,
        }
    }

    /// An empty team map that compares features in the decoded space of
    /// `codec` (each feature encoded and decoded before it is compared).
    pub fn with_matching_codec(config: MergeConfig, codec: FeatureCodec) -> Self {
        Self {
            matching_codec: Some(codec),
            ..Self::new(config)
        }
    }

    // Each node's feature in the matching space, in `nodes` order.
    fn matching_features(&self, delta: &GraphDelta) -> Vec<Vec<f32>> {
        let dense: Vec<&[f32]> = delta
            .nodes
            .iter()
            .filter_map(|n| match &n.feature {
                Feature::Dense(f) => Some(f.as_slice()),
                Feature::Code(_) => None,
            })
            .collect();
        let plain = || dense.iter().map(|f| f.to_vec()).collect();
        let Some(codec) = &self.matching_codec else {
            return plain();
        };
        if dense.is_empty() || dense.iter().any(|f| f.len() != codec.dim()) {
            return plain();
        }
        let flat: Vec<f32> = dense.iter().flat_map(|f| f.iter().copied()).collect();
        let decoded = codec
            .encode_batch(&flat, dense.len())
            .and_then(|c| codec.decode_batch(codec.tag(), &c, dense.len()));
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
    /// aligns what can be aligned, as `mode` says.
    pub fn apply(
        &mut self,
        delta: &GraphDelta,
        mode: AlignMode,
    ) -> Result<IngestOutcome, MergeError> {
        self.check(delta)?;
        let mut delta = delta.clone();
        for n in &mut delta.nodes {
            if let Feature::Dense(f) = &mut n.feature {
                normalize(f);
            }
        }
        let matching = self.matching_features(&delta);
        let robot = delta.robot.clone();
        let mut out = IngestOutcome {
            robot: robot.clone(),
            version: delta.seq,
            created: 0,
            merged: 0,
            decisions: Vec::new(),
            changes: MapChanges::default(),
        };
        let state = self
            .robots
            .entry(robot.clone())
            .or_insert_with(|| RobotState {
                graph: CoGraph::new(robot.clone()),
                heading: None,
                alignment: None,
                last_attempt: (0, 0),
                assigned: BTreeMap::new(),
                matching: BTreeMap::new(),
            });
        if delta.heading.is_some() {
            state.heading = delta.heading;
        }
        let aligned = state.alignment.is_some();
        // Added edges the graph lacked (or drops first): the ones to map anew.
        let fresh_edges: Vec<Edge> = delta
            .added_edges
            .iter()
            .filter(|e| !state.graph.edges().contains(e) || delta.removed_edges.contains(e))
            .copied()
            .collect();
        if aligned {
            self.unmap_delta(&delta, &mut out);
        }
        if let Some(state) = self.robots.get_mut(&robot) {
            state.graph.apply(&delta)?;
            for id in &delta.removed_nodes {
                state.matching.remove(id);
            }
            for (n, m) in delta.nodes.iter().zip(matching) {
                state.matching.insert(n.id, m);
            }
        }
        if aligned {
            self.remap_delta(&delta, &fresh_edges, &mut out);
        }
        match mode {
            AlignMode::Search => self.search(&robot, &mut out),
            AlignMode::Replay(decisions) => {
                for d in decisions {
                    self.align(&d.robot, d.alignment, &mut out);
                    out.decisions.push(d);
                }
            }
        }
        Ok(out)
    }

    // Before an aligned robot's delta: takes the nodes it removes or updates
    // out of their global nodes, and the edges they touch off the map.
    fn unmap_delta(&mut self, delta: &GraphDelta, out: &mut IngestOutcome) {
        let robot = &delta.robot;
        let Some(state) = self.robots.get(robot) else {
            return;
        };
        let affected: HashSet<NodeId> = delta
            .nodes
            .iter()
            .map(|n| n.id)
            .filter(|id| state.graph.nodes().contains_key(id))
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

    // After an aligned robot's delta: fuses its new and updated nodes and
    // maps the edges that touch them, and its new edges.
    fn remap_delta(&mut self, delta: &GraphDelta, fresh_edges: &[Edge], out: &mut IngestOutcome) {
        let robot = &delta.robot;
        for n in &delta.nodes {
            let fused = self.fuse(robot, n.id, &mut out.changes);
            out.count(fused);
        }
        let Some(state) = self.robots.get(robot) else {
            return;
        };
        let touched: HashSet<NodeId> = delta.nodes.iter().map(|n| n.id).collect();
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

    // Tries to align pending robots until nothing more aligns: first the
    // global frame's robot, then every pending robot with a heading.
    fn search(&mut self, robot: &RobotName, out: &mut IngestOutcome) {
        if self.anchor.is_none() {
            let anchor = self
                .config
                .reference_robot
                .clone()
                .unwrap_or_else(|| robot.clone());
            if self.robots.contains_key(&anchor) {
                let alignment = Alignment {
                    transform: Transform::IDENTITY,
                    matched_pairs: 0,
                    inliers: 0,
                };
                self.decide(&anchor, alignment, out);
            }
        }
        let Some(anchor_heading) = self
            .anchor
            .as_ref()
            .and_then(|a| self.robots.get(a))
            .map(|a| a.heading)
        else {
            return;
        };
        loop {
            let pending: Vec<RobotName> = self
                .robots
                .iter()
                .filter(|(_, s)| s.alignment.is_none())
                .map(|(n, _)| n.clone())
                .collect();
            let mut progressed = false;
            for name in pending {
                let Some(state) = self.robots.get(&name) else {
                    continue;
                };
                // Known rotation only (the paper's compass); without both
                // headings the robot waits.
                let (Some(h), Some(h0)) = (state.heading, anchor_heading) else {
                    continue;
                };
                let yaw = wrap_angle(h - h0);
                let obs: Vec<Observation<'_>> = state
                    .graph
                    .nodes()
                    .values()
                    .filter_map(|n| {
                        Some(Observation {
                            position: n.position,
                            feature: state.matching.get(&n.id)?,
                        })
                    })
                    .collect();
                let rec = PlaceRecognizer::new(&self.config).recognize(&obs, &self.map, yaw);
                match rec.accepted(&self.config) {
                    Some((transform, inliers)) => {
                        let alignment = Alignment {
                            transform,
                            matched_pairs: rec.matched_pairs,
                            inliers,
                        };
                        self.decide(&name, alignment, out);
                        progressed = true;
                    }
                    None => {
                        let inliers = rec.best.map_or(0, |(_, i)| i);
                        if let Some(s) = self.robots.get_mut(&name) {
                            s.last_attempt = (rec.matched_pairs, inliers);
                        }
                    }
                }
            }
            if !progressed {
                break;
            }
        }
    }

    fn decide(&mut self, robot: &RobotName, alignment: Alignment, out: &mut IngestOutcome) {
        let robot_version = self.robots.get(robot).map_or(0, |s| s.graph.version());
        self.align(robot, alignment, out);
        out.decisions.push(AlignmentDecision {
            robot: robot.clone(),
            robot_version,
            alignment,
        });
    }

    // Ties a pending robot to the global frame and fuses its whole graph.
    fn align(&mut self, robot: &RobotName, alignment: Alignment, out: &mut IngestOutcome) {
        let Some(state) = self.robots.get_mut(robot) else {
            return;
        };
        if state.alignment.is_some() {
            return;
        }
        state.alignment = Some(alignment);
        if self.anchor.is_none() {
            self.anchor = Some(robot.clone());
        }
        let ids: Vec<NodeId> = state.graph.nodes().keys().copied().collect();
        let edges: Vec<Edge> = state.graph.edges().iter().copied().collect();
        // The outcome counts the delta's own robot; a robot aligned through
        // another robot's delta is reported by its decision instead.
        let counted = out.robot == *robot;
        for id in ids {
            let fused = self.fuse(robot, id, &mut out.changes);
            if counted {
                out.count(fused);
            }
        }
        for e in edges {
            self.map_edge(robot, e, &mut out.changes);
        }
    }

    // Fuses robot node `id` into the best matching global node near it, or
    // makes it a new global node.
    fn fuse(&mut self, robot: &RobotName, id: NodeId, changes: &mut MapChanges) -> Option<bool> {
        let state = self.robots.get(robot)?;
        let (Some(alignment), Some(node)) = (state.alignment, state.graph.nodes().get(&id)) else {
            return None;
        };
        let (Feature::Dense(feature), Some(matching)) = (&node.feature, state.matching.get(&id))
        else {
            return None;
        };
        let t = alignment.transform;
        let center = t.apply(node.position);
        let best = self
            .map
            .within(center, self.config.d_merge)
            .into_iter()
            .filter_map(|g| self.map.node(g))
            .filter(|g| !g.has_member_of(robot))
            .map(|g| {
                let bar = if g.label == node.label {
                    self.config.tau_sim_same_label
                } else {
                    self.config.tau_sim
                };
                (dot(matching, &g.match_feature), bar, g.id)
            })
            .filter(|&(c, bar, _)| c >= bar)
            .map(|(c, _, g)| (c, g))
            .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        let member = Member {
            robot: robot.clone(),
            node: id,
        };
        let merged = best.is_some();
        let gid = match best {
            Some((_, g)) => {
                if let Some(m) = self.map.members_mut(g) {
                    m.push(member);
                }
                self.refresh(g);
                g
            }
            None => self.map.insert(GlobalNode {
                id: 0,
                position: center,
                size: t.apply_size(node.size),
                label: node.label.clone(),
                feature: feature.clone(),
                match_feature: matching.clone(),
                members: vec![member],
            }),
        };
        changes.upsert(gid);
        if let Some(s) = self.robots.get_mut(robot) {
            s.assigned.insert(id, gid);
        }
        Some(merged)
    }

    // Takes robot node `id` out of its global node; an empty global node goes.
    fn detach(&mut self, robot: &RobotName, id: NodeId, changes: &mut MapChanges) {
        let Some(g) = self
            .robots
            .get_mut(robot)
            .and_then(|s| s.assigned.remove(&id))
        else {
            return;
        };
        let Some(members) = self.map.members_mut(g) else {
            return;
        };
        members.retain(|m| !(m.robot == *robot && m.node == id));
        if members.is_empty() {
            self.map.remove(g);
            changes.remove(g);
        } else {
            self.refresh(g);
            changes.upsert(g);
        }
    }

    // Recomputes a global node from its members: mean centre and size,
    // unit mean feature, majority label (ties: the earliest member's).
    fn refresh(&mut self, g: GlobalNodeId) {
        let Some(node) = self.map.node(g) else {
            return;
        };
        let mut pos = [0.0f64; 3];
        let mut size = [0.0f64; 3];
        let mut feature: Vec<f32> = Vec::new();
        let mut matching: Vec<f32> = Vec::new();
        let mut labels: Vec<(&str, usize)> = Vec::new();
        let mut n = 0usize;
        for m in &node.members {
            let Some(s) = self.robots.get(&m.robot) else {
                continue;
            };
            let (Some(a), Some(rn)) = (s.alignment, s.graph.nodes().get(&m.node)) else {
                continue;
            };
            let (Feature::Dense(f), Some(mf)) = (&rn.feature, s.matching.get(&m.node)) else {
                continue;
            };
            let p = a.transform.apply(rn.position);
            let sz = a.transform.apply_size(rn.size);
            for j in 0..3 {
                pos[j] += p[j] as f64;
                size[j] += sz[j] as f64;
            }
            if feature.is_empty() {
                feature = vec![0.0; f.len()];
            }
            feature.iter_mut().zip(f).for_each(|(a, b)| *a += b);
            if matching.is_empty() {
                matching = vec![0.0; mf.len()];
            }
            matching.iter_mut().zip(mf).for_each(|(a, b)| *a += b);
            match labels.iter_mut().find(|(l, _)| *l == rn.label) {
                Some((_, c)) => *c += 1,
                None => labels.push((&rn.label, 1)),
            }
            n += 1;
        }
        if n == 0 {
            return;
        }
        normalize(&mut feature);
        normalize(&mut matching);
        let mut label = labels[0];
        for &l in &labels[1..] {
            if l.1 > label.1 {
                label = l;
            }
        }
        let label = label.0.to_owned();
        let k = n as f64;
        self.map.set_summary(
            g,
            pos.map(|x| (x / k) as f32),
            size.map(|x| (x / k) as f32),
            label,
            feature,
            matching,
        );
    }

    fn global_edge(&self, robot: &RobotName, e: Edge) -> Option<(GlobalNodeId, GlobalNodeId)> {
        let s = self.robots.get(robot)?;
        let a = s.assigned.get(&e.low())?;
        let b = s.assigned.get(&e.high())?;
        (a != b).then_some((*a.min(b), *a.max(b)))
    }

    fn map_edge(&mut self, robot: &RobotName, e: Edge, changes: &mut MapChanges) {
        if let Some((a, b)) = self.global_edge(robot, e)
            && self.map.add_edge(a, b)
        {
            changes.edge_added((a, b));
        }
    }

    fn unmap_edge(&mut self, robot: &RobotName, e: Edge, changes: &mut MapChanges) {
        if let Some((a, b)) = self.global_edge(robot, e)
            && self.map.remove_edge(a, b)
        {
            changes.edge_removed((a, b));
        }
    }
}

fn wrap_angle(a: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    let w = a.rem_euclid(tau);
    if w > std::f32::consts::PI { w - tau } else { w }
}

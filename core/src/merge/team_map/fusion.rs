//! Fusion: a robot node joins the best matching global node near it or
//! becomes one; taking it out again; tying a whole robot to the global
//! frame (or moving it there anew), and taking a whole robot off the map.

use std::borrow::Cow;
use std::collections::BTreeMap;

use super::{Alignment, IngestOutcome, MapChanges, RobotState, TeamMap};
use crate::graph::{Edge, Feature, NodeId, QuantizedFeature, RobotName};
use crate::merge::feature_index::HeldRow;
use crate::merge::global_map::{Derived, Space};
use crate::merge::{GlobalNode, GlobalNodeId, Member, QueryRow};
use crate::vector::normalize;

impl TeamMap {
    // Ties a robot to the global frame with `alignment` and fuses its whole
    // graph; an aligned robot is first taken off the map (its nodes and
    // edges), then fused again where the new transform puts it.
    pub(super) fn align(
        &mut self,
        robot: &RobotName,
        alignment: Alignment,
        out: &mut IngestOutcome,
    ) {
        let first = self.take_off(robot, out);
        let Some(state) = self.robots.get_mut(robot) else {
            return;
        };
        let ids: Vec<NodeId> = state.graph.nodes().keys().copied().collect();
        let edges: Vec<Edge> = state.graph.edges().iter().copied().collect();
        state.alignment = Some(alignment);
        if self.anchor.is_none() {
            self.anchor = Some(robot.clone());
        }
        // The outcome counts the delta's own robot aligning; a robot aligned
        // through another robot's delta, or moved, is reported by its decision.
        let counted = first && out.robot == *robot;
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

    // Takes an aligned robot off the map: its edges, then its nodes (a fused
    // node splits back to the other robots' members and keeps its id; a node
    // only it made goes); it is pending after. True when it was pending.
    pub(super) fn take_off(&mut self, robot: &RobotName, out: &mut IngestOutcome) -> bool {
        let Some(state) = self.robots.get(robot) else {
            return true;
        };
        if state.alignment.is_none() {
            return true;
        }
        let ids: Vec<NodeId> = state.graph.nodes().keys().copied().collect();
        let edges: Vec<Edge> = state.graph.edges().iter().copied().collect();
        for e in edges {
            self.unmap_edge(robot, e, &mut out.changes);
        }
        for id in ids {
            self.detach(robot, id, &mut out.changes);
        }
        if let Some(s) = self.robots.get_mut(robot) {
            s.alignment = None;
        }
        false
    }

    // Fuses robot node `id` into the best matching global node near it, or
    // makes it a new global node.
    pub(super) fn fuse(
        &mut self,
        robot: &RobotName,
        id: NodeId,
        changes: &mut MapChanges,
    ) -> Option<bool> {
        let state = self.robots.get(robot)?;
        let (Some(alignment), Some(node)) = (state.alignment, state.graph.nodes().get(&id)) else {
            return None;
        };
        let (Some(feature), Some(row)) = (node.feature.dense(), state.matching_row(id)) else {
            return None;
        };
        let matching = row.floats();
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
                let c = self.map.match_score(g.id, &matching).unwrap_or(-1.0);
                (c, bar, g.id)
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
            None => self.map.insert(
                GlobalNode {
                    id: 0,
                    position: center,
                    size: t.apply_size(node.size),
                    label: node.label.clone(),
                    members: vec![member],
                },
                match &node.feature {
                    // Its floats are `feature`: held as the wire's bytes.
                    Feature::Quantized(q) => QueryRow::Wire(q),
                    _ => QueryRow::Floats(&feature),
                },
                &row,
            ),
        };
        changes.upsert(gid);
        if let Some(s) = self.robots.get_mut(robot) {
            s.assigned.insert(id, gid);
        }
        Some(merged)
    }

    // Takes robot node `id` out of its global node; an empty global node goes.
    pub(super) fn detach(&mut self, robot: &RobotName, id: NodeId, changes: &mut MapChanges) {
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
    // unit mean matching feature, majority label (ties: the earliest
    // member's); its query feature is due once the delta is done.
    fn refresh(&mut self, g: GlobalNodeId) {
        let Some(node) = self.map.node(g) else {
            return;
        };
        let mut pos = [0.0f64; 3];
        let mut size = [0.0f64; 3];
        let mut labels: Vec<(&str, usize)> = Vec::new();
        let mut n = 0usize;
        for m in &node.members {
            let Some(s) = self.robots.get(&m.robot) else {
                continue;
            };
            let (Some(a), Some(rn)) = (s.alignment, s.graph.nodes().get(&m.node)) else {
                continue;
            };
            if rn.feature.dense_len().is_none() || !s.has_matching(m.node) {
                continue;
            }
            let p = a.transform.apply(rn.position);
            let sz = a.transform.apply_size(rn.size);
            for j in 0..3 {
                pos[j] += p[j] as f64;
                size[j] += sz[j] as f64;
            }
            match labels.iter_mut().find(|(l, _)| *l == rn.label) {
                Some((_, c)) => *c += 1,
                None => labels.push((&rn.label, 1)),
            }
            n += 1;
        }
        let mut matching = Vec::new();
        if !member_feature(
            &self.robots,
            node,
            Space::Matching,
            &Derived::Mean,
            &mut matching,
        ) {
            return;
        }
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
            &matching,
        );
        self.query_stale.insert(g);
    }

    // The query features due, each the unit mean of its node's members once
    // the delta is done: what a refresh after the last change gives, as the
    // members count alike in both spaces.
    pub(super) fn refresh_query_features(&mut self) {
        let mut feature = Vec::new();
        for g in std::mem::take(&mut self.query_stale) {
            let Some(node) = self.map.node(g) else {
                continue;
            };
            if member_feature(
                &self.robots,
                node,
                Space::Query,
                &Derived::Mean,
                &mut feature,
            ) {
                self.map.set_feature(g, &feature);
            }
        }
    }

    fn global_edge(&self, robot: &RobotName, e: Edge) -> Option<(GlobalNodeId, GlobalNodeId)> {
        let s = self.robots.get(robot)?;
        let a = s.assigned.get(&e.low())?;
        let b = s.assigned.get(&e.high())?;
        (a != b).then_some((*a.min(b), *a.max(b)))
    }

    pub(super) fn map_edge(&mut self, robot: &RobotName, e: Edge, changes: &mut MapChanges) {
        if let Some((a, b)) = self.global_edge(robot, e)
            && self.map.add_edge(a, b)
        {
            changes.edge_added((a, b));
        }
    }

    pub(super) fn unmap_edge(&mut self, robot: &RobotName, e: Edge, changes: &mut MapChanges) {
        if let Some((a, b)) = self.global_edge(robot, e)
            && self.map.remove_edge(a, b)
        {
            changes.edge_removed((a, b));
        }
    }
}

// A robot node's feature in `space`, when it counts towards its global node
// (its robot aligned, the feature dense).
fn counted<'a>(
    robots: &'a BTreeMap<RobotName, RobotState>,
    m: &Member,
    space: Space,
) -> Option<Cow<'a, [f32]>> {
    let s = robots.get(&m.robot)?;
    s.alignment?;
    let rn = s.graph.nodes().get(&m.node)?;
    if !s.has_matching(m.node) {
        return None;
    }
    match space {
        Space::Query => rn.feature.dense(),
        Space::Matching => rn
            .feature
            .dense_len()
            .and(s.matching(m.node).map(Cow::Owned)),
    }
}

/// The raw feature of global node `node`'s only member, when it counts and
/// is held as the wire carried it: what [`Derived::Copy`] gives its query
/// row then, to be held so ([`QueryRow::Wire`]).
pub(super) fn copied_wire<'a>(
    robots: &'a BTreeMap<RobotName, RobotState>,
    node: &GlobalNode,
) -> Option<&'a QuantizedFeature> {
    let [m] = node.members.as_slice() else {
        return None;
    };
    let s = robots.get(&m.robot)?;
    s.alignment?;
    if !s.has_matching(m.node) {
        return None;
    }
    match &s.graph.nodes().get(&m.node)?.feature {
        Feature::Quantized(q) => Some(q),
        Feature::Dense(_) | Feature::Code(_) => None,
    }
}

/// The matching row of global node `node`'s only member, when it counts:
/// what [`Derived::Copy`] gives its matching feature, to be held as that
/// very row.
pub(super) fn copied_row(
    robots: &BTreeMap<RobotName, RobotState>,
    node: &GlobalNode,
) -> Option<HeldRow> {
    let [m] = node.members.as_slice() else {
        return None;
    };
    let s = robots.get(&m.robot)?;
    s.alignment?;
    s.graph.nodes().get(&m.node)?.feature.dense_len()?;
    s.matching_row(m.node)
}

/// What `how` makes of global node `node`'s members' features in `space`,
/// put in `out` (false: nothing): [`Derived::Mean`] the unit mean of those
/// that count (what a refresh gives the node), [`Derived::Copy`] its only
/// member's (what a first fusion gives it). The saved map is had back
/// through it.
pub(super) fn member_feature(
    robots: &BTreeMap<RobotName, RobotState>,
    node: &GlobalNode,
    space: Space,
    how: &Derived,
    out: &mut Vec<f32>,
) -> bool {
    out.clear();
    match how {
        Derived::Copy => match node.members.as_slice() {
            [m] => counted(robots, m, space).is_some_and(|f| {
                out.extend_from_slice(&f);
                true
            }),
            _ => false,
        },
        Derived::Mean => {
            for m in &node.members {
                let Some(f) = counted(robots, m, space) else {
                    continue;
                };
                if out.is_empty() {
                    out.resize(f.len(), 0.0);
                }
                out.iter_mut().zip(f.iter()).for_each(|(a, b)| *a += b);
            }
            if out.is_empty() {
                return false;
            }
            normalize(out);
            true
        }
        Derived::Explicit(f) => {
            out.extend_from_slice(f);
            true
        }
    }
}

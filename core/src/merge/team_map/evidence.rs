//! Negative evidence: a hypothesis that puts one robot's object where the
//! other robot looked and mapped a different object, or nothing, is
//! contradicted by that robot's map.
//!
//! Where a robot looked is its explored footprint: the cells its deltas
//! named ([`crate::graph::GraphDelta::explored`], optional on the wire:
//! cells it observed entirely, so that none reaches through a wall), or,
//! for a robot that sends none, the points within `free_space_radius` (by
//! default d_merge) of one of its nodes: there a different object is
//! evidence, empty space is not. Both directions count: the source's nodes
//! inside the target's footprint, and the target's nodes inside the source's.

use super::{Centres, RobotState, TeamMap};
use crate::graph::{EXPLORED_CELL_M, NodeId, explored_cell};
use crate::merge::Transform;

impl TeamMap {
    /// Nodes of either robot that `t` (source frame → target frame) puts
    /// inside the other's footprint with no node of the same object within
    /// d_merge. Costs look-ups around the source's nodes and cells only, so
    /// a small robot against a large map stays cheap.
    pub(super) fn conflicts(
        &self,
        source: &RobotState,
        target: &RobotState,
        t: &Transform,
    ) -> usize {
        let back = t.inverse();
        let mut conflicts = 0;
        for (&id, &(_, p)) in &source.evidence_at {
            let q = t.apply(p);
            if self.observed(target, q) && !self.same_object_near(source, id, target, q) {
                conflicts += 1;
            }
        }
        for id in self.nodes_in_footprint(source, target, t) {
            let Some(p) = target.evidence_position(id) else {
                continue;
            };
            let q = back.apply(p);
            if self.observed(source, q) && !self.same_object_near(target, id, source, q) {
                conflicts += 1;
            }
        }
        conflicts
    }

    // Whether `robot` observed point `at` (its frame).
    fn observed(&self, robot: &RobotState, at: [f32; 3]) -> bool {
        if robot.graph.explored().is_empty() {
            let r = self.config.free_space_radius;
            robot
                .spatial
                .locate_within_distance(at, r * r)
                .next()
                .is_some()
        } else {
            robot.graph.explored().contains(&explored_cell(at))
        }
    }

    // The target's nodes that could lie in the source's footprint under `t`:
    // those near where the source's cells (or nodes) land.
    fn nodes_in_footprint(
        &self,
        source: &RobotState,
        target: &RobotState,
        t: &Transform,
    ) -> Vec<NodeId> {
        let mut out: Vec<NodeId> = Vec::new();
        if source.graph.explored().is_empty() {
            let r = self.config.free_space_radius;
            for &(_, p) in source.evidence_at.values() {
                out.extend(within(&target.spatial, t.apply(p), r));
            }
        } else {
            // A cell's centre, and every point of the cell within half its
            // diagonal of it (at any height: cells are columns).
            let half = EXPLORED_CELL_M / 2.0;
            let reach = half * std::f32::consts::SQRT_2;
            for &[i, j] in source.graph.explored() {
                let centre = [
                    (i as f32 + 0.5) * EXPLORED_CELL_M,
                    (j as f32 + 0.5) * EXPLORED_CELL_M,
                    0.0,
                ];
                let c = t.apply(centre);
                out.extend(
                    target
                        .spatial
                        .locate_in_envelope_intersecting(&rstar::AABB::from_corners(
                            [c[0] - reach, c[1] - reach, f32::MIN],
                            [c[0] + reach, c[1] + reach, f32::MAX],
                        ))
                        .map(|p| p.data),
                );
            }
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    // Whether a node of `other` within d_merge of `at` (its frame) could be
    // `from`'s node `id`: the same label, or a matching feature (a confused
    // label). Looser than fusion: two views of one object can decode apart,
    // and only a place the other robot saw otherwise contradicts.
    fn same_object_near(
        &self,
        from: &RobotState,
        id: NodeId,
        other: &RobotState,
        at: [f32; 3],
    ) -> bool {
        let Some(node) = from.graph.nodes().get(&id) else {
            return true;
        };
        if !from.has_matching(id) {
            return true;
        }
        // Made floats only for a neighbour of another label (this runs for
        // every node of every hypothesis).
        let mut f: Option<Vec<f32>> = None;
        within(&other.spatial, at, self.config.d_merge)
            .into_iter()
            .any(|c| {
                let Some(on) = other.graph.nodes().get(&c) else {
                    return false;
                };
                if on.label == node.label {
                    return other.has_matching(c);
                }
                let f = f.get_or_insert_with(|| from.matching(id).unwrap_or_default());
                other
                    .index
                    .score(u64::from(c), f)
                    .is_some_and(|cos| cos >= self.config.tau_sim)
            })
    }
}

fn within(index: &Centres, at: [f32; 3], radius: f32) -> Vec<NodeId> {
    index
        .locate_within_distance(at, radius * radius)
        .map(|p| p.data)
        .collect()
}

//! A built graph against a rendered run's truth: objects found, centre
//! error, duplicates, spurious nodes, label accuracy, edges through walls
//! and edge recall.
//!
//! Each node belongs to the nearest object within [`MEMBER_RADIUS`] (of any
//! label: a node with the wrong label is still that object's node); a node
//! that belongs to none is spurious.

use std::collections::{BTreeMap, BTreeSet};

use cograph_core::graph::{CoGraph, Edge, Node, NodeId};
use serde::{Deserialize, Serialize};

use crate::render::{RenderTruth, Wall};
use cograph_core::vector::distance;

/// An object counts when it showed in at least this many frames.
pub const MIN_FRAMES: usize = 5;
/// A node within this distance (m) of an object of its label finds it.
pub const FOUND_RADIUS: f32 = 0.3;
/// A node within this distance (m) of an object belongs to it (for counting
/// duplicates, spurious nodes and labels).
pub const MEMBER_RADIUS: f32 = 0.5;

/// The scores of one built run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BuildScore {
    /// Objects seen in at least [`MIN_FRAMES`] frames.
    pub eligible: usize,
    /// Of those, objects with a node of their label within [`FOUND_RADIUS`].
    pub found: usize,
    /// Distance from each found object to its nearest such node (m).
    pub centre_errors: Vec<f32>,
    /// Nodes beyond the first that belong to one object.
    pub duplicates: usize,
    /// Nodes that belong to no object.
    pub spurious: usize,
    /// Nodes that belong to an object and carry its label.
    pub labelled_right: usize,
    /// Nodes built.
    pub nodes: usize,
    /// Edges built.
    pub edges: usize,
    /// Edges whose segment crosses a wall.
    pub edges_through_walls: usize,
    /// Pairs of found objects of one room closer than the edge distance.
    pub adjacent_pairs: usize,
    /// Of those, pairs whose nodes are joined by an edge.
    pub adjacent_joined: usize,
}

impl BuildScore {
    /// Nodes that belong to an object.
    pub fn members(&self) -> usize {
        self.nodes - self.spurious
    }

    /// The median centre error, if any object was found.
    pub fn median_centre_error(&self) -> Option<f32> {
        let mut v = self.centre_errors.clone();
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied()
    }
}

// Whether the segment a–b (world xy) passes through the wall's rectangle.
fn crosses(w: &Wall, a: [f32; 2], b: [f32; 2]) -> bool {
    let (mut t0, mut t1) = (0.0f32, 1.0f32);
    for j in 0..2 {
        let d = b[j] - a[j];
        if d.abs() < 1e-9 {
            if a[j] < w.min[j] || a[j] > w.max[j] {
                return false;
            }
            continue;
        }
        let (p, q) = ((w.min[j] - a[j]) / d, (w.max[j] - a[j]) / d);
        t0 = t0.max(p.min(q));
        t1 = t1.min(p.max(q));
        if t0 > t1 {
            return false;
        }
    }
    true
}

/// Scores a robot's graph (as the deltas built it) against `truth`.
pub fn score_graph(truth: &RenderTruth, graph: &CoGraph, edge_distance: f32) -> BuildScore {
    let nodes: Vec<Node> = graph.nodes().values().cloned().collect();
    score(truth, &nodes, graph.edges(), edge_distance)
}

/// Scores `nodes` and `edges` (robot map frame) against `truth`;
/// `edge_distance` is the builder's.
pub fn score(
    truth: &RenderTruth,
    nodes: &[Node],
    edges: &BTreeSet<Edge>,
    edge_distance: f32,
) -> BuildScore {
    let objects = &truth.objects;
    let label_of = |o: usize| objects[o].object.label.as_str();
    // Each node to the nearest object, when close enough.
    let mut members: BTreeMap<usize, Vec<(NodeId, f32)>> = BTreeMap::new();
    let (mut spurious, mut labelled_right) = (0, 0);
    for n in nodes {
        let best = (0..objects.len())
            .map(|o| (distance(n.position, objects[o].local_position), o))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        match best {
            Some((d, o)) if d <= MEMBER_RADIUS => {
                members.entry(o).or_default().push((n.id, d));
                labelled_right += usize::from(label_of(o) == n.label);
            }
            _ => spurious += 1,
        }
    }
    let eligible: Vec<usize> = (0..objects.len())
        .filter(|&o| objects[o].frames_seen >= MIN_FRAMES)
        .collect();
    let mut centre_errors = Vec::new();
    let mut found_set = BTreeSet::new();
    for &o in &eligible {
        let nearest = nodes
            .iter()
            .filter(|n| n.label == label_of(o))
            .map(|n| distance(n.position, objects[o].local_position))
            .fold(f32::INFINITY, f32::min);
        if nearest <= FOUND_RADIUS {
            centre_errors.push(nearest);
            found_set.insert(o);
        }
    }
    let duplicates = members.values().map(|m| m.len().saturating_sub(1)).sum();
    let by_id: BTreeMap<NodeId, &Node> = nodes.iter().map(|n| (n.id, n)).collect();
    let edges_through_walls = edges
        .iter()
        .filter(|e| {
            let (Some(a), Some(b)) = (by_id.get(&e.low()), by_id.get(&e.high())) else {
                return false;
            };
            let (pa, pb) = (truth.frame.apply(a.position), truth.frame.apply(b.position));
            truth
                .walls
                .iter()
                .any(|w| crosses(w, [pa[0], pa[1]], [pb[0], pb[1]]))
        })
        .count();
    // The node of each found object: its closest member.
    let node_of: BTreeMap<usize, NodeId> = members
        .iter()
        .filter_map(|(o, m)| {
            m.iter()
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|&(id, _)| (*o, id))
        })
        .collect();
    let found: Vec<usize> = found_set.iter().copied().collect();
    let (mut adjacent_pairs, mut adjacent_joined) = (0, 0);
    for (x, &a) in found.iter().enumerate() {
        for &b in &found[x + 1..] {
            let (oa, ob) = (&objects[a], &objects[b]);
            if oa.object.room != ob.object.room
                || distance(oa.object.position, ob.object.position) >= edge_distance
            {
                continue;
            }
            adjacent_pairs += 1;
            if let (Some(&na), Some(&nb)) = (node_of.get(&a), node_of.get(&b))
                && let Ok(e) = Edge::new(na, nb)
                && edges.contains(&e)
            {
                adjacent_joined += 1;
            }
        }
    }
    BuildScore {
        eligible: eligible.len(),
        found: found_set.len(),
        centre_errors,
        duplicates,
        spurious,
        labelled_right,
        nodes: nodes.len(),
        edges: edges.len(),
        edges_through_walls,
        adjacent_pairs,
        adjacent_joined,
    }
}

//! [`DeltaTracker`]: the graph as last sent, and the delta that brings the
//! service from there to the graph now.

use std::collections::{BTreeMap, BTreeSet};

use cograph_core::graph::{Edge, Feature, GraphDelta, Node, NodeId, RobotName};
use cograph_core::vector::dot;

/// A node moved or grew by less than this (metres) is not sent again.
const MOVED: f32 = 0.01;
/// A feature whose cosine with the one sent stays above this is not sent again.
const SAME_FEATURE: f32 = 0.999;

/// What the service has of one robot's graph.
#[derive(Clone, Debug)]
pub struct DeltaTracker {
    robot: RobotName,
    heading: Option<f32>,
    seq: u64,
    nodes: BTreeMap<NodeId, Node>,
    edges: BTreeSet<Edge>,
    explored: BTreeSet<[i32; 2]>,
}

fn changed(a: &Node, b: &Node) -> bool {
    let far = |x: [f32; 3], y: [f32; 3]| (0..3).any(|j| (x[j] - y[j]).abs() > MOVED);
    let feature = match (&a.feature, &b.feature) {
        (Feature::Dense(x), Feature::Dense(y)) => x.len() != y.len() || dot(x, y) < SAME_FEATURE,
        (x, y) => x != y,
    };
    a.label != b.label || far(a.position, b.position) || far(a.size, b.size) || feature
}

impl DeltaTracker {
    /// Nothing sent yet; deltas carry `heading` when the robot has a compass.
    pub fn new(robot: RobotName, heading: Option<f32>) -> Self {
        Self {
            robot,
            heading,
            seq: 0,
            nodes: BTreeMap::new(),
            edges: BTreeSet::new(),
            explored: BTreeSet::new(),
        }
    }

    /// The seq of the last delta made.
    pub fn seq(&self) -> u64 {
        self.seq
    }

    /// The delta from what was sent to `nodes`, `edges` and the `explored`
    /// cells (new or changed nodes, removed nodes, added and removed edges,
    /// newly observed cells), recorded as sent; `None` when nothing changed.
    pub fn next(
        &mut self,
        nodes: Vec<Node>,
        edges: BTreeSet<Edge>,
        explored: &BTreeSet<[i32; 2]>,
    ) -> Option<GraphDelta> {
        let now: BTreeMap<NodeId, Node> = nodes.into_iter().map(|n| (n.id, n)).collect();
        let mut d = GraphDelta::new(self.robot.clone(), self.seq + 1);
        d.heading = self.heading;
        d.removed_nodes = self
            .nodes
            .keys()
            .filter(|id| !now.contains_key(id))
            .copied()
            .collect();
        d.nodes = now
            .values()
            .filter(|n| self.nodes.get(&n.id).is_none_or(|old| changed(old, n)))
            .cloned()
            .collect();
        // Edges of removed nodes go with them.
        d.removed_edges = self
            .edges
            .iter()
            .filter(|e| !edges.contains(e))
            .filter(|e| now.contains_key(&e.low()) && now.contains_key(&e.high()))
            .copied()
            .collect();
        d.added_edges = edges.difference(&self.edges).copied().collect();
        d.explored = explored.difference(&self.explored).copied().collect();
        if d.nodes.is_empty()
            && d.removed_nodes.is_empty()
            && d.removed_edges.is_empty()
            && d.added_edges.is_empty()
            && d.explored.is_empty()
        {
            return None;
        }
        // Sent nodes keep the version the service has: small drifts below
        // the thresholds accumulate against it, not against the last frame.
        for n in &d.nodes {
            self.nodes.insert(n.id, n.clone());
        }
        for id in &d.removed_nodes {
            self.nodes.remove(id);
        }
        self.edges = edges;
        self.explored.extend(d.explored.iter().copied());
        self.seq += 1;
        Some(d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cograph_core::graph::CoGraph;

    fn node(id: NodeId, x: f32) -> Node {
        Node {
            id,
            position: [x, 0.0, 0.0],
            size: [0.5; 3],
            label: "chair".into(),
            feature: Feature::Dense(vec![1.0, 0.0]),
        }
    }

    #[test]
    fn deltas_replay_into_the_graph_now_and_send_only_what_changed() {
        let robot = RobotName::new("r").unwrap();
        let mut t = DeltaTracker::new(robot.clone(), None);
        let mut g = CoGraph::new(robot);
        let e = |a, b| Edge::new(a, b).unwrap();
        let cells: BTreeSet<[i32; 2]> = [[0, 0], [1, 0]].into();
        let d1 = t
            .next(
                vec![node(1, 0.0), node(2, 1.0), node(3, 2.0)],
                [e(1, 2), e(2, 3)].into(),
                &cells,
            )
            .unwrap();
        assert_eq!(d1.explored, vec![[0, 0], [1, 0]]);
        g.apply(&d1).unwrap();
        assert!(
            t.next(
                vec![node(1, 0.0), node(2, 1.0), node(3, 2.0)],
                [e(1, 2), e(2, 3)].into(),
                &cells,
            )
            .is_none()
        );
        // Node 2 moves, node 3 goes, node 4 comes; one more cell is seen.
        let more: BTreeSet<[i32; 2]> = [[0, 0], [1, 0], [2, 0]].into();
        let d2 = t
            .next(
                vec![node(1, 0.005), node(2, 1.2), node(4, 3.0)],
                [e(1, 2), e(2, 4)].into(),
                &more,
            )
            .unwrap();
        assert_eq!(d2.explored, vec![[2, 0]]);
        assert_eq!(d2.seq, 2);
        assert_eq!(
            d2.nodes.iter().map(|n| n.id).collect::<Vec<_>>(),
            vec![2, 4]
        );
        assert_eq!(d2.removed_nodes, vec![3]);
        g.apply(&d2).unwrap();
        assert_eq!(g.nodes().keys().copied().collect::<Vec<_>>(), vec![1, 2, 4]);
        assert_eq!(g.edges().len(), 2);
    }
}

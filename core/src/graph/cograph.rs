use std::collections::BTreeSet;

use super::{Edge, GraphDelta, GraphError, NodeId, Nodes, RobotName};

/// One robot's COGraph at some version: its nodes and edges in its own frame.
///
/// Version n is the graph after the robot's n-th delta; version 0 is empty.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CoGraph {
    robot: RobotName,
    version: u64,
    #[serde(with = "saved_nodes")]
    nodes: Nodes,
    edges: BTreeSet<Edge>,
    explored: BTreeSet<[i32; 2]>,
}

impl CoGraph {
    /// The empty graph (version 0) of `robot`.
    pub fn new(robot: RobotName) -> Self {
        Self {
            robot,
            version: 0,
            nodes: Nodes::default(),
            edges: BTreeSet::new(),
            explored: BTreeSet::new(),
        }
    }

    /// The robot the graph belongs to.
    pub fn robot(&self) -> &RobotName {
        &self.robot
    }

    /// Number of deltas applied.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Nodes by id.
    pub fn nodes(&self) -> &Nodes {
        &self.nodes
    }

    /// Edges, sorted.
    pub fn edges(&self) -> &BTreeSet<Edge> {
        &self.edges
    }

    /// Cells the robot said it observed ([`GraphDelta::explored`]), so far.
    pub fn explored(&self) -> &BTreeSet<[i32; 2]> {
        &self.explored
    }

    /// Applies `delta` whole or not at all: on error the graph is unchanged.
    ///
    /// Order within a delta: removed edges, removed nodes (with the edges that
    /// touch them), nodes added or updated, added edges. `delta` must already
    /// pass [`GraphDelta::validate`].
    pub fn apply(&mut self, delta: &GraphDelta) -> Result<(), GraphError> {
        self.check(delta)?;
        for e in &delta.removed_edges {
            self.edges.remove(e);
        }
        for id in &delta.removed_nodes {
            self.nodes.remove(id);
            self.edges.retain(|e| !e.touches(*id));
        }
        for n in &delta.nodes {
            self.nodes.insert(n);
        }
        self.edges.extend(delta.added_edges.iter().copied());
        self.explored.extend(delta.explored.iter().copied());
        self.version = delta.seq;
        Ok(())
    }

    /// Everything [`Self::apply`] could fail on, checked without changing anything.
    pub fn check(&self, delta: &GraphDelta) -> Result<(), GraphError> {
        if delta.robot != self.robot {
            return Err(GraphError::WrongRobot {
                graph: self.robot.to_string(),
                delta: delta.robot.to_string(),
            });
        }
        if delta.seq != self.version + 1 {
            return Err(GraphError::BadSeq {
                expected: self.version + 1,
                got: delta.seq,
            });
        }
        for e in &delta.removed_edges {
            if !self.edges.contains(e) {
                return Err(GraphError::RemoveUnknownEdge(e.low(), e.high()));
            }
        }
        let removed: BTreeSet<NodeId> = delta.removed_nodes.iter().copied().collect();
        for id in &delta.removed_nodes {
            if !self.nodes.contains_key(id) {
                return Err(GraphError::RemoveUnknownNode(*id));
            }
        }
        let added: BTreeSet<NodeId> = delta.nodes.iter().map(|n| n.id).collect();
        let present = |id: NodeId| {
            added.contains(&id) || (self.nodes.contains_key(&id) && !removed.contains(&id))
        };
        for e in &delta.added_edges {
            if !present(e.low()) || !present(e.high()) {
                return Err(GraphError::EdgeToUnknownNode(e.low(), e.high()));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{Feature, Node};

    fn node(id: NodeId) -> Node {
        Node {
            id,
            position: [id as f32, 0.0, 0.0],
            size: [0.5; 3],
            label: "chair".into(),
            feature: Feature::Code(vec![1, 2, 3]),
        }
    }

    fn robot() -> RobotName {
        RobotName::new("r1").unwrap()
    }

    #[test]
    fn apply_builds_versions_and_rejects_without_change() {
        let mut g = CoGraph::new(robot());
        let mut d1 = GraphDelta::new(robot(), 1);
        d1.nodes = vec![node(1), node(2), node(3)];
        d1.added_edges = vec![Edge::new(1, 2).unwrap(), Edge::new(3, 2).unwrap()];
        g.apply(&d1).unwrap();
        assert_eq!(g.version(), 1);
        assert_eq!(g.edges().len(), 2);

        // Edge to a node removed in the same delta: rejected, graph unchanged.
        let mut bad = GraphDelta::new(robot(), 2);
        bad.removed_nodes = vec![3];
        bad.added_edges = vec![Edge::new(1, 3).unwrap()];
        let before = g.clone();
        assert_eq!(g.apply(&bad), Err(GraphError::EdgeToUnknownNode(1, 3)));
        assert_eq!(g, before);

        let mut skip = GraphDelta::new(robot(), 3);
        skip.nodes = vec![node(9)];
        assert!(matches!(
            g.apply(&skip),
            Err(GraphError::BadSeq {
                expected: 2,
                got: 3
            })
        ));

        let mut d2 = GraphDelta::new(robot(), 2);
        d2.removed_nodes = vec![3];
        g.apply(&d2).unwrap();
        assert_eq!(g.nodes().len(), 2);
        assert_eq!(
            g.edges().iter().copied().collect::<Vec<_>>(),
            vec![Edge::new(1, 2).unwrap()]
        );

        let mut d3 = GraphDelta::new(robot(), 3);
        d3.removed_nodes = vec![42];
        assert_eq!(g.apply(&d3), Err(GraphError::RemoveUnknownNode(42)));
    }
}

// The nodes in the saved form of a team map: features as runs of bytes.
mod saved_nodes {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::graph::{Feature, Node, NodeId, Nodes, QuantizedFeature};

    #[derive(Serialize)]
    struct Out<'a> {
        id: NodeId,
        position: [f32; 3],
        size: [f32; 3],
        label: &'a str,
        // Dense: the floats; coded: the code; quantized: its bytes as
        // `code`, its scale and norm.
        kind: Kind,
        #[serde(serialize_with = "crate::saved::f32s::serialize")]
        values: &'a [f32],
        #[serde(serialize_with = "crate::saved::i8s::serialize")]
        code: &'a [i8],
        scale: [f32; 2],
    }

    #[derive(Clone, Copy, Serialize, Deserialize)]
    enum Kind {
        Dense,
        Code,
        Quantized,
    }

    #[derive(Deserialize)]
    struct In {
        id: NodeId,
        position: [f32; 3],
        size: [f32; 3],
        label: String,
        kind: Kind,
        #[serde(with = "crate::saved::f32s")]
        values: Vec<f32>,
        #[serde(with = "crate::saved::i8s")]
        code: Vec<i8>,
        scale: [f32; 2],
    }

    pub fn serialize<S: Serializer>(nodes: &Nodes, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(nodes.values().map(|n| {
            let (kind, values, code, scale): (Kind, &[f32], &[i8], [f32; 2]) = match &n.feature {
                Feature::Dense(f) => (Kind::Dense, f, &[], [0.0; 2]),
                Feature::Code(c) => (Kind::Code, &[], c, [0.0; 2]),
                Feature::Quantized(q) => (Kind::Quantized, &[], &q.bytes, [q.scale, q.norm]),
            };
            Out {
                id: n.id,
                position: n.position,
                size: n.size,
                label: &n.label,
                kind,
                values,
                code,
                scale,
            }
        }))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Nodes, D::Error> {
        let nodes: Vec<In> = Vec::deserialize(d)?;
        Ok(nodes
            .into_iter()
            .map(|n| {
                let feature = match n.kind {
                    Kind::Dense => Feature::Dense(n.values),
                    Kind::Code => Feature::Code(n.code),
                    Kind::Quantized => Feature::Quantized(QuantizedFeature {
                        scale: n.scale[0],
                        norm: n.scale[1],
                        bytes: n.code.into(),
                    }),
                };
                let node = Node {
                    id: n.id,
                    position: n.position,
                    size: n.size,
                    label: n.label,
                    feature,
                };
                (n.id, node)
            })
            .collect())
    }
}

use std::collections::HashSet;

use serde::{Deserialize, Serialize};

use super::{Edge, Feature, GraphError, Node, NodeId, RobotName};

/// Names the codec that made a delta's codes: its id and the fingerprint of
/// its weights, so a code is never decoded by a different codec.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CodecTag {
    /// The codec's id, e.g. `minilm-indoor-k3`.
    pub id: String,
    /// Checksum of the codec's weights ([`crate::codec::FeatureCodec::fingerprint`]).
    pub fingerprint: u32,
}

/// One robot's change to its COGraph since its previous delta.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GraphDelta {
    /// The robot that sends it.
    pub robot: RobotName,
    /// 1, 2, 3, ... per robot.
    pub seq: u64,
    /// The codec of the codes among `nodes`; required when any node is coded.
    pub codec: Option<CodecTag>,
    /// Yaw (radians) of the robot's local x-axis against the team's reference
    /// direction, when the robot has a compass.
    pub heading: Option<f32>,
    /// Nodes added or updated.
    pub nodes: Vec<Node>,
    /// Ids of nodes removed.
    pub removed_nodes: Vec<NodeId>,
    /// Edges added.
    pub added_edges: Vec<Edge>,
    /// Edges removed.
    pub removed_edges: Vec<Edge>,
    /// Cells of the robot's frame newly observed, free or occupied: squares
    /// of [`EXPLORED_CELL_M`] in xy, cell `[i, j]` covering
    /// `[i, i + 1) × [j, j + 1)` cells. Optional: without it the service
    /// takes what the robot observed from its nodes. It is what negative
    /// evidence reads ("this robot looked there and saw no such object").
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub explored: Vec<[i32; 2]>,
}

/// Side (metres) of an explored cell ([`GraphDelta::explored`]).
pub const EXPLORED_CELL_M: f32 = 1.0;

/// Largest |cell index| of an explored cell: 100 km from the robot's origin.
pub const MAX_CELL_INDEX: i32 = 100_000;

/// The explored cell that holds point `p` (robot frame).
pub fn explored_cell(p: [f32; 3]) -> [i32; 2] {
    let c = |x: f32| (x / EXPLORED_CELL_M).floor().clamp(-1e9, 1e9) as i32;
    [c(p[0]), c(p[1])]
}

impl GraphDelta {
    /// An empty delta.
    pub fn new(robot: RobotName, seq: u64) -> Self {
        Self {
            robot,
            seq,
            codec: None,
            heading: None,
            nodes: Vec::new(),
            removed_nodes: Vec::new(),
            added_edges: Vec::new(),
            removed_edges: Vec::new(),
            explored: Vec::new(),
        }
    }

    /// Checks what needs no graph state: every node (see [`Node::validate`]),
    /// unique node ids, a finite heading, a codec named when any node is
    /// coded, and codes of one of the `code_lens` (a ladder's tiers) when given.
    pub fn validate(
        &self,
        dim: Option<usize>,
        code_lens: Option<&[usize]>,
    ) -> Result<(), GraphError> {
        if self.heading.is_some_and(|h| !h.is_finite()) {
            return Err(GraphError::HeadingNotFinite);
        }
        if let Some(&cell) = self
            .explored
            .iter()
            .find(|c| c.iter().any(|x| x.abs() > MAX_CELL_INDEX))
        {
            return Err(GraphError::ExploredCell(cell));
        }
        let mut seen = HashSet::with_capacity(self.nodes.len());
        for node in &self.nodes {
            if !seen.insert(node.id) {
                return Err(GraphError::DuplicateNode(node.id));
            }
            node.validate(dim)?;
            if let Feature::Code(c) = &node.feature {
                if self.codec.is_none() {
                    return Err(GraphError::MissingCodec(node.id));
                }
                if let Some(k) = code_lens
                    && !k.contains(&c.len())
                {
                    return Err(GraphError::CodeLength {
                        node: node.id,
                        expected: k.to_vec(),
                        got: c.len(),
                    });
                }
            }
        }
        Ok(())
    }
}

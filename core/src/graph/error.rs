use super::NodeId;

/// Why a graph value or a delta is not acceptable. Each variant names the
/// offending field so that callers can report it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// Robot names are 1 to 64 of `[A-Za-z0-9_-]`.
    #[error("robot: name {0:?} is not 1 to 64 of [A-Za-z0-9_-]")]
    BadRobotName(String),
    /// Seq must be the robot's last seq + 1.
    #[error("seq: expected {expected}, got {got}")]
    BadSeq {
        /// The seq the graph expects next.
        expected: u64,
        /// The seq the delta carries.
        got: u64,
    },
    /// A number is NaN or infinite.
    #[error("nodes[{node}].{field}: NaN or infinite number")]
    NotFinite {
        /// The node id.
        node: NodeId,
        /// The field name.
        field: &'static str,
    },
    /// The heading is NaN or infinite.
    #[error("heading: NaN or infinite")]
    HeadingNotFinite,
    /// An explored cell lies farther than 100 km from the robot's origin.
    #[error("explored: cell {0:?} is more than 100000 cells from the origin")]
    ExploredCell([i32; 2]),
    /// A box size is negative.
    #[error("nodes[{0}].size: negative")]
    NegativeSize(NodeId),
    /// A label is longer than 128 bytes.
    #[error("nodes[{node}].label: {len} bytes, more than 128")]
    LabelTooLong {
        /// The node id.
        node: NodeId,
        /// The label's length in bytes.
        len: usize,
    },
    /// A dense feature has the wrong dimension.
    #[error("nodes[{node}].feature: dimension {got}, expected {expected}")]
    FeatureDimension {
        /// The node id.
        node: NodeId,
        /// The dimension the team uses.
        expected: usize,
        /// The dimension sent.
        got: usize,
    },
    /// A dense feature is all zeros, so it has no direction.
    #[error("nodes[{0}].feature: zero norm")]
    ZeroFeature(NodeId),
    /// A code has the wrong number of components.
    #[error("nodes[{node}].code: {got} components, the codec makes {expected:?}")]
    CodeLength {
        /// The node id.
        node: NodeId,
        /// Code lengths the codec's tiers make.
        expected: Vec<usize>,
        /// Components sent.
        got: usize,
    },
    /// A JSON node must carry exactly one of `feature`, `code` and `code_bytes`.
    #[error("nodes[{0}]: needs exactly one of feature, code and code_bytes")]
    FeatureOrCode(NodeId),
    /// A node carries a code but the delta names no codec.
    #[error("codec: node {0} carries a code but the delta names no codec")]
    MissingCodec(NodeId),
    /// A node id appears twice among a delta's nodes.
    #[error("nodes: id {0} appears more than once")]
    DuplicateNode(NodeId),
    /// An edge joins a node to itself.
    #[error("edges: edge joins node {0} to itself")]
    SelfLoop(NodeId),
    /// An edge names a node the robot does not have after the delta.
    #[error("edges: edge ({0}, {1}) names a node the robot does not have")]
    EdgeToUnknownNode(NodeId, NodeId),
    /// A removal names a node the robot does not have.
    #[error("removed_nodes: node {0} is unknown")]
    RemoveUnknownNode(NodeId),
    /// A removal names an edge the robot does not have.
    #[error("removed_edges: edge ({0}, {1}) is unknown")]
    RemoveUnknownEdge(NodeId, NodeId),
    /// A delta for one robot was applied to another robot's graph.
    #[error("robot: delta is for {delta}, graph is {graph}")]
    WrongRobot {
        /// The graph's robot.
        graph: String,
        /// The delta's robot.
        delta: String,
    },
}

impl GraphError {
    /// The field to blame, as a path into the JSON delta (`nodes[3].size`).
    pub fn field(&self) -> String {
        match self {
            Self::BadRobotName(_) | Self::WrongRobot { .. } => "robot".into(),
            Self::BadSeq { .. } => "seq".into(),
            Self::NotFinite { node, field } => format!("nodes[{node}].{field}"),
            Self::HeadingNotFinite => "heading".into(),
            Self::ExploredCell(_) => "explored".into(),
            Self::NegativeSize(n) => format!("nodes[{n}].size"),
            Self::LabelTooLong { node, .. } => format!("nodes[{node}].label"),
            Self::FeatureDimension { node, .. } | Self::ZeroFeature(node) => {
                format!("nodes[{node}].feature")
            }
            Self::CodeLength { node, .. } => format!("nodes[{node}].code"),
            Self::FeatureOrCode(n) => format!("nodes[{n}]"),
            Self::MissingCodec(_) => "codec".into(),
            Self::DuplicateNode(_) => "nodes".into(),
            Self::SelfLoop(_) | Self::EdgeToUnknownNode(..) => "edges".into(),
            Self::RemoveUnknownNode(_) => "removed_nodes".into(),
            Self::RemoveUnknownEdge(..) => "removed_edges".into(),
        }
    }

    /// A stable machine-readable code (`negative_size`).
    pub fn code(&self) -> &'static str {
        match self {
            Self::BadRobotName(_) => "bad_robot_name",
            Self::WrongRobot { .. } => "wrong_robot",
            // The service answers a gap with 409 and this code.
            Self::BadSeq { .. } => "seq_gap",
            Self::NotFinite { .. } | Self::HeadingNotFinite => "not_finite",
            Self::ExploredCell(_) => "explored_cell_out_of_range",
            Self::NegativeSize(_) => "negative_size",
            Self::LabelTooLong { .. } => "label_too_long",
            Self::FeatureDimension { .. } => "feature_dimension",
            Self::ZeroFeature(_) => "zero_feature",
            Self::CodeLength { .. } => "code_length",
            Self::FeatureOrCode(_) => "feature_or_code",
            Self::MissingCodec(_) => "missing_codec",
            Self::DuplicateNode(_) => "duplicate_node",
            Self::SelfLoop(_) => "self_loop",
            Self::EdgeToUnknownNode(..) => "edge_to_unknown_node",
            Self::RemoveUnknownNode(_) => "remove_unknown_node",
            Self::RemoveUnknownEdge(..) => "remove_unknown_edge",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seq_gap_has_the_code_the_service_answers_with() {
        // The code documented to clients is the one sent: `seq_gap`.
        let e = GraphError::BadSeq {
            expected: 3,
            got: 5,
        };
        assert_eq!(e.code(), "seq_gap");
        assert_eq!(e.field(), "seq");
    }
}

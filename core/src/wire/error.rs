use crate::graph::{GraphError, NodeId};

/// Why a delta cannot be put on or taken off the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// The bytes are not a protobuf `GraphDelta` (truncated or corrupted).
    #[error("not a cograph.v1.GraphDelta: {0}")]
    Protobuf(#[from] prost::DecodeError),
    /// The delta is well-formed protobuf but not an acceptable delta.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// A number is outside what the wire carries.
    #[error("nodes[{node}].{field}: {value} is outside the range the wire carries")]
    OutOfRange {
        /// The node id.
        node: NodeId,
        /// The field.
        field: &'static str,
        /// The value.
        value: f32,
    },
    /// A column's length does not match the node count.
    #[error("{column}: {got} entries for {nodes} nodes, expected {expected}")]
    ColumnLength {
        /// The column, e.g. `coded.position_cm`.
        column: &'static str,
        /// Number of nodes in the block.
        nodes: usize,
        /// Entries expected.
        expected: usize,
        /// Entries present.
        got: usize,
    },
    /// Ids accumulate past u32::MAX.
    #[error("{0}: ids overflow u32")]
    IdOverflow(&'static str),
    /// A delta-coded id list repeats an id (a difference of 0).
    #[error("{column}: id {id} appears more than once")]
    RepeatedId {
        /// The column.
        column: &'static str,
        /// The id.
        id: NodeId,
    },
    /// A label index names neither a vocabulary label nor an extra label.
    #[error(
        "nodes[{node}].label: index {index} is outside the vocabulary and the delta's extra labels"
    )]
    LabelIndex {
        /// The node id.
        node: NodeId,
        /// The index.
        index: u32,
    },
    /// The delta was made against another label vocabulary.
    #[error(
        "vocabulary_fingerprint: delta uses vocabulary {got:08x}, this side has {expected:08x}"
    )]
    VocabularyMismatch {
        /// This side's vocabulary fingerprint.
        expected: u32,
        /// The delta's.
        got: u32,
    },
    /// More nodes, edges or extra labels than the limits allow.
    #[error("{what}: {got} is more than the limit of {limit}")]
    TooLarge {
        /// What was counted.
        what: &'static str,
        /// How many there were.
        got: usize,
        /// The limit.
        limit: usize,
    },
    /// A node carries a code but the delta names no codec.
    #[error("codec: coded nodes present but no codec named")]
    MissingCodec,
    /// `tier_blocks` present without a `coded` block.
    #[error("tier_blocks: present without a coded block")]
    MissingCodedBlock,
    /// A tier block's code length is not longer than the block before it.
    #[error("tier_blocks: code length {got} after {previous}; each block's codes must be longer")]
    TierBlockOrder {
        /// The previous block's code length.
        previous: usize,
        /// This block's.
        got: usize,
    },
}

impl WireError {
    /// The field to blame, as a path into the delta.
    pub fn field(&self) -> String {
        match self {
            Self::Protobuf(_) => "body".into(),
            Self::Graph(g) => g.field(),
            Self::OutOfRange { node, field, .. } => format!("nodes[{node}].{field}"),
            Self::ColumnLength { column, .. } | Self::RepeatedId { column, .. } => (*column).into(),
            Self::IdOverflow(c) => (*c).into(),
            Self::LabelIndex { node, .. } => format!("nodes[{node}].label"),
            Self::VocabularyMismatch { .. } => "vocabulary_fingerprint".into(),
            Self::TooLarge { what, .. } => (*what).into(),
            Self::MissingCodec => "codec".into(),
            Self::MissingCodedBlock => "coded".into(),
            Self::TierBlockOrder { .. } => "tier_blocks".into(),
        }
    }

    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            Self::Protobuf(_) => "bad_protobuf",
            Self::Graph(g) => g.code(),
            Self::OutOfRange { .. } => "out_of_range",
            Self::ColumnLength { .. } => "column_length",
            Self::IdOverflow(_) => "id_overflow",
            Self::RepeatedId { .. } => "duplicate_node",
            Self::LabelIndex { .. } => "label_index",
            Self::VocabularyMismatch { .. } => "vocabulary_mismatch",
            Self::TooLarge { .. } => "too_large",
            Self::MissingCodec => "missing_codec",
            Self::MissingCodedBlock | Self::TierBlockOrder { .. } => "tier_block_order",
        }
    }
}

use serde::{Deserialize, Serialize};

use super::{GraphError, NodeId};

/// An adjacency edge: an unordered pair of distinct node ids of one robot,
/// stored as (low, high) so that equal edges compare equal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "[NodeId; 2]", into = "[NodeId; 2]")]
pub struct Edge {
    low: NodeId,
    high: NodeId,
}

impl Edge {
    /// The edge between `a` and `b`, in either order; a node joined to itself is an error.
    pub fn new(a: NodeId, b: NodeId) -> Result<Self, GraphError> {
        if a == b {
            return Err(GraphError::SelfLoop(a));
        }
        Ok(Self {
            low: a.min(b),
            high: a.max(b),
        })
    }

    /// The smaller id.
    pub fn low(&self) -> NodeId {
        self.low
    }

    /// The larger id.
    pub fn high(&self) -> NodeId {
        self.high
    }

    /// Whether the edge touches `id`.
    pub fn touches(&self, id: NodeId) -> bool {
        self.low == id || self.high == id
    }
}

impl TryFrom<[NodeId; 2]> for Edge {
    type Error = GraphError;
    fn try_from([a, b]: [NodeId; 2]) -> Result<Self, Self::Error> {
        Self::new(a, b)
    }
}

impl From<Edge> for [NodeId; 2] {
    fn from(e: Edge) -> Self {
        [e.low, e.high]
    }
}

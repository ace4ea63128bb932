//! The COGraph model: one robot's object nodes and adjacency edges, and the
//! deltas by which it grows.

mod cograph;
mod delta;
mod edge;
mod error;
mod node;
mod nodes;
mod robot;

pub use cograph::CoGraph;
pub use delta::{CodecTag, EXPLORED_CELL_M, GraphDelta, MAX_CELL_INDEX, explored_cell};
pub use edge::Edge;
pub use error::GraphError;
pub use node::{Feature, MAX_LABEL_BYTES, Node, NodeId, QuantizedFeature};
pub use nodes::Nodes;
pub use robot::RobotName;

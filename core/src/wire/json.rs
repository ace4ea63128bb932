//! The JSON form of a delta, as robots and `cogctl encode` write it:
//! `{"seq", "heading"?, "codec"?, "nodes": [{"id", "position", "size",
//! "label", "feature" | "code"}], "edges", "removed_nodes", "removed_edges"}`.

use serde::{Deserialize, Serialize};

use crate::codec::feature_codec::quantize_code;
use crate::graph::{CodecTag, Edge, Feature, GraphDelta, GraphError, Node, NodeId, RobotName};

/// A delta as JSON.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JsonDelta {
    /// The robot; may be left out when the transport names it (a URL, a flag).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<String>,
    /// 1, 2, 3, ... per robot.
    pub seq: u64,
    /// Compass yaw in radians, when the robot has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading: Option<f32>,
    /// Codec of the nodes' codes; needed when any node carries `code`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub codec: Option<CodecTag>,
    /// Nodes added or updated.
    #[serde(default)]
    pub nodes: Vec<JsonNode>,
    /// Edges added, as `[a, b]`.
    #[serde(default)]
    pub edges: Vec<[NodeId; 2]>,
    /// Ids of nodes removed.
    #[serde(default)]
    pub removed_nodes: Vec<NodeId>,
    /// Edges removed, as `[a, b]`.
    #[serde(default)]
    pub removed_edges: Vec<[NodeId; 2]>,
}

/// A node as JSON: exactly one of `feature` (D floats) and `code` (k floats
/// from the encoder).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JsonNode {
    /// Unique within the robot.
    pub id: NodeId,
    /// Centre in metres, robot frame.
    pub position: [f32; 3],
    /// Box size in metres.
    pub size: [f32; 3],
    /// Class label.
    pub label: String,
    /// The raw feature.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature: Option<Vec<f32>>,
    /// The code, as floats.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<Vec<f32>>,
}

impl JsonDelta {
    /// Converts to a delta of `robot` (which wins over the JSON's own `robot`
    /// field when given) and checks it with [`GraphDelta::validate`].
    pub fn into_delta(self, robot: Option<RobotName>) -> Result<GraphDelta, GraphError> {
        let robot = match (robot, self.robot) {
            (Some(r), _) => r,
            (None, Some(name)) => RobotName::new(name)?,
            (None, None) => return Err(GraphError::BadRobotName(String::new())),
        };
        let nodes = self
            .nodes
            .into_iter()
            .map(|n| {
                let feature = match (n.feature, n.code) {
                    (Some(f), None) => Feature::Dense(f),
                    (None, Some(mut c)) => {
                        if !c.iter().all(|x| x.is_finite()) {
                            return Err(GraphError::NotFinite {
                                node: n.id,
                                field: "code",
                            });
                        }
                        if c.iter().all(|&x| x == 0.0) {
                            return Err(GraphError::ZeroFeature(n.id));
                        }
                        Feature::Code(quantize_code(&mut c).collect())
                    }
                    _ => return Err(GraphError::FeatureOrCode(n.id)),
                };
                Ok(Node {
                    id: n.id,
                    position: n.position,
                    size: n.size,
                    label: n.label,
                    feature,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let edges = |v: Vec<[NodeId; 2]>| {
            v.into_iter()
                .map(Edge::try_from)
                .collect::<Result<Vec<_>, _>>()
        };
        let delta = GraphDelta {
            robot,
            seq: self.seq,
            codec: self.codec,
            heading: self.heading,
            nodes,
            removed_nodes: self.removed_nodes,
            added_edges: edges(self.edges)?,
            removed_edges: edges(self.removed_edges)?,
        };
        delta.validate(None, None)?;
        Ok(delta)
    }
}

//! The JSON form of a delta, as robots and `cogctl encode` write it:
//! `{"seq", "heading"?, "codec"?, "nodes": [{"id", "position", "size",
//! "label", "feature" | "code"}], "edges", "removed_nodes", "removed_edges",
//! "explored"?}`.

use serde::{Deserialize, Serialize};

use crate::codec::feature_codec::quantize_code;
use crate::graph::{CodecTag, Edge, Feature, GraphDelta, GraphError, Node, NodeId, RobotName};

/// A delta as JSON.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct JsonDelta {
    /// The robot; may be left out when the transport names it (a URL, a flag).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::graph::RobotName>))]
    pub robot: Option<String>,
    /// 1, 2, 3, ... per robot.
    pub seq: u64,
    /// Compass yaw in radians, when the robot has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading: Option<f32>,
    /// Codec of the nodes' codes; needed when any node carries `code`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub codec: Option<JsonCodec>,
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
    /// Cells newly observed, as `[i, j]` (1 m squares of the robot's frame;
    /// see `GraphDelta::explored`). Optional.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub explored: Vec<[i32; 2]>,
}

/// The codec as JSON: its id alone (the receiver knows the fingerprint of
/// its own copy), or id and fingerprint (a code is then decoded only by
/// exactly those weights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(untagged)]
pub enum JsonCodec {
    /// `"minilm-indoor-k3"`.
    Id(String),
    /// `{"id": "minilm-indoor-k3", "fingerprint": 1285200405}`.
    Tag(CodecTag),
}

impl JsonCodec {
    /// The codec id.
    pub fn id(&self) -> &str {
        match self {
            Self::Id(id) => id,
            Self::Tag(t) => &t.id,
        }
    }

    /// The fingerprint, when given.
    pub fn fingerprint(&self) -> Option<u32> {
        match self {
            Self::Id(_) => None,
            Self::Tag(t) => Some(t.fingerprint),
        }
    }
}

/// A node as JSON: exactly one of `feature` (D floats), `code` (k floats
/// from a learned encoder, normalised and quantized here) and `code_bytes`
/// (a code as the wire carries it, any tier of a ladder: a transform tier's
/// code is packed bits, which floats would not keep).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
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
    /// A learned code, as floats.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code: Option<Vec<f32>>,
    /// A code's bytes as sent (two's-complement int8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub code_bytes: Option<Vec<i8>>,
}

impl JsonNode {
    /// The JSON form of `n`; a code as its bytes (`code_bytes`), which
    /// read back to the same code whatever tier made it.
    pub fn from_node(n: &Node) -> Self {
        let (feature, code_bytes) = match &n.feature {
            Feature::Dense(f) => (Some(f.clone()), None),
            Feature::Quantized(q) => (Some(q.values()), None),
            Feature::Code(c) => (None, Some(c.clone())),
        };
        Self {
            id: n.id,
            position: n.position,
            size: n.size,
            label: n.label.clone(),
            feature,
            code: None,
            code_bytes,
        }
    }
}

impl JsonDelta {
    /// The JSON form of `delta`; codes as their bytes.
    pub fn from_delta(delta: &GraphDelta) -> Self {
        let pair = |e: &Edge| [e.low(), e.high()];
        Self {
            robot: Some(delta.robot.to_string()),
            seq: delta.seq,
            heading: delta.heading,
            codec: delta.codec.clone().map(JsonCodec::Tag),
            nodes: delta.nodes.iter().map(JsonNode::from_node).collect(),
            edges: delta.added_edges.iter().map(pair).collect(),
            removed_nodes: delta.removed_nodes.clone(),
            removed_edges: delta.removed_edges.iter().map(pair).collect(),
            explored: delta.explored.clone(),
        }
    }

    /// Converts to a delta of `robot` (which wins over the JSON's own `robot`
    /// field when given) and checks it with [`GraphDelta::validate`].
    /// `resolve` gives the fingerprint of a codec named by id alone (`None`:
    /// unknown codec, which the caller reports).
    pub fn into_delta_with(
        self,
        robot: Option<RobotName>,
        resolve: impl Fn(&str) -> Option<u32>,
    ) -> Result<GraphDelta, GraphError> {
        let codec = match &self.codec {
            None => None,
            Some(JsonCodec::Tag(t)) => Some(t.clone()),
            Some(JsonCodec::Id(id)) => Some(CodecTag {
                id: id.clone(),
                // An unknown id keeps fingerprint 0, which no codec has; the
                // codec lookup then rejects it by name.
                fingerprint: resolve(id).unwrap_or(0),
            }),
        };
        let mut delta = Self {
            codec: None,
            ..self
        }
        .into_delta(robot)?;
        delta.codec = codec;
        delta.validate(None, None)?;
        Ok(delta)
    }

    /// Converts to a delta of `robot` (which wins over the JSON's own `robot`
    /// field when given) and checks it with [`GraphDelta::validate`]. A codec
    /// named by id alone gets the fingerprint of the shipped codec of that id.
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
                let feature = match (n.feature, n.code, n.code_bytes) {
                    (Some(f), None, None) => Feature::Dense(f),
                    (None, None, Some(b)) => Feature::Code(b),
                    (None, Some(mut c), None) => {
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
            codec: self.codec.map(|c| match c {
                JsonCodec::Tag(t) => t,
                JsonCodec::Id(id) => CodecTag {
                    fingerprint: shipped_fingerprint(&id).unwrap_or(0),
                    id,
                },
            }),
            heading: self.heading,
            nodes,
            removed_nodes: self.removed_nodes,
            added_edges: edges(self.edges)?,
            removed_edges: edges(self.removed_edges)?,
            explored: self.explored,
        };
        delta.validate(None, None)?;
        Ok(delta)
    }
}

/// The fingerprint of the shipped codec `id`.
pub fn shipped_fingerprint(id: &str) -> Option<u32> {
    crate::shipped::codec(id)?.ok().map(|c| c.fingerprint())
}

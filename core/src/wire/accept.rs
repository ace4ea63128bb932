//! The accept path: a delta's bytes as they arrive (JSON or protobuf, on
//! any transport) in, a checked [`GraphDelta`] out. The service, the fuzz
//! targets and the hostile-input property tests all call
//! [`accept_delta`], so what they test is what the service runs.
//!
//! Checked here, before anything is allocated from the input beyond the
//! limits: the body size, the robot name (and that the URL's and the
//! delta's agree), the node count, the wire form (columns, ids, labels,
//! ranges), the codec (known, same fingerprint) and every node against the
//! feature dimension and code length. Not here: what depends on the
//! robot's history (seq, node ids already used), which the service checks
//! under its lock.

use crate::graph::{GraphDelta, GraphError, RobotName};
use crate::vocabulary::LabelVocabulary;

use super::{DecodeLimits, JsonDelta, WireError, decode_delta};

/// A delta as it arrives.
#[derive(Clone, Copy, Debug)]
pub enum DeltaBody<'a> {
    /// The JSON delta (`application/json`).
    Json(&'a [u8]),
    /// The protobuf `cograph.v1.GraphDelta` (`application/x-protobuf`, gRPC).
    Protobuf(&'a [u8]),
}

impl DeltaBody<'_> {
    /// Its size in bytes.
    pub fn len(&self) -> usize {
        match self {
            Self::Json(b) | Self::Protobuf(b) => b.len(),
        }
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// What a codec (a ladder) is to the accept path: its id, fingerprint and
/// the code length of each tier.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CodecFacts {
    /// The ladder's id, e.g. `minilm-indoor-ladder` or `minilm-indoor-k3`.
    pub id: String,
    /// Its fingerprint, which a coded delta must name.
    pub fingerprint: u32,
    /// Bytes per code of each tier, cheapest first.
    pub code_lens: Vec<usize>,
}

impl From<&crate::codec::CodecLadder> for CodecFacts {
    fn from(c: &crate::codec::CodecLadder) -> Self {
        Self {
            id: c.id().to_owned(),
            fingerprint: c.fingerprint(),
            code_lens: c.code_lens(),
        }
    }
}

/// What a delta is checked against: the service's limits, label
/// vocabulary, codecs and feature dimension.
#[derive(Clone, Debug)]
pub struct AcceptRules {
    /// Largest body, bytes.
    pub body_limit: usize,
    /// Limits of the counts in a delta (nodes, edges, labels, cells).
    pub limits: DecodeLimits,
    /// The label vocabulary protobuf deltas index into.
    pub vocabulary: LabelVocabulary,
    /// The codecs coded nodes may use.
    pub codecs: Vec<CodecFacts>,
    /// The feature dimension D of dense features.
    pub dim: usize,
}

impl AcceptRules {
    /// The codec `id`.
    pub fn codec(&self, id: &str) -> Option<&CodecFacts> {
        self.codecs.iter().find(|c| c.id == id)
    }

    /// The rules of a service with the shipped vocabulary, ladders and codecs
    /// and the default limits: what the fuzz targets and property tests check
    /// against.
    pub fn shipped() -> Self {
        let codecs = crate::shipped::ladder_ids()
            .into_iter()
            .filter_map(|id| crate::shipped::ladder(id)?.ok())
            .map(|c| CodecFacts::from(&c))
            .collect();
        Self {
            body_limit: 8 << 20,
            limits: DecodeLimits::default(),
            vocabulary: crate::shipped::vocabulary(),
            codecs,
            dim: crate::shipped::feature_dim(),
        }
    }
}

/// Why a delta was not accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AcceptError {
    /// The body is larger than the limit.
    #[error("body: {got} bytes, more than the limit of {limit}")]
    TooLarge {
        /// The limit, bytes.
        limit: usize,
        /// The body's size, bytes.
        got: usize,
    },
    /// The body is not a readable delta (bad JSON, not protobuf).
    #[error("body: {0}")]
    Malformed(String),
    /// Readable, but not an acceptable delta on the wire.
    #[error(transparent)]
    Wire(WireError),
    /// Readable, but not an acceptable delta.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// Readable, but refused by a rule of the accept path.
    #[error("{field}: {message}")]
    Invalid {
        /// Stable code: `too_large`, `wrong_robot` or `unknown_codec`.
        code: &'static str,
        /// Where.
        field: &'static str,
        /// What.
        message: String,
    },
}

impl From<WireError> for AcceptError {
    fn from(e: WireError) -> Self {
        match e {
            WireError::Protobuf(p) => Self::Malformed(format!("not a cograph.v1.GraphDelta: {p}")),
            WireError::Graph(g) => Self::Graph(g),
            other => Self::Wire(other),
        }
    }
}

/// Takes one delta's bytes: `robot` is the robot the transport names (the
/// URL), if it names one; the delta's own robot must agree with it.
pub fn accept_delta(
    body: DeltaBody<'_>,
    robot: Option<&str>,
    rules: &AcceptRules,
) -> Result<GraphDelta, AcceptError> {
    if body.len() > rules.body_limit {
        return Err(AcceptError::TooLarge {
            limit: rules.body_limit,
            got: body.len(),
        });
    }
    let robot = robot.map(RobotName::new).transpose()?;
    let delta = match body {
        DeltaBody::Json(b) => parse_json(b, robot.clone(), rules)?,
        DeltaBody::Protobuf(b) => decode_delta(b, &rules.vocabulary, &rules.limits)?,
    };
    if let Some(r) = &robot
        && *r != delta.robot
    {
        return Err(wrong_robot(delta.robot.as_str(), r.as_str()));
    }
    let code_len = match &delta.codec {
        None => None,
        Some(tag) => {
            let c = rules.codec(&tag.id).ok_or_else(|| AcceptError::Invalid {
                code: "unknown_codec",
                field: "codec",
                message: format!(
                    "{:?} is not a codec of this service ({})",
                    tag.id,
                    rules
                        .codecs
                        .iter()
                        .map(|c| c.id.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })?;
            if c.fingerprint != tag.fingerprint {
                return Err(AcceptError::Invalid {
                    code: "unknown_codec",
                    field: "codec",
                    message: format!(
                        "{} with fingerprint {:08x}: this service's {} is {:08x}",
                        tag.id, tag.fingerprint, tag.id, c.fingerprint
                    ),
                });
            }
            Some(c.code_lens.as_slice())
        }
    };
    delta.validate(Some(rules.dim), code_len)?;
    Ok(delta)
}

fn wrong_robot(delta: &str, url: &str) -> AcceptError {
    AcceptError::Invalid {
        code: "wrong_robot",
        field: "robot",
        message: format!("the delta is for {delta}, the URL names {url}"),
    }
}

// The JSON delta, with its node count checked before its nodes are turned
// into a delta (the protobuf decoder checks its own counts).
fn parse_json(
    bytes: &[u8],
    robot: Option<RobotName>,
    rules: &AcceptRules,
) -> Result<GraphDelta, AcceptError> {
    let json: JsonDelta = serde_json::from_slice(bytes)
        .map_err(|e| AcceptError::Malformed(format!("not a JSON delta: {e}")))?;
    let max = rules.limits.max_nodes;
    if json.nodes.len() > max {
        return Err(AcceptError::Invalid {
            code: "too_large",
            field: "nodes",
            message: format!("{} nodes, more than the limit of {max}", json.nodes.len()),
        });
    }
    if let (Some(r), Some(j)) = (&robot, &json.robot)
        && r.as_str() != j
    {
        return Err(wrong_robot(j, r.as_str()));
    }
    Ok(json.into_delta_with(robot, |id| rules.codec(id).map(|c| c.fingerprint))?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{Feature, Node};

    fn delta(robot: &str) -> GraphDelta {
        let mut d = GraphDelta::new(RobotName::new(robot).unwrap(), 1);
        d.nodes.push(Node {
            id: 1,
            position: [0.0, 0.0, 0.5],
            size: [0.3, 0.3, 0.3],
            label: "chair".into(),
            feature: Feature::Dense(vec![0.05; crate::shipped::feature_dim()]),
        });
        d
    }

    #[test]
    fn json_and_protobuf_bodies_come_out_the_same_delta() {
        let rules = AcceptRules::shipped();
        let d = delta("robot_a");
        let json = serde_json::to_vec(&JsonDelta::from_delta(&d)).unwrap();
        let pb = super::super::encode_delta(&d, &rules.vocabulary).unwrap();
        let a = accept_delta(DeltaBody::Json(&json), Some("robot_a"), &rules).unwrap();
        let b = accept_delta(DeltaBody::Protobuf(&pb), None, &rules).unwrap();
        assert_eq!(a.robot, b.robot);
        assert_eq!(a.nodes.len(), b.nodes.len());
    }

    #[test]
    fn each_rule_refuses_with_its_own_error() {
        let mut rules = AcceptRules::shipped();
        let json = serde_json::to_vec(&JsonDelta::from_delta(&delta("robot_a"))).unwrap();
        let refused =
            |body, robot, rules: &AcceptRules| accept_delta(body, robot, rules).unwrap_err();
        assert!(matches!(
            refused(DeltaBody::Json(b"{"), None, &rules),
            AcceptError::Malformed(_)
        ));
        assert!(matches!(
            refused(DeltaBody::Json(&json), Some("robot_b"), &rules),
            AcceptError::Invalid {
                code: "wrong_robot",
                ..
            }
        ));
        assert!(matches!(
            refused(DeltaBody::Json(&json), Some("bad name!"), &rules),
            AcceptError::Graph(GraphError::BadRobotName(_))
        ));
        assert!(matches!(
            refused(DeltaBody::Protobuf(&[0x0f, 0xff]), None, &rules),
            AcceptError::Malformed(_)
        ));
        rules.dim = 512;
        assert!(matches!(
            refused(DeltaBody::Json(&json), None, &rules),
            AcceptError::Graph(_)
        ));
        rules.body_limit = 10;
        assert!(matches!(
            refused(DeltaBody::Json(&json), None, &rules),
            AcceptError::TooLarge { limit: 10, .. }
        ));
    }
}

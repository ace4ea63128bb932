//! The service's JSON model: what REST bodies look like. The service speaks
//! these types; REST serialises them as they are, gRPC converts them to the
//! messages of `cograph/v1/map_service.proto`.

use serde::{Deserialize, Serialize};

use super::JsonNode;
use crate::graph::NodeId;
use crate::merge::{GlobalNodeId, MergeConfig};
use crate::wire::MapName;

/// Whether a robot's frame is tied to the global frame yet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum AlignmentState {
    /// Its nodes are in the global map.
    Aligned,
    /// Waiting for enough evidence.
    Pending,
}

/// A robot's alignment as the API reports it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AlignmentView {
    /// Aligned or pending.
    pub state: AlignmentState,
    /// Rotation about z (radians) when aligned: p_global = Rz(yaw) p_local + translation.
    pub yaw: Option<f32>,
    /// Translation (metres) when aligned.
    pub translation: Option<[f32; 3]>,
    /// Feature matches behind the estimate (or the latest attempt).
    pub matched_pairs: usize,
    /// Matches that agree with it.
    pub inliers: usize,
    /// Inliers of the best contradicting hypothesis that negative evidence
    /// did not rule out: the margin the winner had (or, while pending, why
    /// the best one was not enough).
    #[serde(default)]
    pub runner_up: usize,
    /// Nodes of either robot that the transform puts where the other robot
    /// observed and mapped something else (negative evidence against it; a
    /// few, as missed and false detections make).
    #[serde(default)]
    pub conflicts: usize,
    /// While pending: the pending robots it is grouped with, which join
    /// the map together with it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<crate::graph::RobotName>))]
    pub pending_group: Vec<String>,
    /// The kind of the latest decision about it (see `AlignmentRecord`):
    /// `withdrawn` while it is pending again after one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_decision: Option<String>,
}

/// One alignment decision in a robot's history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AlignmentRecord {
    /// The robot's graph version when it was decided.
    pub robot_version: u64,
    /// `anchor`, `recognized`, `joined` (through a pending group),
    /// `realigned` (re-estimated from its current evidence) or `withdrawn`
    /// (no longer wins clearly: off the map, pending again).
    pub kind: String,
    /// For `recognized` and `joined`: the robot whose graph the link that
    /// placed it goes to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::graph::RobotName>))]
    pub via: Option<String>,
    /// Rotation about z, radians.
    pub yaw: f32,
    /// Translation, metres.
    pub translation: [f32; 3],
    /// Feature matches behind it.
    pub matched_pairs: usize,
    /// Matches that agree with it.
    pub inliers: usize,
    /// Inliers of the best contradicting hypothesis not ruled out.
    pub runner_up: usize,
    /// Contradictions against it (negative evidence).
    #[serde(default)]
    pub conflicts: usize,
    /// When (RFC 3339).
    pub decided_at: String,
}

/// `GET /v1/robots/{robot}/alignments`: every alignment decision about a
/// robot, oldest first; the last one is in force.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct AlignmentHistory {
    /// The robot.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::graph::RobotName))]
    pub robot: String,
    /// Its decisions.
    pub alignments: Vec<AlignmentRecord>,
}

/// The answer to an accepted delta.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct UploadReceipt {
    /// The robot.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::graph::RobotName))]
    pub robot: String,
    /// Its version after this delta.
    pub version: u64,
    /// Its alignment after this delta.
    pub alignment: AlignmentView,
    /// Global nodes made from this delta's nodes.
    pub global_nodes_created: usize,
    /// This delta's nodes fused into existing global nodes.
    pub global_nodes_merged: usize,
    /// Size of the request body.
    pub bytes: usize,
}

/// One robot in `GET /v1/robots`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotSummary {
    /// Name.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::graph::RobotName))]
    pub robot: String,
    /// Latest version.
    pub version: u64,
    /// Alignment.
    pub alignment: AlignmentView,
    /// Nodes in its latest graph.
    pub nodes: usize,
    /// Edges in its latest graph.
    pub edges: usize,
    /// Request bytes received over all its accepted deltas.
    pub bytes_received: u64,
    /// Codec (ladder) of its latest coded delta.
    pub codec: Option<String>,
    /// Nodes received at each tier over all its deltas, by tier id (`raw`
    /// for nodes sent raw): what its radio link carried.
    #[serde(default)]
    pub tiers: std::collections::BTreeMap<String, u64>,
}

/// `GET /v1/robots`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotList {
    /// Robots by name.
    pub robots: Vec<RobotSummary>,
}

/// `GET /v1/robots/{robot}/graph`: a robot's graph at a version, own frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RobotGraphView {
    /// Name.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::graph::RobotName))]
    pub robot: String,
    /// The version shown.
    pub version: u64,
    /// Nodes in the delta format (`feature` or `code`, as sent).
    pub nodes: Vec<JsonNode>,
    /// Edges as `[a, b]`, a < b.
    pub edges: Vec<[NodeId; 2]>,
}

/// A robot node inside a global node.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MemberView {
    /// The robot.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::graph::RobotName))]
    pub robot: String,
    /// Its node id.
    pub node: NodeId,
}

/// A node of the global map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapNodeView {
    /// Stable id.
    pub id: GlobalNodeId,
    /// Centre, global frame.
    pub position: [f32; 3],
    /// Box size.
    pub size: [f32; 3],
    /// Majority label.
    pub label: String,
    /// The robot nodes fused into it.
    pub members: Vec<MemberView>,
    /// Its feature, when asked for (`?features=true`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub feature: Option<Vec<f32>>,
}

/// `GET /v1/map/history`: every recorded change to the global map (one per
/// stored delta), in the order stored: the times at which `GET
/// /v1/map?at=` shows the map each delta left.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapHistory {
    /// The changes, oldest first (those the history's retention kept).
    pub changes: Vec<MapHistoryEntry>,
}

/// One recorded change: the delta that made it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapHistoryEntry {
    /// When the service received it (RFC 3339), for `GET /v1/map?at=`.
    pub at: String,
    /// The robot.
    #[cfg_attr(feature = "openapi", schema(value_type = crate::graph::RobotName))]
    pub robot: String,
    /// The delta's seq.
    pub seq: u64,
}

/// `GET /v1/map`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapView {
    /// Nodes by id.
    pub nodes: Vec<MapNodeView>,
    /// Edges as `[a, b]`, a < b.
    pub edges: Vec<[GlobalNodeId; 2]>,
}

/// A change to the global map, as `GET /v1/events` and gRPC `WatchMap` send
/// it. The first one a watcher gets is a snapshot: the whole map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapChange {
    /// 1, 2, 3, ... since the service started; a snapshot carries the
    /// sequence of the latest change it includes.
    pub sequence: u64,
    /// The whole map (after connecting, or after the watcher fell behind):
    /// nodes not in it are gone.
    pub snapshot: bool,
    /// Nodes created or changed, as they are now.
    pub upserted: Vec<MapNodeView>,
    /// Nodes removed.
    pub removed: Vec<GlobalNodeId>,
    /// Edges that appeared.
    pub added_edges: Vec<[GlobalNodeId; 2]>,
    /// Edges that disappeared.
    pub removed_edges: Vec<[GlobalNodeId; 2]>,
}

/// A ball to search in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Near {
    /// Centre, global frame.
    pub center: [f32; 3],
    /// Radius, metres.
    pub radius: f32,
}

/// `POST /v1/query`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct QueryRequest {
    /// The query feature, D floats; empty when `text` is given.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub embedding: Vec<f32>,
    /// The query as words ("fire extinguisher"), embedded by the service's
    /// text model; instead of `embedding`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub text: Option<String>,
    /// Results wanted (default 5).
    #[serde(default = "default_k")]
    pub k: usize,
    /// Only nodes this robot contributed to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::graph::RobotName>))]
    pub robot: Option<String>,
    /// Only nodes within this ball.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub near: Option<Near>,
    /// Answer as the map was at this time (RFC 3339), from the stored
    /// versions and alignment history.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<String>,
    /// Rank every row, never only the candidates of the ANN index (which
    /// large maps use by default; see the service's `[ann]` config).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub exact: bool,
}

fn default_k() -> usize {
    5
}

/// One ranked result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QueryResult {
    /// The global node.
    pub node: GlobalNodeId,
    /// Cosine to the query.
    pub score: f32,
    /// Its label.
    pub label: String,
    /// Its centre.
    pub position: [f32; 3],
    /// Its size.
    pub size: [f32; 3],
    /// Its members.
    pub members: Vec<MemberView>,
}

/// The answer to a query.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct QueryResponse {
    /// Best first.
    pub results: Vec<QueryResult>,
}

/// A codec (a ladder of tiers) the service decodes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CodecInfo {
    /// Id.
    pub id: String,
    /// Checksum of its tiers' weights.
    pub fingerprint: u32,
    /// Feature dimension D.
    pub dim: usize,
    /// Code length of its cheapest tier.
    pub code_len: usize,
    /// Its tiers, cheapest first.
    #[serde(default)]
    pub tiers: Vec<TierInfo>,
}

/// One tier of a ladder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TierInfo {
    /// Id, e.g. `minilm-wpca-16`.
    pub id: String,
    /// Weights checksum.
    pub fingerprint: u32,
    /// Bytes per code on the wire (an anchored tier's anchor included).
    pub code_len: usize,
    /// `learned` or `transform`.
    pub kind: String,
}

/// `GET /v1/info`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ServiceInfo {
    /// The server's version.
    pub version: String,
    /// Feature dimension D the service takes.
    pub feature_dim: usize,
    /// Codecs it decodes.
    pub codecs: Vec<CodecInfo>,
    /// The codec whose decoded space merging compares features in.
    pub matching_codec: String,
    /// Merge thresholds in force.
    pub thresholds: MergeConfig,
    /// Largest accepted request body, bytes.
    pub body_limit: usize,
    /// Map size (nodes) from which a query ranks only the ANN index's
    /// candidates, unless it asks for `exact`; 0: never.
    #[serde(default)]
    pub ann_min_nodes: usize,
}

/// Every error body: `{"error": {"code", "field", "message"}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorBody {
    /// The error.
    pub error: ErrorDetail,
}

/// What went wrong.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorDetail {
    /// A stable machine-readable code, e.g. `seq_gap`.
    pub code: String,
    /// The offending field, e.g. `nodes[3].feature`, when one is to blame.
    pub field: Option<String>,
    /// A sentence for people.
    pub message: String,
}

/// What a token may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Uploads for one robot, and reads.
    Robot,
    /// Reads and queries.
    Operator,
    /// Everything, and tokens.
    Admin,
}

impl Role {
    /// The role's name, as stored and shown.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Robot => "robot",
            Self::Operator => "operator",
            Self::Admin => "admin",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for Role {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "robot" => Ok(Self::Robot),
            "operator" => Ok(Self::Operator),
            "admin" => Ok(Self::Admin),
            other => Err(format!("{other:?} is not a role (robot, operator, admin)")),
        }
    }
}

/// `POST /v1/tokens`: a token to make.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TokenRequest {
    /// Its role.
    pub role: Role,
    /// For a `robot` token (required there, refused elsewhere): its robot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::graph::RobotName>))]
    pub robot: Option<String>,
    /// What it is for, for people.
    #[serde(default)]
    pub label: String,
    /// The maps it may act on; empty: every map. A token limited to maps
    /// cannot manage tokens or maps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub maps: Vec<MapName>,
}

/// A token as listed: never its secret.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TokenView {
    /// Public id (the `<id>` of `cg_<id>_<secret>`), for revoking.
    pub id: String,
    /// Its role.
    pub role: Role,
    /// For a robot token, its robot.
    #[cfg_attr(feature = "openapi", schema(value_type = Option<crate::graph::RobotName>))]
    pub robot: Option<String>,
    /// What it is for.
    pub label: String,
    /// When it was made (RFC 3339).
    pub created_at: String,
    /// When it was revoked, if it was.
    pub revoked_at: Option<String>,
    /// The maps it may act on; empty: every map.
    #[serde(default)]
    pub maps: Vec<MapName>,
}

/// `PUT /v1/maps/{map}`: a map to make.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct MapRequest {
    /// Its merge thresholds; default: the server's (`[merge]`). They hold
    /// for the map's whole life: a rebuild replays its deltas under them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thresholds: Option<MergeConfig>,
}

/// A map of the deployment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapInfo {
    /// Its name (`default`: the map of the routes without `/maps/{map}`).
    pub name: MapName,
    /// Its merge thresholds.
    pub thresholds: MergeConfig,
    /// When it was made (RFC 3339); None for `default`, which always is.
    #[serde(default)]
    pub created_at: Option<String>,
}

/// `GET /v1/maps`: every map, `default` first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MapList {
    /// The maps.
    pub maps: Vec<MapInfo>,
}

/// The answer to `POST /v1/tokens`: the token, shown this once.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TokenCreated {
    /// The token to send as `Authorization: Bearer TOKEN`; not stored.
    pub token: String,
    /// What is stored about it.
    pub info: TokenView,
}

/// `GET /v1/tokens`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct TokenList {
    /// Oldest first.
    pub tokens: Vec<TokenView>,
}

/// `GET /v1/backup`: what the copy of the database holds, sent as the
/// answer's headers (the body is the SQLite file).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BackupInfo {
    /// The file's size in bytes.
    pub bytes: u64,
    /// Deltas it holds.
    pub deltas: u64,
    /// The newest delta's place in the order of acceptance (None: no delta).
    pub last_order: Option<u64>,
    /// When the newest delta was received (RFC 3339).
    pub last_received_at: Option<String>,
}

impl BackupInfo {
    /// Header: [`BackupInfo::deltas`].
    pub const DELTAS_HEADER: &'static str = "x-cograph-deltas";
    /// Header: [`BackupInfo::last_order`].
    pub const LAST_ORDER_HEADER: &'static str = "x-cograph-last-order";
    /// Header: [`BackupInfo::last_received_at`].
    pub const LAST_RECEIVED_HEADER: &'static str = "x-cograph-last-received-at";
}

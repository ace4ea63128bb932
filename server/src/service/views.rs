//! The team map rendered as the API's JSON model ([`cograph_core::wire::api`]).

use std::collections::BTreeMap;

use cograph_core::graph::{Feature, Node, RobotName};
use cograph_core::merge::{GlobalMap, GlobalNode, MapChanges, QueryHit, TeamMap};
use cograph_core::wire::JsonNode;
use cograph_core::wire::api::{
    AlignmentRecord, AlignmentState, AlignmentView, MapChange, MapNodeView, MapView, MemberView,
    QueryResponse, QueryResult, RobotGraphView, RobotSummary,
};

use crate::store::{StoredDecision, StoredGraph};

/// A global node as the API shows it.
pub type MapNode = MapNodeView;

/// A robot's alignment, or its latest attempt (and its pending group) while pending.
pub fn alignment_view(team: &TeamMap, name: &RobotName) -> Option<AlignmentView> {
    let r = team.robot(name)?;
    Some(match r.alignment() {
        Some(a) => AlignmentView {
            state: AlignmentState::Aligned,
            yaw: Some(a.transform.yaw),
            translation: Some(a.transform.translation),
            matched_pairs: a.matched_pairs,
            inliers: a.inliers,
            runner_up: a.runner_up,
            conflicts: a.conflicts,
            pending_group: Vec::new(),
            last_decision: r.last_decision().map(|k| k.as_str().to_owned()),
        },
        None => {
            let (matched_pairs, inliers, runner_up) = r.last_attempt();
            AlignmentView {
                state: AlignmentState::Pending,
                yaw: None,
                translation: None,
                matched_pairs,
                inliers,
                runner_up,
                conflicts: 0,
                last_decision: r.last_decision().map(|k| k.as_str().to_owned()),
                pending_group: team
                    .pending_group(name)
                    .iter()
                    .map(ToString::to_string)
                    .collect(),
            }
        }
    })
}

/// A stored decision as the history shows it.
pub fn alignment_record(d: StoredDecision) -> AlignmentRecord {
    let a = d.decision.alignment;
    AlignmentRecord {
        robot_version: d.decision.robot_version,
        kind: d.decision.kind.as_str().to_owned(),
        via: d.decision.via.map(|v| v.to_string()),
        yaw: a.transform.yaw,
        translation: a.transform.translation,
        matched_pairs: a.matched_pairs,
        inliers: a.inliers,
        runner_up: a.runner_up,
        conflicts: a.conflicts,
        decided_at: d.decided_at,
    }
}

/// One robot's line in the robot list.
pub fn robot_summary(
    team: &TeamMap,
    name: &RobotName,
    bytes_received: u64,
    codec: Option<String>,
    tiers: BTreeMap<String, u64>,
) -> Option<RobotSummary> {
    let r = team.robot(name)?;
    Some(RobotSummary {
        robot: name.to_string(),
        version: r.graph().version(),
        alignment: alignment_view(team, name)?,
        nodes: r.graph().nodes().len(),
        edges: r.graph().edges().len(),
        bytes_received,
        codec,
        tiers,
    })
}

/// A stored graph in the delta's node format.
pub fn robot_graph(name: &RobotName, version: u64, g: StoredGraph) -> RobotGraphView {
    RobotGraphView {
        robot: name.to_string(),
        version,
        nodes: g
            .nodes
            .into_iter()
            .map(|n| {
                JsonNode::from_node(&Node {
                    id: n.id,
                    position: n.position,
                    size: n.size,
                    label: n.label,
                    // As sent: the code when it came coded.
                    feature: n.code.map_or(n.feature, Feature::Code),
                })
            })
            .collect(),
        edges: g.edges.into_iter().map(|(a, b)| [a, b]).collect(),
    }
}

fn members(n: &GlobalNode) -> Vec<MemberView> {
    n.members
        .iter()
        .map(|m| MemberView {
            robot: m.robot.to_string(),
            node: m.node,
        })
        .collect()
}

/// A global node of `map`.
pub fn map_node(map: &GlobalMap, n: &GlobalNode, features: bool) -> MapNodeView {
    MapNodeView {
        id: n.id,
        position: n.position,
        size: n.size,
        label: n.label.clone(),
        members: members(n),
        feature: features.then(|| map.feature(n.id).unwrap_or_default().to_vec()),
    }
}

/// The whole global map.
pub fn map_view(map: &GlobalMap, features: bool) -> MapView {
    MapView {
        nodes: map.nodes().map(|n| map_node(map, n, features)).collect(),
        edges: map.edges().map(|(a, b)| [a, b]).collect(),
    }
}

/// Ranked hits with their nodes.
pub fn query_response(map: &GlobalMap, hits: &[QueryHit]) -> QueryResponse {
    QueryResponse {
        results: hits
            .iter()
            .filter_map(|h| {
                let n = map.node(h.node)?;
                Some(QueryResult {
                    node: n.id,
                    score: h.score,
                    label: n.label.clone(),
                    position: n.position,
                    size: n.size,
                    members: members(n),
                })
            })
            .collect(),
    }
}

/// A delta's change to the global map as watchers get it (numbered when it
/// is sent); None when it changed nothing.
pub fn map_change(map: &GlobalMap, changes: &MapChanges) -> Option<MapChange> {
    (!changes.is_empty()).then(|| MapChange {
        sequence: 0,
        snapshot: false,
        upserted: changes
            .upserted
            .iter()
            .filter_map(|id| map.node(*id))
            .map(|n| map_node(map, n, false))
            .collect(),
        removed: changes.removed.iter().copied().collect(),
        added_edges: changes.added_edges.iter().map(|&(a, b)| [a, b]).collect(),
        removed_edges: changes.removed_edges.iter().map(|&(a, b)| [a, b]).collect(),
    })
}

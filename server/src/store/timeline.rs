//! The timeline (`map_changes`, `map_views`): each stored delta's change to
//! the global map, and now and then the whole map as it stood right after a
//! delta (a view), so that the map at a past time is the newest view by then
//! plus the changes after it, read without a rebuild ([`super::Store::timeline`],
//! then [`TimelineRows::fold`]).
//!
//! Both are written in the transaction of their delta, from what the writer
//! announced to watchers (the same `MapChange`), and hold no features: a
//! look back that wants features (or a query) rebuilds the team map.

use std::collections::{BTreeMap, BTreeSet};

use super::StoreError;
use cograph_core::merge::GlobalNodeId;
use cograph_core::wire::api::{MapChange, MapNodeView, MapView, MemberView};
use serde::{Deserialize, Serialize};

// A global node as the timeline keeps it: the map's node view, no feature.
#[derive(Serialize, Deserialize)]
struct Node {
    id: GlobalNodeId,
    position: [f32; 3],
    size: [f32; 3],
    label: String,
    members: Vec<(String, u32)>,
}

#[derive(Serialize, Deserialize)]
struct Change {
    upserted: Vec<Node>,
    removed: Vec<GlobalNodeId>,
    added_edges: Vec<[GlobalNodeId; 2]>,
    removed_edges: Vec<[GlobalNodeId; 2]>,
}

#[derive(Serialize, Deserialize)]
struct View {
    nodes: Vec<Node>,
    edges: Vec<[GlobalNodeId; 2]>,
}

impl From<&MapNodeView> for Node {
    fn from(n: &MapNodeView) -> Self {
        Self {
            id: n.id,
            position: n.position,
            size: n.size,
            label: n.label.clone(),
            members: n
                .members
                .iter()
                .map(|m| (m.robot.clone(), m.node))
                .collect(),
        }
    }
}

impl From<Node> for MapNodeView {
    fn from(n: Node) -> Self {
        Self {
            id: n.id,
            position: n.position,
            size: n.size,
            label: n.label,
            members: n
                .members
                .into_iter()
                .map(|(robot, node)| MemberView { robot, node })
                .collect(),
            feature: None,
        }
    }
}

/// A delta's change as stored (empty: it changed nothing).
pub fn encode_change(change: Option<&MapChange>) -> Result<Vec<u8>, postcard::Error> {
    change.map_or_else(
        || Ok(Vec::new()),
        |c| {
            postcard::to_stdvec(&Change {
                upserted: c.upserted.iter().map(Node::from).collect(),
                removed: c.removed.clone(),
                added_edges: c.added_edges.clone(),
                removed_edges: c.removed_edges.clone(),
            })
        },
    )
}

/// The whole map as a stored view (features left out).
pub fn encode_view(view: &MapView) -> Result<Vec<u8>, postcard::Error> {
    postcard::to_stdvec(&View {
        nodes: view.nodes.iter().map(Node::from).collect(),
        edges: view.edges.clone(),
    })
}

/// What a look back reads: the newest view by then (None: the empty map
/// before the first delta) and every change after it up to then, in order.
#[derive(Debug, Default)]
pub struct TimelineRows {
    pub(super) view: Option<Vec<u8>>,
    pub(super) changes: Vec<Vec<u8>>,
}

impl TimelineRows {
    /// The map these rows add up to, as `GET /v1/map` shows it without
    /// features.
    pub fn fold(self) -> Result<MapView, StoreError> {
        let corrupt = |e: postcard::Error| StoreError::Corrupt(format!("timeline: {e}"));
        let mut nodes: BTreeMap<GlobalNodeId, MapNodeView> = BTreeMap::new();
        let mut edges: BTreeSet<[GlobalNodeId; 2]> = BTreeSet::new();
        if let Some(bytes) = &self.view {
            let v: View = postcard::from_bytes(bytes).map_err(corrupt)?;
            nodes.extend(v.nodes.into_iter().map(|n| (n.id, n.into())));
            edges.extend(v.edges);
        }
        for bytes in self.changes.iter().filter(|b| !b.is_empty()) {
            let c: Change = postcard::from_bytes(bytes).map_err(corrupt)?;
            // In the order the writer announces them: removals, then the
            // nodes as they became, then the edges.
            for id in &c.removed {
                nodes.remove(id);
            }
            nodes.extend(c.upserted.into_iter().map(|n| (n.id, n.into())));
            for e in &c.removed_edges {
                edges.remove(e);
            }
            edges.extend(c.added_edges);
        }
        Ok(MapView {
            nodes: nodes.into_values().collect(),
            edges: edges.into_iter().collect(),
        })
    }
}

//! Each pending robot's feature matches against the global map, cached and
//! kept up to date: a robot's new nodes are compared with the whole map (one
//! blocked matrix product), and the map's changed nodes with the pending
//! robots' nodes. A retry then costs what changed, not graph × map.

use std::collections::BTreeMap;

use super::TeamMap;
use crate::graph::{GraphDelta, NodeId, RobotName};
use crate::merge::{Correspondence, GlobalNodeId, MatchQuery};
use crate::vector::dot;

impl TeamMap {
    // How many matches a cached node keeps: more than the vote uses, so that
    // losing one (its global node changed) still leaves the vote's share.
    fn cache_width(&self) -> usize {
        2 * self.config.max_matches_per_node.max(1)
    }

    // After a pending robot's delta: drops the cached matches of its removed
    // and updated nodes and compares its new and updated nodes with the map.
    pub(super) fn update_own_candidates(&mut self, delta: &GraphDelta) {
        let width = self.cache_width();
        let tau = self.config.tau_sim;
        let Some(state) = self.robots.get_mut(&delta.robot) else {
            return;
        };
        let Some(cache) = &mut state.candidates else {
            return;
        };
        for id in &delta.removed_nodes {
            cache.remove(id);
        }
        let ids: Vec<NodeId> = delta.nodes.iter().map(|n| n.id).collect();
        let queries: Vec<MatchQuery<'_>> = delta
            .nodes
            .iter()
            .filter_map(|n| {
                Some(MatchQuery {
                    label: &n.label,
                    feature: state.matching.get(&n.id)?,
                })
            })
            .collect();
        if queries.len() != ids.len() {
            // A node without a matching feature: rebuild from scratch later.
            state.candidates = None;
            return;
        }
        let probe = self.config.probe_labels;
        let found = self
            .map
            .matching_index()
            .top_matches(&queries, tau, width, probe);
        for (id, hits) in ids.into_iter().zip(found) {
            cache.insert(id, hits);
        }
    }

    // Brings every pending robot's cache up to date with the global nodes
    // created, changed or removed since the last call.
    pub(super) fn refresh_candidates(&mut self) {
        let touched = self.map.take_touched();
        if touched.is_empty() {
            return;
        }
        let width = self.cache_width();
        let tau = self.config.tau_sim;
        let live: Vec<(GlobalNodeId, &[f32])> = touched
            .iter()
            .filter_map(|&g| self.map.match_feature(g).map(|f| (g, f)))
            .collect();
        for state in self.robots.values_mut() {
            if state.alignment.is_some() {
                continue;
            }
            let Some(cache) = &mut state.candidates else {
                continue;
            };
            for (id, hits) in cache.iter_mut() {
                let before = hits.len();
                hits.retain(|(g, _)| !touched.contains(g));
                let mut changed = hits.len() != before;
                if let Some(f) = state.matching.get(id) {
                    for &(g, gf) in &live {
                        let c = dot(f, gf);
                        if c >= tau {
                            hits.push((g, c));
                            changed = true;
                        }
                    }
                }
                if changed {
                    hits.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
                    hits.truncate(width);
                    state.dirty = true;
                }
            }
        }
    }

    // Builds a pending robot's cache from scratch when it has none.
    pub(super) fn ensure_candidates(&mut self, robot: &RobotName) {
        let width = self.cache_width();
        let tau = self.config.tau_sim;
        let Some(state) = self.robots.get_mut(robot) else {
            return;
        };
        if state.candidates.is_some() || state.alignment.is_some() {
            return;
        }
        let (ids, queries): (Vec<NodeId>, Vec<MatchQuery<'_>>) = state
            .graph
            .nodes()
            .values()
            .filter_map(|n| {
                let feature = state.matching.get(&n.id)?;
                Some((
                    n.id,
                    MatchQuery {
                        label: &n.label,
                        feature,
                    },
                ))
            })
            .unzip();
        let probe = self.config.probe_labels;
        let found = self
            .map
            .matching_index()
            .top_matches(&queries, tau, width, probe);
        state.candidates = Some(ids.into_iter().zip(found).collect::<BTreeMap<_, _>>());
        state.dirty = true;
    }

    // The cached matches of a pending robot as correspondences for the vote:
    // its node centres (own frame) against the global nodes' centres.
    pub(super) fn map_correspondences(&self, robot: &RobotName) -> Vec<Correspondence> {
        let Some(state) = self.robots.get(robot) else {
            return Vec::new();
        };
        let Some(cache) = &state.candidates else {
            return Vec::new();
        };
        let per_node = self.config.max_matches_per_node.max(1);
        let mut out = Vec::new();
        for (id, hits) in cache {
            let Some(node) = state.graph.nodes().get(id) else {
                continue;
            };
            for &(g, cos) in hits.iter().take(per_node) {
                if let Some(gn) = self.map.node(g) {
                    out.push(Correspondence {
                        source: u64::from(*id),
                        target: g,
                        cos,
                        local: node.position,
                        target_position: gn.position,
                    });
                }
            }
        }
        out
    }
}

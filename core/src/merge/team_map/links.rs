//! The evidence between two robots' graphs: where one robot's frame sits in
//! the other's, and whether that answer wins clearly.
//!
//! A [`PairLink`] is a function of the two robots' evidence alone (each node
//! where its evidence placed it, within `evidence_move` of its graph's
//! centre; never of the order their deltas came in, nor of the global
//! map): the smaller graph's nodes
//! search the larger's for their best feature matches, the matches vote
//! ([`PlaceRecognizer`]), and negative evidence ([`super::evidence`]) weighs
//! the hypotheses. That is what makes the team's alignments order
//! independent: they are read off the links.
//!
//! The matches are cached with the evidence versions they are of: when only
//! the searching side changed, only its changed nodes search again.

use std::collections::BTreeMap;

use super::{Alignment, RobotState, TeamMap};
use crate::graph::{NodeId, RobotName};
use crate::merge::place_recognition::wins_clearly;
use crate::merge::transform::wrap_angle;
use crate::merge::{Correspondence, MatchQuery, PlaceRecognizer};

/// What the evidence between robots `lo` and `hi` (lower name first) says.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Verdict {
    /// `lo`'s frame → `hi`'s frame, when the best hypothesis wins clearly.
    pub accepted: Option<Alignment>,
    /// The winner's inliers less its contradictions: the link's weight in
    /// the spanning tree.
    pub score: f32,
    /// (matched pairs, best inliers, runner-up inliers) of the vote, for a
    /// pending robot's report.
    pub attempt: (usize, usize, usize),
}

impl Verdict {
    /// What the spanning tree reads of it: the accepted alignment and its
    /// score (none when not accepted).
    pub(super) fn in_tree(&self) -> Option<(Alignment, f32)> {
        self.accepted.map(|a| (a, self.score))
    }
}

/// The cached evidence between two robots.
#[derive(Clone, Debug)]
pub(super) struct PairLink {
    // Whether `lo`'s nodes search `hi`'s (the smaller graph searches).
    source_is_lo: bool,
    // Evidence versions (source, target) that `matches` and `verdict` are of.
    versions: (u64, u64),
    // Source node → its best matches among the target's nodes (id, cosine).
    matches: BTreeMap<NodeId, Vec<(u64, f32)>>,
    /// The verdict at `versions`.
    pub verdict: Verdict,
}

impl TeamMap {
    /// Whether the cached link between `lo` and `hi` (lower name first) is
    /// of their current evidence.
    pub(super) fn link_is_fresh(&self, key: &(RobotName, RobotName)) -> bool {
        let (Some(lo), Some(hi)) = (self.robots.get(&key.0), self.robots.get(&key.1)) else {
            return true;
        };
        let (source_is_lo, versions) = Self::sides(lo, hi);
        self.links
            .get(key)
            .is_some_and(|c| c.source_is_lo == source_is_lo && c.versions == versions)
    }

    // Which side searches (the smaller graph), and the (source, target)
    // evidence versions.
    fn sides(lo: &RobotState, hi: &RobotState) -> (bool, (u64, u64)) {
        let source_is_lo = lo.graph.nodes().len() <= hi.graph.nodes().len();
        let (source, target) = if source_is_lo { (lo, hi) } else { (hi, lo) };
        (source_is_lo, (source.evidence, target.evidence))
    }

    /// The link between `lo` and `hi` (lower name first) judged on their
    /// current graphs, from `cached` (the link as it was; taken, not
    /// changed in place, so that many links can be judged at once).
    pub(super) fn judged_link(
        &self,
        key: &(RobotName, RobotName),
        cached: Option<PairLink>,
    ) -> Option<PairLink> {
        let (lo, hi) = (self.robots.get(&key.0)?, self.robots.get(&key.1)?);
        let (source_is_lo, versions) = Self::sides(lo, hi);
        let (source, target) = if source_is_lo { (lo, hi) } else { (hi, lo) };
        // Reuse the cache when the same side searches an unchanged target:
        // then only source nodes changed since the cache need to search.
        let (mut matches, since) = match cached {
            Some(c) if c.source_is_lo == source_is_lo && c.versions.1 == versions.1 => {
                (c.matches, c.versions.0)
            }
            _ => (BTreeMap::new(), 0),
        };
        self.search_matches(source, target, &mut matches, since);
        let verdict = self.judge(source, target, &matches, source_is_lo);
        Some(PairLink {
            source_is_lo,
            versions,
            matches,
            verdict,
        })
    }

    // `source`'s nodes changed after version `since` (all, for 0) search
    // `target`'s for their best matches; nodes gone are dropped.
    fn search_matches(
        &self,
        source: &RobotState,
        target: &RobotState,
        matches: &mut BTreeMap<NodeId, Vec<(u64, f32)>>,
        since: u64,
    ) {
        matches.retain(|id, _| source.graph.nodes().contains_key(id));
        let searching: Vec<(&crate::graph::Node, Vec<f32>)> = source
            .graph
            .nodes()
            .values()
            .filter(|n| {
                since == 0
                    || source
                        .evidence_at
                        .get(&n.id)
                        .is_none_or(|&(v, _)| v > since)
            })
            .filter_map(|n| Some((n, source.matching(n.id)?)))
            .collect();
        let (ids, queries): (Vec<NodeId>, Vec<MatchQuery<'_>>) = searching
            .iter()
            .map(|(n, feature)| {
                (
                    n.id,
                    MatchQuery {
                        label: &n.label,
                        feature,
                    },
                )
            })
            .unzip();
        if ids.is_empty() {
            return;
        }
        let width = self.config.max_matches_per_node.max(1);
        let tau = self.config.tau_sim;
        // Twice the width from the index, then every cosine again with the
        // one row score (`MatchIndex::score`): the index scores few queries
        // row by row and many by GEMM, whose sums differ in the last bits,
        // and the vote must not depend on how many nodes a delta happened
        // to carry.
        let found = target
            .index
            .top_matches(&queries, tau, 2 * width, self.config.probe_labels);
        for ((id, q), hits) in ids.into_iter().zip(&queries).zip(found) {
            let mut exact: Vec<(u64, f32)> = hits
                .into_iter()
                .filter_map(|(t, _)| Some((t, target.index.score(t, q.feature)?)))
                .filter(|&(_, c)| c >= tau)
                .collect();
            exact.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            exact.truncate(width);
            matches.insert(id, exact);
        }
    }

    // Whether negative evidence rules a hypothesis out as a winner: it puts
    // `contradiction_min` nodes, and `contradiction_ratio` of its inliers,
    // where the other robot observed something else.
    fn contradicted(&self, inliers: usize, conflicts: usize) -> bool {
        conflicts >= self.config.contradiction_min
            && conflicts as f32 >= self.config.contradiction_ratio * inliers as f32
    }

    // The vote over the matches, the hypotheses that negative evidence
    // contradicts ruled out, and the acceptance rule; the result as `lo` → `hi`.
    fn judge(
        &self,
        source: &RobotState,
        target: &RobotState,
        matches: &BTreeMap<NodeId, Vec<(u64, f32)>>,
        source_is_lo: bool,
    ) -> Verdict {
        let mut corr = Vec::new();
        for (id, hits) in matches {
            let Some(local) = source.evidence_position(*id) else {
                continue;
            };
            for &(t, cos) in hits {
                let at = NodeId::try_from(t)
                    .ok()
                    .and_then(|t| target.evidence_position(t));
                if let Some(target_position) = at {
                    corr.push(Correspondence {
                        source: u64::from(*id),
                        target: t,
                        cos,
                        local,
                        target_position,
                    });
                }
            }
        }
        // Yaw from the source frame into the target's, when both sent a heading.
        let yaw = match (source.heading, target.heading) {
            (Some(s), Some(t)) => Some(wrap_angle(s - t)),
            _ => None,
        };
        let rec = PlaceRecognizer::new(&self.config).recognize(corr, yaw);
        // Negative evidence: each hypothesis's contradictions. The winner
        // is the best scored (inliers less contradictions) among those not
        // contradicted themselves; a runner-up counts its inliers plus the
        // contradictions the winner has more than it (less, if it has more).
        let conflicts: Vec<usize> = rec
            .hypotheses
            .iter()
            .map(|h| self.conflicts(source, target, &h.transform))
            .collect();
        let score = |i: usize| rec.hypotheses[i].inliers as i64 - conflicts[i] as i64;
        let winner = (0..rec.hypotheses.len())
            .filter(|&i| !self.contradicted(rec.hypotheses[i].inliers, conflicts[i]))
            .max_by(|&a, &b| {
                score(a)
                    .cmp(&score(b))
                    .then(rec.hypotheses[a].inliers.cmp(&rec.hypotheses[b].inliers))
                    .then(b.cmp(&a))
            });
        let Some(i) = winner else {
            let best = rec.hypotheses.iter().map(|h| h.inliers).max().unwrap_or(0);
            return Verdict {
                accepted: None,
                score: 0.0,
                attempt: (rec.matched_pairs, best, 0),
            };
        };
        let best = rec.hypotheses[i];
        let runner_up = (0..rec.hypotheses.len())
            .filter(|&j| j != i)
            .map(|j| {
                let credit = conflicts[i] as i64 - conflicts[j] as i64;
                (rec.hypotheses[j].inliers as i64 + credit).max(0) as usize
            })
            .max()
            .unwrap_or(0);
        let clear = rec.matched_pairs >= self.config.n_match
            && wins_clearly(&self.config, rec.free_yaw, best.inliers, runner_up);
        let transform = if source_is_lo {
            best.transform
        } else {
            best.transform.inverse()
        };
        let (score, conflicts) = (score(i) as f32, conflicts[i]);
        Verdict {
            accepted: clear.then_some(Alignment {
                transform,
                matched_pairs: rec.matched_pairs,
                inliers: best.inliers,
                runner_up,
                conflicts,
            }),
            score,
            attempt: (rec.matched_pairs, best.inliers, runner_up),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::GraphDelta;
    use crate::merge::{AlignMode, MergeConfig};
    use crate::simulation::{Order, SimConfig, Simulation};

    // A team of two robots with every delta in, the second robot, and its
    // nodes as it sent them.
    fn team(config: MergeConfig) -> (TeamMap, RobotName, Vec<crate::graph::Node>) {
        let sim = Simulation::generate(
            &crate::shipped::table(),
            &SimConfig {
                robots: 2,
                ..SimConfig::default()
            },
        );
        let mut team = TeamMap::new(config);
        for (_, d) in sim.arrivals(Order::Batch) {
            team.apply(&d, AlignMode::Search).unwrap();
        }
        (team, sim.robots[1].robot.clone(), sim.final_delta(1).nodes)
    }

    // The robot's next delta: every node again as sent (the same feature),
    // moved by `dx` along x, the first relabelled to `label` when given.
    fn again(
        team: &TeamMap,
        robot: &RobotName,
        sent: &[crate::graph::Node],
        dx: f32,
        label: Option<&str>,
    ) -> GraphDelta {
        let graph = team.robot(robot).unwrap().graph();
        let mut d = GraphDelta::new(robot.clone(), graph.version() + 1);
        for (i, n) in sent.iter().enumerate() {
            let mut n = n.clone();
            n.position[0] += dx;
            if let (0, Some(l)) = (i, label) {
                n.label = l.to_owned();
            }
            d.nodes.push(n);
        }
        d
    }

    // The robot's evidence version and whether its link is cached fresh.
    fn evidence(team: &TeamMap, robot: &RobotName) -> (u64, bool) {
        let names: Vec<RobotName> = team.robots.keys().cloned().collect();
        (
            team.robots[robot].evidence,
            team.link_is_fresh(&(names[0].clone(), names[1].clone())),
        )
    }

    #[test]
    fn a_move_within_evidence_move_leaves_the_links_and_a_larger_one_judges_again() {
        let (mut team, robot, sent) = team(MergeConfig::default());
        let (before, fresh) = evidence(&team, &robot);
        assert!(fresh);
        // A few millimetres: the graph takes it, the evidence does not.
        let d = again(&team, &robot, &sent, 0.005, None);
        team.apply(&d, AlignMode::Search).unwrap();
        assert_eq!(team.robot(&robot).unwrap().graph().version(), d.seq);
        assert_eq!(evidence(&team, &robot), (before, true));
        // Past evidence_move from where the evidence placed each node.
        let d = again(&team, &robot, &sent, 0.025, None);
        team.apply(&d, AlignMode::Search).unwrap();
        assert_eq!(evidence(&team, &robot), (d.seq, true));
        // A new label is new evidence, however still the node.
        let d = again(&team, &robot, &sent, 0.025, Some("a label nobody uses"));
        team.apply(&d, AlignMode::Search).unwrap();
        assert_eq!(evidence(&team, &robot).0, d.seq);
        // A removal too.
        let graph = team.robot(&robot).unwrap().graph();
        let mut d = GraphDelta::new(robot.clone(), graph.version() + 1);
        d.removed_nodes.push(*graph.nodes().keys().next().unwrap());
        team.apply(&d, AlignMode::Search).unwrap();
        assert_eq!(evidence(&team, &robot).0, d.seq);
    }

    #[test]
    fn with_evidence_move_zero_every_move_judges_again() {
        let config = MergeConfig {
            evidence_move: 0.0,
            ..MergeConfig::default()
        };
        let (mut team, robot, sent) = team(config);
        let d = again(&team, &robot, &sent, 0.005, None);
        team.apply(&d, AlignMode::Search).unwrap();
        assert_eq!(evidence(&team, &robot), (d.seq, true));
    }
}

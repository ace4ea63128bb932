//! Finding and improving alignments during live ingest:
//!
//! 1. the first robot (or the configured reference) anchors the global frame;
//! 2. a pending robot is matched against the other pending robots, and a
//!    clear win links the two into a pending group;
//! 3. pending robots are matched against the global map until nothing more
//!    aligns; a robot that aligns brings its whole pending group along;
//! 4. aligned robots whose fused nodes now give more evidence than their
//!    alignment had are re-estimated, and moved when the estimate moves.
//!
//! Every result is an [`AlignmentDecision`], stored, so that replay repeats it.

use std::collections::BTreeMap;

use super::{Alignment, AlignmentDecision, AlignmentKind, GroupLink, IngestOutcome, TeamMap};
use crate::graph::{NodeId, RobotName};
use crate::merge::transform::wrap_angle;
use crate::merge::{Correspondence, FeatureIndex, PlaceRecognizer, Recognition, Transform};

impl TeamMap {
    // Live ingest: every step of the module docs, after `robot`'s delta.
    pub(super) fn search(&mut self, robot: &RobotName, out: &mut IngestOutcome) {
        if self.anchor.is_none() {
            let anchor = self
                .config
                .reference_robot
                .clone()
                .unwrap_or_else(|| robot.clone());
            if self.robots.contains_key(&anchor) {
                let alignment = Alignment {
                    transform: Transform::IDENTITY,
                    matched_pairs: 0,
                    inliers: 0,
                    runner_up: 0,
                };
                self.decide(&anchor, alignment, AlignmentKind::Anchor, None, out);
                self.join_group(&anchor, out);
            }
        }
        if self.is_pending(robot) {
            self.link_pending(robot);
        }
        if self.anchor.is_some() {
            loop {
                self.refresh_candidates();
                let pending: Vec<RobotName> = self
                    .robots
                    .iter()
                    .filter(|(_, s)| s.alignment.is_none())
                    .map(|(n, _)| n.clone())
                    .collect();
                let mut progressed = false;
                for name in pending {
                    if !self.is_pending(&name) {
                        continue; // joined with a group earlier in this pass
                    }
                    if let Some(alignment) = self.attempt(&name) {
                        self.decide(&name, alignment, AlignmentKind::Recognized, None, out);
                        self.join_group(&name, out);
                        progressed = true;
                    }
                }
                if !progressed {
                    break;
                }
            }
        }
        self.reestimate(out);
    }

    fn is_pending(&self, robot: &RobotName) -> bool {
        self.robots
            .get(robot)
            .is_some_and(|s| s.alignment.is_none())
    }

    // Yaw from `robot`'s frame into `other`'s, when both sent a heading.
    fn yaw_between(&self, robot: &RobotName, other: &RobotName) -> Option<f32> {
        let h = self.robots.get(robot)?.heading?;
        let h0 = self.robots.get(other)?.heading?;
        Some(wrap_angle(h - h0))
    }

    // One recognition attempt of a pending robot against the global map, if
    // its evidence changed since the last; the alignment when accepted.
    fn attempt(&mut self, name: &RobotName) -> Option<Alignment> {
        self.ensure_candidates(name);
        if !self.robots.get(name)?.dirty {
            return None;
        }
        let yaw = match &self.anchor {
            Some(a) => self.yaw_between(name, a),
            None => None,
        };
        let rec = PlaceRecognizer::new(&self.config).recognize(self.map_correspondences(name), yaw);
        let accepted = self.accept(&rec);
        let state = self.robots.get_mut(name)?;
        state.dirty = false;
        if accepted.is_none() {
            state.last_attempt = (
                rec.matched_pairs,
                rec.best.map_or(0, |h| h.inliers),
                rec.runner_up,
            );
        }
        accepted
    }

    fn accept(&self, rec: &Recognition) -> Option<Alignment> {
        rec.accepted(&self.config).map(|h| Alignment {
            transform: h.transform,
            matched_pairs: rec.matched_pairs,
            inliers: h.inliers,
            runner_up: rec.runner_up,
        })
    }

    // Matches pending `robot` against every other pending robot it is not
    // yet grouped with; a clear win links the two.
    fn link_pending(&mut self, robot: &RobotName) {
        let Some(state) = self.robots.get(robot) else {
            return;
        };
        let ids: Vec<NodeId> = state.matching.keys().copied().collect();
        let queries: Vec<&[f32]> = state.matching.values().map(Vec::as_slice).collect();
        let grouped: Vec<RobotName> = self.group_of(robot).into_iter().map(|(r, _)| r).collect();
        let width = self.config.max_matches_per_node.max(1);
        let mut found = Vec::new();
        for (other, os) in &self.robots {
            if os.alignment.is_some() || grouped.contains(other) {
                continue;
            }
            let mut index = FeatureIndex::default();
            for (id, f) in &os.matching {
                index.upsert(u64::from(*id), f);
            }
            let hits = index.top_matches(&queries, self.config.tau_sim, width);
            let mut corr = Vec::new();
            for (id, hits) in ids.iter().zip(hits) {
                let Some(node) = state.graph.nodes().get(id) else {
                    continue;
                };
                for (target, cos) in hits {
                    let tn = NodeId::try_from(target)
                        .ok()
                        .and_then(|t| os.graph.nodes().get(&t));
                    if let Some(tn) = tn {
                        corr.push(Correspondence {
                            source: u64::from(*id),
                            target,
                            cos,
                            local: node.position,
                            target_position: tn.position,
                        });
                    }
                }
            }
            let yaw = self.yaw_between(robot, other);
            let rec = PlaceRecognizer::new(&self.config).recognize(corr, yaw);
            if let Some(alignment) = self.accept(&rec) {
                found.push(GroupLink {
                    from: robot.clone(),
                    to: other.clone(),
                    alignment,
                });
            }
        }
        // One link per group reached: a second into the same group would
        // only be a cycle that the breadth-first join ignores anyway.
        for link in found {
            if !self.group_of(robot).iter().any(|(r, _)| *r == link.to) {
                self.links.push(link);
            }
        }
    }

    // `robot`'s pending group, itself included: each member with the
    // transform from its frame into `robot`'s, found breadth-first.
    pub(super) fn group_of(&self, robot: &RobotName) -> Vec<(RobotName, Transform)> {
        let mut seen: BTreeMap<RobotName, Transform> = BTreeMap::new();
        seen.insert(robot.clone(), Transform::IDENTITY);
        let mut queue = vec![robot.clone()];
        while let Some(r) = queue.pop() {
            let to_r = seen[&r];
            for l in &self.links {
                // l.alignment: l.from's frame → l.to's frame.
                let (other, other_to_r) = if l.to == r {
                    (&l.from, to_r.then_after(&l.alignment.transform))
                } else if l.from == r {
                    (&l.to, to_r.then_after(&l.alignment.transform.inverse()))
                } else {
                    continue;
                };
                if !seen.contains_key(other) {
                    seen.insert(other.clone(), other_to_r);
                    queue.push(other.clone());
                }
            }
        }
        seen.into_iter().collect()
    }

    // `robot` just aligned: every pending member of its group follows,
    // through the chain of links, and the group's links are dropped.
    fn join_group(&mut self, robot: &RobotName, out: &mut IngestOutcome) {
        let Some(base) = self.robots.get(robot).and_then(|s| s.alignment) else {
            return;
        };
        let group = self.group_of(robot);
        for (member, to_robot) in &group {
            if member == robot || !self.is_pending(member) {
                continue;
            }
            // The evidence of the link that reached it.
            let link = self
                .links
                .iter()
                .find(|l| l.from == *member || l.to == *member)
                .map(|l| l.alignment);
            let alignment = Alignment {
                transform: base.transform.then_after(to_robot),
                matched_pairs: link.map_or(0, |l| l.matched_pairs),
                inliers: link.map_or(0, |l| l.inliers),
                runner_up: link.map_or(0, |l| l.runner_up),
            };
            self.decide(
                member,
                alignment,
                AlignmentKind::Joined,
                Some(robot.clone()),
                out,
            );
        }
        let members: Vec<RobotName> = group.into_iter().map(|(r, _)| r).collect();
        self.links
            .retain(|l| !members.contains(&l.from) && !members.contains(&l.to));
    }

    // Re-estimates every aligned robot (but the anchor) from its fused nodes
    // that other robots share: least squares over (its centre, the others'
    // mean centre), with the yaw kept when headings give it. A robot moves,
    // and is fused anew, when the estimate has more evidence than its
    // alignment and moves one of those nodes by more than `realign_distance`.
    fn reestimate(&mut self, out: &mut IngestOutcome) {
        let names: Vec<RobotName> = self
            .robots
            .iter()
            .filter(|(n, s)| s.alignment.is_some() && Some(*n) != self.anchor.as_ref())
            .map(|(n, _)| n.clone())
            .collect();
        for name in names {
            let Some(current) = self.robots.get(&name).and_then(|s| s.alignment) else {
                continue;
            };
            let pairs = self.shared_pairs(&name, &current.transform);
            if pairs.len() <= current.inliers || pairs.len() < self.config.n_inlier {
                continue;
            }
            let yaw = match &self.anchor {
                Some(a) => self.yaw_between(&name, a),
                None => None,
            };
            let Some(t) = Transform::fit(&pairs, yaw) else {
                continue;
            };
            let moved = t.disagreement(&current.transform, pairs.iter().map(|p| p.0));
            if moved > self.config.realign_distance {
                let alignment = Alignment {
                    transform: t,
                    matched_pairs: pairs.len(),
                    inliers: pairs.len(),
                    runner_up: 0,
                };
                self.decide(&name, alignment, AlignmentKind::Realigned, None, out);
            }
        }
    }

    // (local centre, mean global centre of the other robots' members) for
    // each of `robot`'s nodes fused with other robots' nodes, within d_merge
    // under `current`.
    fn shared_pairs(&self, robot: &RobotName, current: &Transform) -> Vec<([f32; 3], [f32; 3])> {
        let Some(state) = self.robots.get(robot) else {
            return Vec::new();
        };
        let mut pairs = Vec::new();
        for (id, g) in &state.assigned {
            let (Some(node), Some(gn)) = (state.graph.nodes().get(id), self.map.node(*g)) else {
                continue;
            };
            let mut sum = [0.0f32; 3];
            let mut n = 0;
            for m in gn.members.iter().filter(|m| m.robot != *robot) {
                let Some(ms) = self.robots.get(&m.robot) else {
                    continue;
                };
                let (Some(a), Some(mn)) = (ms.alignment, ms.graph.nodes().get(&m.node)) else {
                    continue;
                };
                let p = a.transform.apply(mn.position);
                (0..3).for_each(|j| sum[j] += p[j]);
                n += 1;
            }
            if n == 0 {
                continue;
            }
            let target = sum.map(|x| x / n as f32);
            let here = current.apply(node.position);
            if crate::vector::distance(here, target) <= self.config.d_merge {
                pairs.push((node.position, target));
            }
        }
        pairs
    }

    fn decide(
        &mut self,
        robot: &RobotName,
        alignment: Alignment,
        kind: AlignmentKind,
        via: Option<RobotName>,
        out: &mut IngestOutcome,
    ) {
        let robot_version = self.robots.get(robot).map_or(0, |s| s.graph.version());
        self.align(robot, alignment, out);
        out.decisions.push(AlignmentDecision {
            robot: robot.clone(),
            robot_version,
            alignment,
            kind,
            via,
        });
    }
}

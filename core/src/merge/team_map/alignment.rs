//! The alignments the evidence gives, and the decisions that move the map
//! there, after every live delta:
//!
//! 1. the first robot (or the configured reference) anchors the global frame;
//! 2. every link whose robots' evidence changed is judged again
//!    ([`super::links`]), several at once on rayon's pool: the same
//!    acceptance rule for a first alignment and for every re-verification,
//!    negative evidence included. Only the pairs of a robot whose evidence
//!    changed since the last search are looked at (`SearchCache`);
//! 3. the alignments are read off the accepted links: a maximum-score
//!    spanning tree grown from the anchor (ties by name), each robot's
//!    transform composed along its path, grown again only when a link's
//!    accepted alignment or score changed. Robots the tree does not reach
//!    are pending; accepted links among them are their pending groups;
//! 4. the difference from the current alignments becomes decisions, in a
//!    fixed order: withdrawals first (name order), then in tree order each
//!    new alignment (`recognized`, or `joined` when its link's robot aligned
//!    in the same step), each move past `realign_distance` (`realigned`; a
//!    move past d_merge is a different place: `withdrawn`, then aligned
//!    anew). Smaller moves keep the alignment.
//!
//! Because links are functions of the robots' evidence, step 3 is a
//! function of the current graphs alone (up to `evidence_move`): the final
//! alignments do not depend on the order the deltas came in (up to
//! `realign_distance` plus `evidence_move`). Every result is an
//! [`AlignmentDecision`], stored, so that replay repeats it.

use std::collections::{BTreeMap, BTreeSet};

use super::{Alignment, AlignmentDecision, AlignmentKind, IngestOutcome, TeamMap};
use crate::graph::RobotName;
use crate::merge::Transform;

/// What live search keeps between deltas beside the links themselves, so
/// that a delta costs work in proportion to what it changed, not to the
/// number of robot pairs. Not saved: an empty cache makes the next search
/// look at every pair again.
#[derive(Clone, Debug, Default)]
pub(super) struct SearchCache {
    // Each robot's evidence version when its links were last brought up to
    // date: a link between two robots that both still have theirs is fresh.
    judged_at: BTreeMap<RobotName, u64>,
    // The spanning tree the links give and the anchor it grew from; dropped
    // whenever a link's accepted alignment or score changes (the tree is a
    // function of those, the robots' names and the anchor alone).
    tree: Option<(RobotName, Vec<Placement>)>,
}

/// One robot's place in the spanning tree.
#[derive(Clone, Debug)]
struct Placement {
    robot: RobotName,
    // Robot frame → global frame, composed along the tree.
    transform: Transform,
    // The robot whose link placed it, and that link's evidence.
    parent: RobotName,
    evidence: Alignment,
}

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
                self.decide(&anchor, Alignment::ANCHOR, AlignmentKind::Anchor, None, out);
            }
        }
        self.refresh_links();
        let tree = match self.cache.tree.take() {
            Some((anchor, tree)) if self.anchor.as_ref() == Some(&anchor) => tree,
            _ => self.spanning_tree(),
        };
        self.follow(&tree, out);
        self.cache.tree = self.anchor.clone().map(|a| (a, tree));
        self.report_attempts();
    }

    /// The alignments the robots' current graphs give (step 3 of the module
    /// docs, every node's evidence taken where its graph has it now),
    /// without acting on them: after live search, every robot's alignment
    /// is within `realign_distance` plus `evidence_move` of this, whatever
    /// the order its deltas came in. The anchor is at the identity.
    pub fn evidence_alignments(&self) -> BTreeMap<RobotName, Transform> {
        let mut settled = self.clone();
        for r in settled.robots.values_mut() {
            r.settle();
        }
        settled.refresh_links();
        let mut out: BTreeMap<RobotName, Transform> = settled
            .anchor
            .iter()
            .map(|a| (a.clone(), Transform::IDENTITY))
            .collect();
        out.extend(
            settled
                .spanning_tree()
                .into_iter()
                .map(|p| (p.robot, p.transform)),
        );
        out
    }

    // Every link brought up to date: those whose robots' evidence changed
    // are judged again, on every core (each is a function of its two
    // robots' evidence alone, so the order they are judged in cannot
    // matter). Only pairs with a robot whose evidence changed since the
    // last refresh are looked at: the others' links are fresh already.
    fn refresh_links(&mut self) {
        let names: Vec<&RobotName> = self.robots.keys().collect();
        let changed: Vec<bool> = names
            .iter()
            .map(|n| self.cache.judged_at.get(*n) != Some(&self.robots[*n].evidence))
            .collect();
        if !changed.contains(&true) {
            return;
        }
        let mut keys = Vec::new();
        for (i, a) in names.iter().enumerate() {
            for (j, b) in names.iter().enumerate().skip(i + 1) {
                if changed[i] || changed[j] {
                    keys.push(((*a).clone(), (*b).clone()));
                }
            }
        }
        let evidence: Vec<(RobotName, u64)> = names
            .iter()
            .zip(&changed)
            .filter(|(_, c)| **c)
            .map(|(n, _)| ((*n).clone(), self.robots[*n].evidence))
            .collect();
        let mut stale = Vec::new();
        for key in keys {
            if !self.link_is_fresh(&key) {
                let cached = self.links.remove(&key);
                stale.push((key, cached));
            }
        }
        let judged: Vec<_> = {
            use rayon::prelude::*;
            let this = &*self;
            stale
                .into_par_iter()
                .map(|(key, cached)| {
                    let before = cached.as_ref().and_then(|c| c.verdict.in_tree());
                    let link = this.judged_link(&key, cached);
                    (key, before, link)
                })
                .collect()
        };
        for (key, before, link) in judged {
            if link.as_ref().and_then(|l| l.verdict.in_tree()) != before {
                self.cache.tree = None;
            }
            if let Some(link) = link {
                self.links.insert(key, link);
            }
        }
        self.cache.judged_at.extend(evidence);
    }

    // The accepted link between `a` and `b` as `a`'s frame → `b`'s.
    fn link(&self, a: &RobotName, b: &RobotName) -> Option<(Alignment, f32)> {
        let (key, flip) = if a < b {
            ((a.clone(), b.clone()), false)
        } else {
            ((b.clone(), a.clone()), true)
        };
        let v = &self.links.get(&key)?.verdict;
        let mut al = v.accepted?;
        if flip {
            al.transform = al.transform.inverse();
        }
        Some((al, v.score))
    }

    // Robots linked to `robot` by an accepted link.
    fn linked(&self, robot: &RobotName) -> Vec<RobotName> {
        self.robots
            .keys()
            .filter(|o| *o != robot && self.link(robot, o).is_some())
            .cloned()
            .collect()
    }

    // Step 3: Prim's tree from the anchor over accepted links, the highest
    // score first (ties: the lower robot name, then the lower parent name).
    // Each unplaced robot keeps its best link to the placed ones, updated
    // with each robot placed: R² link look-ups, not R³.
    fn spanning_tree(&self) -> Vec<Placement> {
        let Some(anchor) = self.anchor.as_ref() else {
            return Vec::new();
        };
        let mut names: Vec<&RobotName> = self.robots.keys().collect();
        if !self.robots.contains_key(anchor) {
            names.push(anchor);
            names.sort();
        }
        let Some(root) = names.iter().position(|n| *n == anchor) else {
            return Vec::new();
        };
        let mut placed: Vec<Option<Transform>> = vec![None; names.len()];
        placed[root] = Some(Transform::IDENTITY);
        // Per unplaced robot: (score, parent index, evidence) of its best link.
        let mut best: Vec<Option<(f32, usize, Alignment)>> = vec![None; names.len()];
        let mut tree = Vec::new();
        let mut last = root;
        loop {
            for (c, child) in names.iter().enumerate() {
                if placed[c].is_some() {
                    continue;
                }
                let Some((al, score)) = self.link(child, names[last]) else {
                    continue;
                };
                let better = best[c].as_ref().is_none_or(|(s, p, _)| {
                    score
                        .total_cmp(s)
                        .then_with(|| names[*p].cmp(names[last]))
                        .is_gt()
                });
                if better {
                    best[c] = Some((score, last, al));
                }
            }
            // The best link of all; ties to the lower name (the first met).
            let mut pick: Option<(usize, f32)> = None;
            for (c, b) in best.iter().enumerate() {
                if let (None, Some((s, _, _))) = (placed[c], b)
                    && pick.is_none_or(|(_, ps)| s.total_cmp(&ps).is_gt())
                {
                    pick = Some((c, *s));
                }
            }
            let Some((c, _)) = pick else {
                break;
            };
            let Some((_, p, evidence)) = best[c].take() else {
                break;
            };
            let Some(parent) = placed[p] else {
                break;
            };
            let transform = parent.then_after(&evidence.transform);
            placed[c] = Some(transform);
            tree.push(Placement {
                robot: names[c].clone(),
                transform,
                parent: names[p].clone(),
                evidence,
            });
            last = c;
        }
        tree
    }

    // Step 4: the decisions that take the map from the current alignments
    // to `tree`'s.
    fn follow(&mut self, tree: &[Placement], out: &mut IngestOutcome) {
        let in_tree: BTreeSet<&RobotName> = tree.iter().map(|p| &p.robot).collect();
        let withdrawn: Vec<RobotName> = self
            .robots
            .iter()
            .filter(|(n, s)| {
                s.alignment.is_some() && Some(*n) != self.anchor.as_ref() && !in_tree.contains(n)
            })
            .map(|(n, _)| n.clone())
            .collect();
        for name in &withdrawn {
            self.withdraw(name, out);
        }
        let before: BTreeSet<RobotName> = self
            .robots
            .iter()
            .filter(|(_, s)| s.alignment.is_some())
            .map(|(n, _)| n.clone())
            .collect();
        for p in tree {
            let alignment = Alignment {
                transform: p.transform,
                ..p.evidence
            };
            let current = self.robots.get(&p.robot).and_then(|s| s.alignment);
            let first_kind = if before.contains(&p.parent) {
                AlignmentKind::Recognized
            } else {
                AlignmentKind::Joined
            };
            let via = Some(p.parent.clone());
            match current {
                None => self.decide(&p.robot, alignment, first_kind, via, out),
                Some(cur) => {
                    let moved = self.moved(&p.robot, &cur.transform, &p.transform);
                    if moved > self.config.d_merge {
                        self.withdraw(&p.robot, out);
                        self.decide(&p.robot, alignment, first_kind, via, out);
                    } else if moved > self.config.realign_distance {
                        self.decide(&p.robot, alignment, AlignmentKind::Realigned, via, out);
                    }
                }
            }
        }
    }

    // How far `to` puts any of `robot`'s nodes from where `from` does; 0
    // when the robot's reach shows it is no more than the smaller of the two
    // distances `follow` tells apart, without reading its nodes: at every
    // delta each robot down the tree can be placed a hair's breadth apart.
    fn moved(&self, robot: &RobotName, from: &Transform, to: &Transform) -> f32 {
        if from == to {
            return 0.0;
        }
        let least = self.config.realign_distance.min(self.config.d_merge);
        self.robots.get(robot).map_or(0.0, |s| {
            if from.disagreement_bound(to, s.reach) <= least {
                return 0.0;
            }
            from.disagreement(to, s.graph.nodes().values().map(|n| n.position))
        })
    }

    // A pending robot reports its best link's vote (by score).
    fn report_attempts(&mut self) {
        if self.robots.values().all(|s| s.alignment.is_some()) {
            return;
        }
        let mut best: BTreeMap<RobotName, (f32, (usize, usize, usize))> = BTreeMap::new();
        for ((a, b), link) in &self.links {
            let v = &link.verdict;
            for r in [a, b] {
                let e = best.entry(r.clone()).or_insert((f32::MIN, (0, 0, 0)));
                if v.score > e.0 {
                    *e = (v.score, v.attempt);
                }
            }
        }
        // Only the pending robots whose attempt changed are written: a
        // robot written is saved again (`robots.rs`).
        let attempts: Vec<(RobotName, (usize, usize, usize))> = self
            .robots
            .iter()
            .filter(|(_, s)| s.alignment.is_none())
            .map(|(name, s)| {
                let attempt = best.get(name).map_or((0, 0, 0), |b| b.1);
                (name, s, attempt)
            })
            .filter(|(_, s, attempt)| s.last_attempt != *attempt)
            .map(|(name, _, attempt)| (name.clone(), attempt))
            .collect();
        for (name, attempt) in attempts {
            if let Some(s) = self.robots.get_mut(&name) {
                s.last_attempt = attempt;
            }
        }
    }

    // `robot`'s pending group, itself included: the robots its accepted
    // links reach (none of them aligned, or the tree would hold them).
    pub(super) fn group_of(&self, robot: &RobotName) -> Vec<RobotName> {
        let mut seen: BTreeSet<RobotName> = BTreeSet::new();
        seen.insert(robot.clone());
        let mut queue = vec![robot.clone()];
        while let Some(r) = queue.pop() {
            for o in self.linked(&r) {
                if seen.insert(o.clone()) {
                    queue.push(o);
                }
            }
        }
        seen.into_iter().collect()
    }

    // A withdrawal, decided live: the alignment it ends is its record.
    fn withdraw(&mut self, robot: &RobotName, out: &mut IngestOutcome) {
        let Some(old) = self.robots.get(robot).and_then(|s| s.alignment) else {
            return;
        };
        self.decide(robot, old, AlignmentKind::Withdrawn, None, out);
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
        let decision = AlignmentDecision {
            robot: robot.clone(),
            robot_version,
            alignment,
            kind,
            via,
        };
        self.enact(&decision, out);
        out.decisions.push(decision);
    }

    /// Carries out one decision, live or replayed: the one definition of
    /// what each kind does to the map.
    pub(super) fn enact(&mut self, d: &AlignmentDecision, out: &mut IngestOutcome) {
        match d.kind {
            AlignmentKind::Withdrawn => {
                self.take_off(&d.robot, out);
            }
            _ => self.align(&d.robot, d.alignment, out),
        }
        if let Some(s) = self.robots.get_mut(&d.robot) {
            s.last_decision = Some(d.kind);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::merge::{AlignMode, MergeConfig};
    use crate::simulation::{Order, SimConfig, Simulation};

    /// The search cache only saves work: a team that forgets it before
    /// every delta takes the same decisions and builds the same map, while
    /// the team that keeps it looks again only at the pairs of the one
    /// robot whose evidence a delta changed.
    #[test]
    fn the_search_cache_changes_no_decision() {
        let sim = Simulation::generate(
            &crate::shipped::table(),
            &SimConfig {
                robots: 5,
                ..SimConfig::default()
            },
        );
        let mut kept = TeamMap::new(MergeConfig::default());
        let mut forgot = kept.clone();
        for (_, d) in sim.arrivals(Order::Interleaved) {
            forgot.cache = SearchCache::default();
            let fresh = forgot.apply(&d, AlignMode::Search).unwrap();
            let before = kept.cache.judged_at.clone();
            let cached = kept.apply(&d, AlignMode::Search).unwrap();
            assert_eq!(cached, fresh, "delta {} of {}", d.seq, d.robot);
            // Only the delta's own robot can have new evidence.
            let changed = kept
                .cache
                .judged_at
                .iter()
                .filter(|(r, v)| before.get(*r) != Some(v))
                .count();
            assert!(changed <= 1, "{changed} robots judged again");
        }
        let nodes = |t: &TeamMap| {
            t.map
                .nodes()
                .map(|n| {
                    let bits =
                        |f: Option<&[f32]>| f.map(|f| f.iter().map(|x| x.to_bits()).collect());
                    (
                        n.clone(),
                        bits(t.map.feature(n.id).as_deref()),
                        bits(t.map.match_feature(n.id).as_deref()),
                    )
                })
                .collect::<Vec<(_, Option<Vec<u32>>, Option<Vec<u32>>)>>()
        };
        assert_eq!(nodes(&kept), nodes(&forgot));
        let edges = |t: &TeamMap| t.map.edges().collect::<Vec<_>>();
        assert_eq!(edges(&kept), edges(&forgot));
        assert!(
            kept.robots
                .values()
                .filter(|s| s.alignment.is_some())
                .count()
                >= 4
        );
    }
}

//! Robust alignment on simulated houses: unknown heading, symmetric layouts
//! that must not align wrong, pending groups, re-alignment, and replay of all
//! of those decisions.

use cograph_core::graph::RobotName;
use cograph_core::merge::{
    AlignMode, Alignment, AlignmentDecision, AlignmentKind, MergeConfig, TeamMap, Transform,
};
use cograph_core::simulation::{Layout, Order, SimConfig, Simulation};

use crate::fixtures::{default_codec, map_nodes, table};

fn team() -> TeamMap {
    TeamMap::with_matching_codec(MergeConfig::default(), default_codec())
}

// With robot_a as the reference, as the simulator's truth is in its frame
// (orders where it is not the first to arrive).
fn team_of(sim: &Simulation) -> TeamMap {
    let config = MergeConfig {
        reference_robot: Some(sim.robots[0].robot.clone()),
        ..MergeConfig::default()
    };
    TeamMap::with_matching_codec(config, default_codec())
}

fn simulate(config: SimConfig) -> Simulation {
    Simulation::generate(&table(), &config)
}

// Streams every delta in the interleaved order; returns the decisions.
fn stream(team: &mut TeamMap, sim: &Simulation) -> Vec<Vec<AlignmentDecision>> {
    sim.arrivals(Order::Interleaved)
        .into_iter()
        .map(|(_, d)| team.apply(&d, AlignMode::Search).unwrap().decisions)
        .collect()
}

// (translation error m, yaw error degrees) of robot r, or None while pending.
fn error(team: &TeamMap, sim: &Simulation, r: usize) -> Option<(f32, f32)> {
    let got = team.robot(&sim.robots[r].robot)?.alignment()?.transform;
    let want = sim.true_alignment(r);
    let t = (0..3)
        .map(|j| (got.translation[j] - want.translation[j]).powi(2))
        .sum::<f32>()
        .sqrt();
    let yaw = cograph_core::merge::transform::wrap_angle(got.yaw - want.yaw)
        .abs()
        .to_degrees();
    Some((t, yaw))
}

#[test]
fn without_headings_robots_align_in_four_degrees_of_freedom() {
    for seed in 1..=4 {
        let sim = simulate(SimConfig {
            seed,
            heading_known: false,
            ..SimConfig::default()
        });
        assert!(
            sim.robots
                .iter()
                .all(|r| r.deltas.iter().all(|d| d.heading.is_none()))
        );
        let mut team = team();
        stream(&mut team, &sim);
        let (t, yaw) = error(&team, &sim, 1).unwrap_or_else(|| panic!("seed {seed}: pending"));
        assert!(t <= 0.1, "seed {seed}: translation error {t} m");
        assert!(yaw <= 1.0, "seed {seed}: yaw error {yaw}°");
    }
}

#[test]
fn twin_rooms_and_a_chair_row_never_align_wrong() {
    for heading_known in [true, false] {
        for seed in 1..=3 {
            let sim = simulate(SimConfig {
                seed,
                layout: Layout::Symmetric,
                heading_known,
                ..SimConfig::default()
            });
            let mut team = team();
            let b = &sim.robots[1];
            // robot_a's whole house first: the map holds both twins.
            let mut order = vec![(0, sim.final_delta(0))];
            order.extend(b.deltas.iter().map(|d| (1, d.clone())));
            for (r, d) in order {
                team.apply(&d, AlignMode::Search).unwrap();
                // Seeing only the twin room, robot_b can tell the twins apart
                // only by what robot_a missed in one of them: pending, or
                // the right twin, never the other.
                if r == 1 && d.seq == 1 {
                    if let Some((t, _)) = error(&team, &sim, 1) {
                        assert!(t < 1.0, "seed {seed}: aligned {t} m off on its twin");
                    } else {
                        // The runner-up (the other twin) keeps it from winning clearly.
                        let (matches, best, runner_up) =
                            team.robot(&b.robot).unwrap().last_attempt();
                        assert!(
                            matches > 0 && best > 0 && runner_up > 0,
                            "{best} vs {runner_up}"
                        );
                    }
                }
            }
            if let Some((t, _)) = error(&team, &sim, 1) {
                assert!(t < 1.0, "seed {seed}: wrong alignment, {t} m off");
            }
        }
    }
}

#[test]
fn a_robot_that_overlaps_only_another_pending_robot_joins_with_its_group() {
    let mut joined = 0;
    for seed in 1..=3 {
        let sim = simulate(SimConfig {
            seed,
            robots: 3,
            rooms_per_robot: 3,
            overlap_rooms: 1,
            ..SimConfig::default()
        });
        // Robot c's rooms share nothing with robot a's.
        assert!(
            sim.robots[2]
                .rooms
                .iter()
                .all(|r| !sim.robots[0].rooms.contains(r))
        );
        let mut team = team();
        let decisions = stream(&mut team, &sim);
        let (t, _) = error(&team, &sim, 2).unwrap_or_else(|| panic!("seed {seed}: c pending"));
        assert!(t <= 0.1, "seed {seed}: robot_c {t} m off");
        joined += decisions
            .iter()
            .flatten()
            .filter(|d| d.kind == AlignmentKind::Joined && d.robot == sim.robots[2].robot)
            .count();
    }
    assert!(joined > 0, "no robot_c joined through a pending group");
}

#[test]
fn a_robot_aligned_off_is_re_estimated_and_re_fused_without_duplicates() {
    let sim = simulate(SimConfig {
        seed: 5,
        ..SimConfig::default()
    });
    let b = &sim.robots[1];
    let truth = sim.true_alignment(1);
    // Robot b is tied 0.3 m off by a stored decision, before any overlap.
    let off = Transform {
        translation: [
            truth.translation[0] + 0.3,
            truth.translation[1],
            truth.translation[2],
        ],
        ..truth
    };
    let mut team = team();
    let mut realigned = Vec::new();
    for (r, d) in sim.arrivals(Order::Interleaved) {
        let mode = if r == 1 && d.seq == 1 {
            AlignMode::Replay(vec![AlignmentDecision {
                robot: b.robot.clone(),
                robot_version: 1,
                alignment: Alignment {
                    transform: off,
                    matched_pairs: 0,
                    inliers: 0,
                    runner_up: 0,
                    conflicts: 0,
                },
                kind: AlignmentKind::Recognized,
                via: None,
            }])
        } else {
            AlignMode::Search
        };
        let out = team.apply(&d, mode).unwrap();
        realigned.extend(
            out.decisions
                .into_iter()
                .filter(|d| matches!(d.kind, AlignmentKind::Realigned | AlignmentKind::Withdrawn)),
        );
    }
    // The stored alignment had no evidence behind it: it was withdrawn (or
    // moved) until the rooms they share gave the right one.
    assert!(!realigned.is_empty(), "never corrected");
    let (t, _) = error(&team, &sim, 1).unwrap();
    assert!(t <= 0.05, "still {t} m off");
    let score = sim.score(&nodes_of(&team), &[], &[]);
    assert!(
        score.duplicates * 50 <= score.observed,
        "{} duplicates of {} objects",
        score.duplicates,
        score.observed
    );
    assert_eq!(score.conflated, 0);
}

#[test]
fn replaying_joined_and_realigned_decisions_rebuilds_the_same_map() {
    let sim = simulate(SimConfig {
        seed: 2,
        robots: 3,
        heading_known: false,
        ..SimConfig::default()
    });
    let mut live = team();
    let decisions = stream(&mut live, &sim);
    assert!(decisions.iter().flatten().count() >= 3);
    let never = MergeConfig {
        n_inlier: 1000,
        n_inlier_free_yaw: 1000,
        ..MergeConfig::default()
    };
    let mut replayed = TeamMap::with_matching_codec(never, default_codec());
    for ((_, mut delta), d) in sim.arrivals(Order::Interleaved).into_iter().zip(decisions) {
        // Node order within a delta must not matter (a stored delta comes
        // back in id order, the wire groups coded and raw nodes).
        delta.nodes.reverse();
        replayed.apply(&delta, AlignMode::Replay(d)).unwrap();
    }
    // The same nodes under the same ids.
    assert_eq!(map_nodes(&live), map_nodes(&replayed));
    for r in &sim.robots {
        let a = live.robot(&r.robot).and_then(|s| s.alignment().copied());
        let b = replayed
            .robot(&r.robot)
            .and_then(|s| s.alignment().copied());
        assert_eq!(a, b, "{}", r.robot);
    }
    let name = RobotName::new("robot_c").unwrap();
    assert!(live.robot(&name).unwrap().alignment().is_some());
}

fn nodes_of(team: &TeamMap) -> Vec<cograph_core::simulation::MapNodeTruth> {
    cograph_core::simulation::MapNodeTruth::of_map(team.map())
}

#[test]
fn a_twin_with_a_room_that_fits_only_next_to_one_aligns_to_the_right_twin() {
    // Negative evidence decides: its neighbour room would land inside the
    // other twin, which robot_a mapped with different objects.
    for order in [Order::Interleaved, Order::ReferenceLate] {
        let mut right = 0;
        for seed in 1..=10 {
            let sim = simulate(SimConfig {
                seed,
                layout: Layout::Twins,
                ..SimConfig::default()
            });
            let mut team = team_of(&sim);
            for (_, d) in sim.arrivals(order) {
                team.apply(&d, AlignMode::Search).unwrap();
            }
            if let Some((t, _)) = error(&team, &sim, 1) {
                assert!(t < 0.2, "{order:?} seed {seed}: {t} m off");
                right += 1;
            }
        }
        assert!(
            right >= 8,
            "{order:?}: {right} of 10 aligned to the right twin"
        );
    }
}

#[test]
fn a_wrong_twin_taken_on_partial_evidence_is_withdrawn_and_replays_the_same() {
    // Interleaved, robot_b sees its twin room while robot_a has mapped only
    // the other twin: aligned wrong on that evidence, withdrawn as soon as
    // robot_a maps the room that contradicts it.
    let mut withdrawn = 0;
    for seed in 1..=3 {
        let sim = simulate(SimConfig {
            seed,
            layout: Layout::Symmetric,
            ..SimConfig::default()
        });
        let mut live = team();
        let arrivals = sim.arrivals(Order::Interleaved);
        let mut decisions = Vec::new();
        let mut wrong_for = 0;
        for (_, d) in &arrivals {
            let out = live.apply(d, AlignMode::Search).unwrap();
            withdrawn += out
                .decisions
                .iter()
                .filter(|x| x.kind == AlignmentKind::Withdrawn)
                .count();
            decisions.push(out.decisions);
            if error(&live, &sim, 1).is_some_and(|(t, _)| t > 1.0) {
                wrong_for += 1;
            }
        }
        assert!(wrong_for <= 2, "seed {seed}: wrong for {wrong_for} deltas");
        if let Some((t, _)) = error(&live, &sim, 1) {
            assert!(t < 1.0, "seed {seed}: ends {t} m off");
        }
        // Replay, withdrawals included, rebuilds the same map, ids included.
        let mut replayed = team();
        for ((_, d), ds) in arrivals.iter().zip(decisions) {
            replayed.apply(d, AlignMode::Replay(ds)).unwrap();
        }
        assert_eq!(map_nodes(&live), map_nodes(&replayed), "seed {seed}");
        let edges = |t: &TeamMap| t.map().edges().collect::<Vec<_>>();
        assert_eq!(edges(&live), edges(&replayed), "seed {seed}");
    }
    assert!(withdrawn > 0, "no alignment was withdrawn");
}

#[test]
fn a_withdrawn_robot_leaves_fused_nodes_to_the_others_under_the_same_ids() {
    let sim = simulate(SimConfig {
        seed: 2,
        layout: Layout::Symmetric,
        ..SimConfig::default()
    });
    let mut team = team();
    let b = &sim.robots[1].robot;
    for (_, d) in sim.arrivals(Order::Interleaved) {
        let before: Vec<_> = team
            .map()
            .nodes()
            .filter(|n| n.members.iter().any(|m| m.robot != *b))
            .map(|n| n.id)
            .collect();
        let out = team.apply(&d, AlignMode::Search).unwrap();
        if out
            .decisions
            .iter()
            .any(|x| x.kind == AlignmentKind::Withdrawn && x.robot == *b)
        {
            // Every node another robot contributed to is still there, and
            // no node holds robot_b's members while it is off the map.
            for id in before {
                assert!(team.map().node(id).is_some(), "node {id} lost its id");
            }
            let state = team.robot(b).unwrap();
            if state.alignment().is_none() {
                assert!(team.map().nodes().all(|n| !n.has_member_of(b)));
            }
            return;
        }
    }
    panic!("robot_b was never withdrawn");
}

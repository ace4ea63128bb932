//! Robust alignment on simulated houses: unknown heading, symmetric layouts
//! that must not align wrong, pending groups, re-alignment, and replay of all
//! of those decisions.

use cograph_core::graph::RobotName;
use cograph_core::merge::{
    AlignMode, Alignment, AlignmentDecision, AlignmentKind, MergeConfig, TeamMap, Transform,
};
use cograph_core::simulation::{Layout, SimConfig, Simulation};

use crate::fixtures::{default_codec, table};

fn team() -> TeamMap {
    TeamMap::with_matching_codec(MergeConfig::default(), default_codec())
}

fn simulate(config: SimConfig) -> Simulation {
    Simulation::generate(&table(), &config)
}

// Streams every delta in the simulation's order; returns the decisions.
fn stream(team: &mut TeamMap, sim: &Simulation) -> Vec<Vec<AlignmentDecision>> {
    sim.upload_order()
        .into_iter()
        .map(|(r, k)| {
            team.apply(&sim.robots[r].deltas[k], AlignMode::Search)
                .unwrap()
                .decisions
        })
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
            for (r, k) in sim.upload_order() {
                team.apply(&sim.robots[r].deltas[k], AlignMode::Search)
                    .unwrap();
                // Seeing only the twin room, robot_b cannot tell which twin.
                if r == 1 && k == 0 {
                    let state = team.robot(&b.robot).unwrap();
                    assert!(
                        state.alignment().is_none(),
                        "seed {seed}: aligned on a twin"
                    );
                    let (matches, best, runner_up) = state.last_attempt();
                    assert!(
                        matches > 0 && best > 0 && runner_up + 2 > best,
                        "{best} vs {runner_up}"
                    );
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
    for (r, k) in sim.upload_order() {
        let d = &sim.robots[r].deltas[k];
        let mode = if r == 1 && k == 0 {
            AlignMode::Replay(vec![AlignmentDecision {
                robot: b.robot.clone(),
                robot_version: 1,
                alignment: Alignment {
                    transform: off,
                    matched_pairs: 0,
                    inliers: 0,
                    runner_up: 0,
                },
                kind: AlignmentKind::Recognized,
                via: None,
            }])
        } else {
            AlignMode::Search
        };
        let out = team.apply(d, mode).unwrap();
        realigned.extend(
            out.decisions
                .into_iter()
                .filter(|d| d.kind == AlignmentKind::Realigned),
        );
    }
    assert!(!realigned.is_empty(), "never re-estimated");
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
    for ((r, k), d) in sim.upload_order().into_iter().zip(decisions) {
        // Node order within a delta must not matter (a stored delta comes
        // back in id order, the wire groups coded and raw nodes).
        let mut delta = sim.robots[r].deltas[k].clone();
        delta.nodes.reverse();
        replayed.apply(&delta, AlignMode::Replay(d)).unwrap();
    }
    // The same nodes under the same ids.
    let all = |t: &TeamMap| t.map().nodes().cloned().collect::<Vec<_>>();
    assert_eq!(all(&live), all(&replayed));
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

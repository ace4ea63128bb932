//! The merge's defining property: the alignments after all deltas are in do
//! not depend on the order the deltas arrived in. Every robot ends within
//! `realign_distance` plus `evidence_move` (at every one of its nodes) of
//! the alignment its final graphs give, and aligned exactly when those
//! align it; so any two orders, the batch one included, agree within twice
//! that.

use std::collections::BTreeMap;

use cograph_core::graph::RobotName;
use cograph_core::merge::{AlignMode, MergeConfig, TeamMap, Transform};
use cograph_core::simulation::{Layout, Order, SimConfig, Simulation};
use proptest::prelude::*;

use crate::fixtures::{default_codec, table};

fn team(sim: &Simulation) -> TeamMap {
    let config = MergeConfig {
        reference_robot: Some(sim.robots[0].robot.clone()),
        ..MergeConfig::default()
    };
    TeamMap::with_matching_codec(config, default_codec())
}

// Streams `arrivals` into a fresh team map; the final alignments, and what
// the final evidence gives.
type Alignments = BTreeMap<RobotName, Transform>;
fn ingest(
    sim: &Simulation,
    arrivals: Vec<(usize, cograph_core::graph::GraphDelta)>,
) -> (Alignments, Alignments) {
    let mut t = team(sim);
    for (_, d) in arrivals {
        t.apply(&d, AlignMode::Search).unwrap();
    }
    let live = sim
        .robots
        .iter()
        .filter_map(|r| {
            let a = t.robot(&r.robot)?.alignment()?;
            Some((r.robot.clone(), a.transform))
        })
        .collect();
    (live, t.evidence_alignments())
}

// The farthest any of robot `r`'s final nodes sits apart under `a` and `b`.
fn apart(sim: &Simulation, r: usize, a: &Transform, b: &Transform) -> f32 {
    let nodes = sim.final_delta(r).nodes;
    a.disagreement(b, nodes.iter().map(|n| n.position))
}

fn check(sim: &Simulation, what: &str, got: &Alignments, want: &Alignments, tolerance: f32) {
    let names = |m: &Alignments| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(names(got), names(want), "{what}: aligned robots differ");
    for (r, robot) in sim.robots.iter().enumerate() {
        if let (Some(a), Some(b)) = (got.get(&robot.robot), want.get(&robot.robot)) {
            let d = apart(sim, r, a, b);
            assert!(d <= tolerance, "{what}: {} {d} m apart", robot.robot);
        }
    }
}

fn scene(seed: u64, layout: Layout, heading_known: bool, robots: usize) -> Simulation {
    Simulation::generate(
        &table(),
        &SimConfig {
            seed,
            layout,
            heading_known,
            robots,
            ..SimConfig::default()
        },
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Generated scenes, every named order and a random node-by-node
    /// interleaving: each ends where its evidence says, and with the batch.
    #[test]
    fn final_alignments_do_not_depend_on_arrival_order(
        seed in 1u64..10_000,
        layout in prop_oneof![
            Just(Layout::House), Just(Layout::Symmetric), Just(Layout::Twins), Just(Layout::Grid)
        ],
        heading_known in any::<bool>(),
        robots in 2usize..=3,
        interleaving in any::<u64>(),
    ) {
        let sim = scene(seed, layout, heading_known, robots);
        let config = MergeConfig::default();
        let slack = config.realign_distance + config.evidence_move + 1e-3;
        let (batch, batch_evidence) = ingest(&sim, sim.arrivals(Order::Batch));
        check(&sim, "batch", &batch, &batch_evidence, slack);
        let mut runs: Vec<(String, Vec<_>)> = Order::ALL[1..]
            .iter()
            .map(|o| (o.as_str().to_owned(), sim.arrivals(*o)))
            .collect();
        runs.push((format!("streaming({interleaving})"), sim.streaming(interleaving)));
        for (name, arrivals) in runs {
            let (live, evidence) = ingest(&sim, arrivals);
            // The same final graphs give the same evidence, whatever the order.
            check(&sim, &format!("{name} evidence"), &evidence, &batch_evidence, 1e-4);
            check(&sim, &name, &live, &evidence, slack);
            check(&sim, &format!("{name} vs batch"), &live, &batch, 2.0 * slack);
        }
    }
}

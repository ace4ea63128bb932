//! Merge cost of one 50-node delta against global maps of 1k, 10k and 100k
//! nodes: from an aligned robot (fusion, edges, and re-verification: its
//! new nodes search the anchor's graph, the vote, negative evidence, the
//! spanning tree), from a pending one (the same search and vote; heading
//! known and unknown), and from a robot withdrawn and aligned again on
//! alternate deltas (its overlap with the map gone, then back).
//!
//! `cargo bench -p cograph-core --bench merge`

use std::cell::Cell;
use std::time::{Duration, Instant};

use cograph_core::graph::{Feature, GraphDelta, Node, NodeId, RobotName};
use cograph_core::merge::{AlignMode, MergeConfig, TeamMap};
use cograph_core::shipped;
use cograph_core::table::{Domain, EmbeddingTable, RowKind};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DELTA: usize = 50;

// What the second robot's deltas hold.
#[derive(Clone, Copy, PartialEq)]
enum Deltas {
    // Copies of the anchor's 50 nodes around a point: it stays aligned,
    // re-verified.
    Overlapping,
    // Nodes at random: it stays pending.
    Random,
    // Alternately random and overlapping: withdrawn, then aligned again.
    Alternating,
}

// One measured situation of the second robot.
struct Case {
    name: &'static str,
    deltas: Deltas,
    heading: Option<f32>,
    probe_labels: usize,
}

impl Case {
    fn new(name: &'static str, deltas: Deltas, heading: Option<f32>, probe_labels: usize) -> Self {
        Self {
            name,
            deltas,
            heading,
            probe_labels,
        }
    }

    // The nodes of delta `s` (ids from `first`).
    fn nodes(&self, b: &Bench, rng: &mut ChaCha8Rng, first: NodeId, s: u64) -> Vec<Node> {
        let overlap = match self.deltas {
            Deltas::Overlapping => true,
            Deltas::Random => false,
            Deltas::Alternating => s % 2 == 1,
        };
        if overlap {
            // What a robot sees around a point: the anchor's 50 nodes nearest it.
            let c = [rng.random_range(0.0..b.side), rng.random_range(0.0..b.side)];
            let mut near: Vec<&Node> = b.anchor.iter().collect();
            let d = |n: &Node| (n.position[0] - c[0]).hypot(n.position[1] - c[1]);
            near.sort_by(|x, y| d(x).total_cmp(&d(y)));
            near.truncate(DELTA);
            near.into_iter()
                .enumerate()
                .map(|(i, n)| Node {
                    id: first + i as NodeId,
                    ..n.clone()
                })
                .collect()
        } else {
            nodes(&b.table, &b.rows, rng, first, DELTA, b.side)
        }
    }
}

// The anchor's nodes and what random nodes are drawn from.
struct Bench {
    table: EmbeddingTable,
    rows: Vec<usize>,
    anchor: Vec<Node>,
    side: f32,
}

// Description rows of indoor classes: the features nodes carry.
fn view_rows(t: &EmbeddingTable) -> Vec<usize> {
    (0..t.rows.len())
        .filter(|&i| {
            t.rows[i].kind == RowKind::Description
                && t.classes[t.rows[i].class].domain == Domain::Indoor
        })
        .collect()
}

// `n` nodes with ids from `first`, spread over a square of side `side` m.
fn nodes(
    t: &EmbeddingTable,
    rows: &[usize],
    rng: &mut ChaCha8Rng,
    first: NodeId,
    n: usize,
    side: f32,
) -> Vec<Node> {
    (0..n)
        .map(|i| {
            let row = rows[rng.random_range(0..rows.len())];
            Node {
                id: first + i as NodeId,
                position: [
                    rng.random_range(0.0..side),
                    rng.random_range(0.0..side),
                    rng.random_range(0.2..1.5),
                ],
                size: [0.5; 3],
                label: t.classes[t.rows[row].class].name.clone(),
                feature: Feature::Dense(t.embedding(row).to_vec()),
            }
        })
        .collect()
}

// A team map whose anchor robot holds `n` nodes (the global map), and a
// second robot with one delta behind it, aligned when the case overlaps.
fn team(t: &EmbeddingTable, rows: &[usize], n: usize, case: &Case) -> (TeamMap, Bench) {
    let codec = shipped::codec(shipped::DEFAULT_CODEC).unwrap().unwrap();
    let config = MergeConfig {
        probe_labels: case.probe_labels,
        ..MergeConfig::default()
    };
    let mut team = TeamMap::with_matching_codec(config, codec);
    let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
    // Density of a house: about one object per 2 m², over as many houses as it takes.
    let side = (2.0 * n as f32).sqrt();
    let anchor = RobotName::new("anchor").unwrap();
    let mut d = GraphDelta::new(anchor, 1);
    d.heading = case.heading;
    d.nodes = nodes(t, rows, &mut rng, 1, n, side);
    team.apply(&d, AlignMode::Search).unwrap();
    let b = Bench {
        table: t.clone(),
        rows: rows.to_vec(),
        anchor: d.nodes,
        side,
    };
    let second = RobotName::new("second").unwrap();
    let mut d = GraphDelta::new(second, 1);
    d.heading = case.heading;
    d.nodes = case.nodes(&b, &mut rng, 1, 1);
    team.apply(&d, AlignMode::Search).unwrap();
    (team, b)
}

fn bench(c: &mut Criterion) {
    let t = shipped::table();
    let rows = view_rows(&t);
    let mut g = c.benchmark_group("merge/50-node delta");
    g.sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4))
        .throughput(Throughput::Elements(DELTA as u64));
    let probe = MergeConfig::default().probe_labels;
    let cases = [
        Case::new("aligned robot", Deltas::Overlapping, Some(0.0), probe),
        Case::new(
            "withdrawn and re-aligned robot",
            Deltas::Alternating,
            Some(0.0),
            probe,
        ),
        Case::new(
            "pending robot, heading known",
            Deltas::Random,
            Some(0.0),
            probe,
        ),
        Case::new(
            "pending robot, heading unknown",
            Deltas::Random,
            None,
            probe,
        ),
        // Every label bucket searched: the exhaustive product, for comparison.
        Case::new(
            "pending robot, heading known, all buckets",
            Deltas::Random,
            Some(0.0),
            0,
        ),
    ];
    for n in [1_000usize, 10_000, 100_000] {
        for case in &cases {
            let (name, heading) = (case.name, case.heading);
            let (mut team, setup) = team(&t, &rows, n, case);
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let seq = Cell::new(1u64);
            g.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter_custom(|iters| {
                    let mut spent = Duration::ZERO;
                    for _ in 0..iters {
                        // Each delta replaces the previous 50 nodes, so the
                        // map keeps its size however long criterion runs.
                        let s = seq.get() + 1;
                        seq.set(s);
                        let second = RobotName::new("second").unwrap();
                        let mut d = GraphDelta::new(second, s);
                        d.heading = heading;
                        let first = ((s - 1) as NodeId) * DELTA as NodeId + 1;
                        d.removed_nodes = (first - DELTA as NodeId..first).collect();
                        d.nodes = case.nodes(&setup, &mut rng, first, s);
                        let started = Instant::now();
                        team.apply(&d, AlignMode::Search).unwrap();
                        spent += started.elapsed();
                    }
                    spent
                })
            });
            let second = team.robot(&RobotName::new("second").unwrap()).unwrap();
            let pending = second.alignment().is_none();
            let attempt = second.last_attempt();
            match case.deltas {
                // At 100k the map has ~650 look-alikes per class whose codes
                // decode alike: features cannot find the overlap (README).
                Deltas::Overlapping if pending => {
                    println!("{name} at {n}: withdrawn, last attempt {attempt:?}")
                }
                Deltas::Overlapping => {}
                Deltas::Random => assert!(pending, "{name} at {n}: random nodes aligned"),
                Deltas::Alternating => {}
            }
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

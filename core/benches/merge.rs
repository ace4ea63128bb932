//! Merge cost of one 50-node delta against global maps of 1k, 10k and 100k
//! nodes: from an aligned robot (fusion, edges, re-estimation) and from a
//! pending one (place recognition: its new nodes against the whole map in a
//! blocked matrix product, then the vote; heading known and unknown).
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

// One measured situation of the second robot.
struct Case {
    name: &'static str,
    aligned: bool,
    heading: Option<f32>,
    probe_labels: usize,
}

impl Case {
    fn new(name: &'static str, aligned: bool, heading: Option<f32>, probe_labels: usize) -> Self {
        Self {
            name,
            aligned,
            heading,
            probe_labels,
        }
    }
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
// second robot aligned or left pending with one delta behind it.
fn team(t: &EmbeddingTable, rows: &[usize], n: usize, case: &Case) -> TeamMap {
    let (second_aligned, heading) = (case.aligned, case.heading);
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
    d.heading = heading;
    d.nodes = nodes(t, rows, &mut rng, 1, n, side);
    team.apply(&d, AlignMode::Search).unwrap();
    let second = RobotName::new("second").unwrap();
    let mut d = GraphDelta::new(second.clone(), 1);
    d.heading = heading;
    d.nodes = nodes(t, rows, &mut rng, 1, DELTA, side);
    let mode = if second_aligned {
        AlignMode::Replay(vec![cograph_core::merge::AlignmentDecision {
            robot: second,
            robot_version: 1,
            alignment: cograph_core::merge::Alignment {
                transform: cograph_core::merge::Transform::IDENTITY,
                matched_pairs: 0,
                inliers: 0,
                runner_up: 0,
            },
            kind: cograph_core::merge::AlignmentKind::Recognized,
            via: None,
        }])
    } else {
        AlignMode::Search
    };
    team.apply(&d, mode).unwrap();
    team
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
        Case::new("aligned robot", true, Some(0.0), probe),
        Case::new("pending robot, heading known", false, Some(0.0), probe),
        Case::new("pending robot, heading unknown", false, None, probe),
        // Every label bucket searched: the exhaustive product, for comparison.
        Case::new(
            "pending robot, heading known, all buckets",
            false,
            Some(0.0),
            0,
        ),
    ];
    for n in [1_000usize, 10_000, 100_000] {
        for case in &cases {
            let (name, aligned, heading) = (case.name, case.aligned, case.heading);
            let mut team = team(&t, &rows, n, case);
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let side = (2.0 * n as f32).sqrt();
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
                        d.nodes = nodes(&t, &rows, &mut rng, first, DELTA, side);
                        let started = Instant::now();
                        team.apply(&d, AlignMode::Search).unwrap();
                        spent += started.elapsed();
                    }
                    spent
                })
            });
            let pending = team
                .robot(&RobotName::new("second").unwrap())
                .is_some_and(|r| r.alignment().is_none());
            assert_eq!(pending, !aligned, "{name} at {n}: random nodes aligned");
        }
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

//! The robot side end to end, without a network: rendered runs written in
//! the input format, read back, built into a graph through the same delta
//! stream the agent uses, and scored against the truth.

use cograph_core::graph::{CoGraph, GraphDelta, RobotName};
use cograph_core::shipped;
use cograph_robot::builder::{BuilderConfig, StreamOptions, stream_deltas};
use cograph_robot::eval::BuildScore;
use cograph_robot::eval::score_graph;
use cograph_robot::frames::FrameSet;
use cograph_robot::render::{NoiseModel, RenderConfig, RenderTruth, render};

fn options(robot: &str, every: usize, builder: BuilderConfig) -> StreamOptions {
    StreamOptions {
        robot: RobotName::new(robot).unwrap(),
        heading: None,
        every,
        dim: shipped::table().dim,
        labels: shipped::vocabulary().names().to_vec(),
        builder,
    }
}

// Renders robot 0's run of house `seed` at 320×240 under `noise`, streams
// it through `builder` a delta every 16 frames, and returns the truth, the
// graph the deltas built, and every delta.
fn build(
    seed: u64,
    noise: NoiseModel,
    builder: BuilderConfig,
) -> (RenderConfig, RenderTruth, CoGraph, Vec<GraphDelta>) {
    let table = shipped::table();
    let dir = tempfile::tempdir().unwrap();
    let config = RenderConfig {
        seed,
        width: 320,
        height: 240,
        noise,
        ..RenderConfig::default()
    };
    let truth = render(&table, &config, dir.path(), |_, _| {}).unwrap();
    let set = FrameSet::open(dir.path()).unwrap();
    assert_eq!(set.len(), truth.frames);
    let mut graph = CoGraph::new(RobotName::new("r").unwrap());
    let mut deltas = Vec::new();
    let stats = stream_deltas(
        &set,
        &options("r", 16, builder),
        |d: GraphDelta| {
            let applied = graph.apply(&d);
            deltas.push(d);
            applied
        },
        |_| {},
    )
    .unwrap();
    assert_eq!(stats.deltas, deltas.len());
    assert!(deltas.len() > 3, "a delta every 16 frames");
    (config, truth, graph, deltas)
}

// The build targets: found ≥ 95%, median centre error ≤ 5 cm, duplicates
// and spurious nodes ≤ 3% (and one node of slack each on a run this small),
// right labels ≥ 95%, no edge through a wall, edge recall ≥ 90%.
fn assert_targets(seed: u64, s: &BuildScore) {
    assert!(s.eligible >= 15, "seed {seed}: {s:?}");
    assert!(
        s.found * 100 >= s.eligible * 95,
        "seed {seed}: found {}/{}",
        s.found,
        s.eligible
    );
    let median = s.median_centre_error().unwrap();
    assert!(median <= 0.05, "seed {seed}: median centre error {median}");
    assert_eq!(s.edges_through_walls, 0, "seed {seed}");
    assert!(
        s.duplicates * 100 <= s.found * 3 + 100,
        "seed {seed}: {} duplicates",
        s.duplicates
    );
    assert!(
        s.spurious * 100 <= s.nodes * 3 + 100,
        "seed {seed}: {} spurious of {} nodes",
        s.spurious,
        s.nodes
    );
    assert!(
        s.labelled_right * 100 >= s.members() * 95,
        "seed {seed}: {} of {} nodes labelled right",
        s.labelled_right,
        s.members()
    );
    assert!(
        s.adjacent_joined * 10 >= s.adjacent_pairs * 9,
        "seed {seed}: edge recall"
    );
}

#[test]
fn rendered_runs_build_into_graphs_that_find_their_objects() {
    for seed in [3, 4] {
        let (config, truth, graph, _) = build(seed, NoiseModel::clean(), BuilderConfig::default());
        let s = score_graph(&truth, &graph, BuilderConfig::default().edge_distance);
        assert_targets(seed, &s);
        // The explored cells it sent lie in the rooms it walked through, or
        // just past a door of one (at most 3 m into the next room): none
        // behind a wall. And they cover the rooms it walked through.
        let sim = config.sim();
        let [w, h] = sim.room_size;
        let cells = graph.explored();
        for &[i, j] in cells {
            let c = truth.frame.apply([i as f32 + 0.5, j as f32 + 0.5, 0.0]);
            let seen = truth.rooms.iter().any(|&r| {
                let x0 = r as f32 * w;
                (x0 - 3.0..=x0 + w + 3.0).contains(&c[0]) && (-0.5..=h + 0.5).contains(&c[1])
            });
            assert!(
                seen,
                "seed {seed}: cell [{i}, {j}] at {c:?}: behind a wall (rooms {:?}, {w}x{h})",
                truth.rooms
            );
        }
        let area = truth.rooms.len() as f32 * w * h;
        assert!(
            cells.len() as f32 >= 0.5 * area,
            "seed {seed}: {} cells for {area} m² of rooms",
            cells.len()
        );
    }
}

/// Under the noisy segmenter (bleeding masks, misses, flipped labels, split
/// and fused instances, false detections, depth holes and range noise,
/// drift) the builder still meets the targets; the builder of before, which
/// trusted every mask and label, does not.
#[test]
fn noisy_runs_still_meet_the_targets() {
    for seed in [3, 4] {
        let (_, truth, graph, deltas) = build(seed, NoiseModel::noisy(), BuilderConfig::default());
        let s = score_graph(&truth, &graph, BuilderConfig::default().edge_distance);
        assert_targets(seed, &s);
        let (_, truth, graph, _) = build(seed, NoiseModel::noisy(), BuilderConfig::label_only());
        let before = score_graph(&truth, &graph, BuilderConfig::default().edge_distance);
        assert!(
            before.spurious * 10 > before.nodes && before.duplicates > before.found,
            "seed {seed}: the damage is real: {before:?}"
        );
        // Removals reach the service only for nodes it was sent.
        let mut sent = std::collections::BTreeSet::new();
        for d in &deltas {
            for id in &d.removed_nodes {
                assert!(sent.contains(id), "seed {seed}: node {id} removed unsent");
            }
            sent.extend(d.nodes.iter().map(|n| n.id));
        }
    }
}

#[test]
fn a_damaged_frame_folder_is_a_clear_error() {
    let table = shipped::table();
    let dir = tempfile::tempdir().unwrap();
    let config = RenderConfig {
        width: 64,
        height: 48,
        rooms_per_robot: 2,
        views_per_turn: 4,
        ..RenderConfig::default()
    };
    render(&table, &config, dir.path(), |_, _| {}).unwrap();
    let set = FrameSet::open(dir.path()).unwrap();
    // Features of the wrong width for their file.
    let err = set.frame(0, table.dim + 1).unwrap_err().to_string();
    assert!(err.contains("features"), "{err}");
    std::fs::write(dir.path().join("frames/000001.fo.png"), b"junk").unwrap();
    let err = set.frame(1, table.dim).unwrap_err().to_string();
    assert!(err.contains("FO image"), "{err}");
    std::fs::write(dir.path().join("camera.json"), r#"{"fx": -1}"#).unwrap();
    let err = FrameSet::open(dir.path()).unwrap_err().to_string();
    assert!(err.contains("camera.json"), "{err}");
}

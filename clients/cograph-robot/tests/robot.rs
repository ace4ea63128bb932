//! The robot side end to end, without a network: rendered runs written in
//! the input format, read back, built into a graph through the same delta
//! stream the agent uses, and scored against the truth.

use cograph_core::graph::{CoGraph, GraphDelta, RobotName};
use cograph_core::shipped;
use cograph_robot::builder::{BuilderConfig, StreamOptions, stream_deltas};
use cograph_robot::eval::score_graph;
use cograph_robot::frames::FrameSet;
use cograph_robot::render::{RenderConfig, render};

fn options(robot: &str, every: usize) -> StreamOptions {
    StreamOptions {
        robot: RobotName::new(robot).unwrap(),
        heading: None,
        every,
        dim: shipped::table().dim,
        labels: shipped::vocabulary().names().to_vec(),
        builder: BuilderConfig::default(),
    }
}

#[test]
fn rendered_runs_build_into_graphs_that_find_their_objects() {
    let table = shipped::table();
    for seed in [3, 4] {
        let dir = tempfile::tempdir().unwrap();
        let config = RenderConfig {
            seed,
            width: 320,
            height: 240,
            ..RenderConfig::default()
        };
        let truth = render(&table, &config, dir.path(), |_, _| {}).unwrap();
        let set = FrameSet::open(dir.path()).unwrap();
        assert_eq!(set.len(), truth.frames);
        let mut graph = CoGraph::new(RobotName::new("r").unwrap());
        let mut deltas = 0;
        let stats = stream_deltas(
            &set,
            &options("r", 16),
            |d: GraphDelta| {
                deltas += 1;
                graph.apply(&d)
            },
            |_| {},
        )
        .unwrap();
        assert_eq!(stats.deltas, deltas);
        assert!(deltas > 3, "a delta every 16 frames");
        let s = score_graph(&truth, &graph, BuilderConfig::default().edge_distance);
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
            s.adjacent_joined * 10 >= s.adjacent_pairs * 9,
            "seed {seed}: edge recall"
        );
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

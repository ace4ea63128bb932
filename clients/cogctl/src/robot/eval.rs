//! `cogctl build eval`: rendered runs (robot 0's route through each house)
//! written in the input format, read back and built, and scored against the
//! truth: objects found, centre error, duplicates, edges through walls, edge
//! recall, and time per frame.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use cograph_core::graph::GraphDelta;
use cograph_core::shipped;
use cograph_robot::builder::{BuilderConfig, stream_deltas};
use cograph_robot::eval::{BuildScore, score_graph};
use cograph_robot::frames::FrameSet;
use cograph_robot::render::render;
use serde::Serialize;

use super::{RunArgs, StreamArgs, bar};

/// Options of `cogctl build eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Houses to run: seeds FIRST..FIRST+N.
    #[arg(long, default_value_t = 10)]
    seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    first_seed: u64,
    #[command(flatten)]
    run: RunArgs,
    /// Write every run's scores and the summary as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Serialize)]
struct RunScore {
    seed: u64,
    frames: usize,
    score: BuildScore,
    median_centre_error_m: Option<f32>,
    ms_per_frame_building: f64,
    ms_per_frame_reading: f64,
}

#[derive(Serialize)]
struct Summary {
    runs: usize,
    eligible: usize,
    found_fraction: f64,
    median_centre_error_m: Option<f32>,
    duplicates_fraction: f64,
    edges: usize,
    edges_through_walls: usize,
    edge_recall: f64,
    ms_per_frame_building: f64,
    ms_per_frame_reading: f64,
}

/// Runs `cogctl build eval`.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    let table = shipped::table();
    let progress = bar(a.seeds as usize, "runs")?;
    let mut runs = Vec::new();
    for seed in a.first_seed..a.first_seed + a.seeds {
        let dir = tempfile::tempdir().context("a temporary folder for the frames")?;
        let config = a.run.config(seed)?;
        let truth = render(&table, &config, dir.path(), |_, _| {})
            .with_context(|| format!("rendering seed {seed}"))?;
        let set = FrameSet::open(dir.path()).context("reading the rendered frames")?;
        let stream = StreamArgs {
            robot: "robot_a".into(),
            every: Some(10),
            heading: None,
        };
        let options = stream.options(&set)?;
        // Through the same path as `cogctl build` and `cogctl agent`; the
        // last delta's graph is the one scored, rebuilt from every delta.
        let mut graph = cograph_core::graph::CoGraph::new(options.robot.clone());
        let stats = stream_deltas(&set, &options, |d: GraphDelta| graph.apply(&d), |_| {})
            .with_context(|| format!("building seed {seed}"))?;
        let s = score_graph(&truth, &graph, BuilderConfig::default().edge_distance);
        let f = stats.frames.max(1) as f64;
        runs.push(RunScore {
            seed,
            frames: stats.frames,
            median_centre_error_m: s.median_centre_error(),
            score: s,
            ms_per_frame_building: stats.building.as_secs_f64() * 1e3 / f,
            ms_per_frame_reading: stats.reading.as_secs_f64() * 1e3 / f,
        });
        progress.inc(1);
    }
    progress.finish_and_clear();
    println!(
        "| seed | frames | found | median centre error | duplicates | edges | through walls | edge recall | ms/frame build / read |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in &runs {
        let s = &r.score;
        println!(
            "| {} | {} | {}/{} | {} | {} | {} | {} | {}/{} | {:.2} / {:.2} |",
            r.seed,
            r.frames,
            s.found,
            s.eligible,
            r.median_centre_error_m
                .map_or("–".into(), |e| format!("{:.3} m", e)),
            s.duplicates,
            s.edges,
            s.edges_through_walls,
            s.adjacent_joined,
            s.adjacent_pairs,
            r.ms_per_frame_building,
            r.ms_per_frame_reading
        );
    }
    let sum = |f: fn(&BuildScore) -> usize| runs.iter().map(|r| f(&r.score)).sum::<usize>();
    let mut errors: Vec<f32> = runs
        .iter()
        .flat_map(|r| r.score.centre_errors.clone())
        .collect();
    errors.sort_by(f32::total_cmp);
    let frames: usize = runs.iter().map(|r| r.frames).sum();
    let weighted = |f: fn(&RunScore) -> f64| {
        runs.iter().map(|r| f(r) * r.frames as f64).sum::<f64>() / frames.max(1) as f64
    };
    let summary = Summary {
        runs: runs.len(),
        eligible: sum(|s| s.eligible),
        found_fraction: sum(|s| s.found) as f64 / sum(|s| s.eligible).max(1) as f64,
        median_centre_error_m: errors.get(errors.len() / 2).copied(),
        duplicates_fraction: sum(|s| s.duplicates) as f64 / sum(|s| s.found).max(1) as f64,
        edges: sum(|s| s.edges),
        edges_through_walls: sum(|s| s.edges_through_walls),
        edge_recall: sum(|s| s.adjacent_joined) as f64 / sum(|s| s.adjacent_pairs).max(1) as f64,
        ms_per_frame_building: weighted(|r| r.ms_per_frame_building),
        ms_per_frame_reading: weighted(|r| r.ms_per_frame_reading),
    };
    println!(
        "\n{} runs at {}×{}: objects found {:.3} ({} objects seen in ≥ 5 frames), median centre error {}, duplicates {:.3}, {} of {} edges through a wall, edge recall {:.3}, {:.2} ms per frame building (+ {:.2} ms reading the files)",
        summary.runs,
        a.run.width,
        a.run.height,
        summary.found_fraction,
        summary.eligible,
        summary
            .median_centre_error_m
            .map_or("–".into(), |e| format!("{e:.3} m")),
        summary.duplicates_fraction,
        summary.edges_through_walls,
        summary.edges,
        summary.edge_recall,
        summary.ms_per_frame_building,
        summary.ms_per_frame_reading
    );
    if let Some(path) = &a.json {
        let doc = serde_json::json!({ "summary": summary, "runs": runs });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

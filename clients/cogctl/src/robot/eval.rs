//! `cogctl build eval`: rendered runs (robot 0's route through each house)
//! written in the input format, read back and built, and scored against the
//! truth: objects found, centre error, duplicates, spurious nodes, label
//! accuracy, edges through walls, edge recall, and time per frame. Runs the
//! clean and the noisy error model, and with `--ablation` the noisy one
//! again with each step of the builder turned off.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use cograph_core::graph::{CoGraph, GraphDelta};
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
    /// Error models to run: clean, noisy, or both.
    #[arg(long, default_value = "both", value_parser = ["clean", "noisy", "both"])]
    segmentation: String,
    /// Also build every run with each step of the builder turned off.
    #[arg(long)]
    ablation: bool,
    #[command(flatten)]
    run: RunArgs,
    /// Write every run's scores and the summaries as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(Serialize)]
struct RunScore {
    setting: String,
    builder: &'static str,
    seed: u64,
    frames: usize,
    score: BuildScore,
    median_centre_error_m: Option<f32>,
    ms_per_frame_building: f64,
    ms_per_frame_reading: f64,
}

#[derive(Serialize)]
struct Summary {
    setting: String,
    builder: &'static str,
    runs: usize,
    eligible: usize,
    found_fraction: f64,
    median_centre_error_m: Option<f32>,
    duplicates_fraction: f64,
    spurious_fraction: f64,
    label_accuracy: f64,
    edges: usize,
    edges_through_walls: usize,
    edge_recall: f64,
    ms_per_frame_building: f64,
    ms_per_frame_reading: f64,
}

/// The builder, and the ablation's builders: each with one step turned off.
fn builders(ablation: bool) -> Vec<(&'static str, BuilderConfig)> {
    let full = BuilderConfig::default();
    let mut out = vec![("full", full.clone())];
    if ablation {
        out.extend([
            (
                "no depth-edge rejection",
                BuilderConfig {
                    depth_edge: 0.0,
                    ..full.clone()
                },
            ),
            (
                "no clusters",
                BuilderConfig {
                    cluster: false,
                    ..full.clone()
                },
            ),
            (
                "no carving",
                BuilderConfig {
                    carve: false,
                    ..full.clone()
                },
            ),
            (
                "one view per voxel",
                BuilderConfig {
                    voxel_views: 1,
                    ..full.clone()
                },
            ),
            (
                "labels must match",
                BuilderConfig {
                    associate_by_feature: false,
                    merge_parts: false,
                    ..full.clone()
                },
            ),
            (
                "no part merging",
                BuilderConfig {
                    merge_parts: false,
                    ..full.clone()
                },
            ),
            (
                "nodes at first sight",
                BuilderConfig {
                    min_frames: 1,
                    ..full.clone()
                },
            ),
            (
                "never removed",
                BuilderConfig {
                    contradiction_min: 0,
                    ..full.clone()
                },
            ),
            ("before (label only)", BuilderConfig::label_only()),
        ]);
    }
    out
}

/// Runs `cogctl build eval`.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    let table = shipped::table();
    let settings: Vec<&str> = match a.segmentation.as_str() {
        "both" => vec!["clean", "noisy"],
        one => vec![one],
    };
    let plan: Vec<(&str, Vec<(&'static str, BuilderConfig)>)> = settings
        .iter()
        .map(|&s| (s, builders(a.ablation)))
        .collect();
    let total: usize = plan.iter().map(|(_, b)| b.len()).sum::<usize>() * a.seeds as usize;
    let progress = bar(total, "builds")?;
    let mut runs = Vec::new();
    for (setting, variants) in &plan {
        for seed in a.first_seed..a.first_seed + a.seeds {
            progress.set_message(format!("{setting}, seed {seed}"));
            let dir = tempfile::tempdir().context("a temporary folder for the frames")?;
            let config = a.run.config(seed, setting)?;
            let truth = render(&table, &config, dir.path(), |_, _| {})
                .with_context(|| format!("rendering seed {seed}"))?;
            let set = FrameSet::open(dir.path()).context("reading the rendered frames")?;
            for (name, builder) in variants {
                let stream = StreamArgs {
                    robot: "robot_a".into(),
                    every: Some(10),
                    heading: None,
                };
                let mut options = stream.options(set.len())?;
                options.builder = builder.clone();
                // Through the same path as `cogctl build` and `cogctl agent`;
                // the last delta's graph is the one scored, rebuilt from
                // every delta.
                let mut graph = CoGraph::new(options.robot.clone());
                let stats = stream_deltas(&set, &options, |d: GraphDelta| graph.apply(&d), |_| {})
                    .with_context(|| format!("building seed {seed}"))?;
                let s = score_graph(&truth, &graph, builder.edge_distance);
                let f = stats.frames.max(1) as f64;
                runs.push(RunScore {
                    setting: setting.to_string(),
                    builder: name,
                    seed,
                    frames: stats.frames,
                    median_centre_error_m: s.median_centre_error(),
                    score: s,
                    ms_per_frame_building: stats.building.as_secs_f64() * 1e3 / f,
                    ms_per_frame_reading: stats.reading.as_secs_f64() * 1e3 / f,
                });
                progress.inc(1);
            }
        }
    }
    progress.finish_and_clear();
    let mut summaries = Vec::new();
    for (setting, variants) in &plan {
        let full: Vec<&RunScore> = runs
            .iter()
            .filter(|r| r.setting == *setting && r.builder == "full")
            .collect();
        println!("{setting}, at {}×{}:\n", a.run.width, a.run.height);
        print_runs(&full);
        for (name, _) in variants {
            let mine: Vec<&RunScore> = runs
                .iter()
                .filter(|r| r.setting == *setting && r.builder == *name)
                .collect();
            summaries.push(summarise(setting, name, &mine));
        }
    }
    print_summaries(&summaries);
    if let Some(path) = &a.json {
        let doc = serde_json::json!({ "summaries": summaries, "runs": runs });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn print_runs(runs: &[&RunScore]) {
    println!(
        "| seed | frames | found | median centre error | duplicates | spurious | right label | edges | through walls | edge recall | ms/frame build / read |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for r in runs {
        let s = &r.score;
        println!(
            "| {} | {} | {}/{} | {} | {} | {}/{} | {}/{} | {} | {} | {}/{} | {:.2} / {:.2} |",
            r.seed,
            r.frames,
            s.found,
            s.eligible,
            r.median_centre_error_m
                .map_or("–".into(), |e| format!("{e:.3} m")),
            s.duplicates,
            s.spurious,
            s.nodes,
            s.labelled_right,
            s.members(),
            s.edges,
            s.edges_through_walls,
            s.adjacent_joined,
            s.adjacent_pairs,
            r.ms_per_frame_building,
            r.ms_per_frame_reading
        );
    }
    println!();
}

fn summarise(setting: &str, builder: &'static str, runs: &[&RunScore]) -> Summary {
    let sum = |f: fn(&BuildScore) -> usize| runs.iter().map(|r| f(&r.score)).sum::<usize>();
    let ratio = |a: usize, b: usize| a as f64 / b.max(1) as f64;
    let mut errors: Vec<f32> = runs
        .iter()
        .flat_map(|r| r.score.centre_errors.clone())
        .collect();
    errors.sort_by(f32::total_cmp);
    let frames: usize = runs.iter().map(|r| r.frames).sum();
    let weighted = |f: fn(&RunScore) -> f64| {
        runs.iter().map(|r| f(r) * r.frames as f64).sum::<f64>() / frames.max(1) as f64
    };
    Summary {
        setting: setting.to_string(),
        builder,
        runs: runs.len(),
        eligible: sum(|s| s.eligible),
        found_fraction: ratio(sum(|s| s.found), sum(|s| s.eligible)),
        median_centre_error_m: errors.get(errors.len() / 2).copied(),
        duplicates_fraction: ratio(sum(|s| s.duplicates), sum(|s| s.found)),
        spurious_fraction: ratio(sum(|s| s.spurious), sum(|s| s.nodes)),
        label_accuracy: ratio(sum(|s| s.labelled_right), sum(BuildScore::members)),
        edges: sum(|s| s.edges),
        edges_through_walls: sum(|s| s.edges_through_walls),
        edge_recall: ratio(sum(|s| s.adjacent_joined), sum(|s| s.adjacent_pairs)),
        ms_per_frame_building: weighted(|r| r.ms_per_frame_building),
        ms_per_frame_reading: weighted(|r| r.ms_per_frame_reading),
    }
}

fn print_summaries(summaries: &[Summary]) {
    println!(
        "| setting | builder | found | median centre error | duplicates | spurious | label accuracy | edges through walls | edge recall | ms/frame build / read |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for s in summaries {
        println!(
            "| {} | {} | {:.3} of {} | {} | {:.1}% | {:.1}% | {:.3} | {} of {} | {:.3} | {:.2} / {:.2} |",
            s.setting,
            s.builder,
            s.found_fraction,
            s.eligible,
            s.median_centre_error_m
                .map_or("–".into(), |e| format!("{e:.3} m")),
            s.duplicates_fraction * 100.0,
            s.spurious_fraction * 100.0,
            s.label_accuracy,
            s.edges_through_walls,
            s.edges,
            s.edge_recall,
            s.ms_per_frame_building,
            s.ms_per_frame_reading
        );
    }
}

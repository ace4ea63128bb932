//! `cogctl sim eval`: each scene streamed through a real server (REST on
//! loopback, a fresh SQLite file) twice — nodes coded, as robots send them by
//! default, and nodes raw (the paper's COGraph-512 variant) — then scored as
//! the paper's Tables I and II.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use cograph_client::Client;
use cograph_core::codec::{CompressionPolicy, Compressor, FeatureCodec};
use cograph_core::graph::{GraphDelta, RobotName};
use cograph_core::merge::Transform;
use cograph_core::shipped;
use cograph_core::simulation::{MapNodeTruth, QueryKind, SceneScore, Simulation};
use cograph_core::table::EmbeddingTable;
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::api::{AlignmentState, QueryRequest};
use cograph_core::wire::encode_delta;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::SceneArgs;
use crate::local_server::LocalServer;

/// Options of `cogctl sim eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Scenes to run: seeds FIRST..FIRST+N.
    #[arg(long, default_value_t = 20)]
    pub seeds: u64,
    /// First seed.
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Write every scene's scores and the summary as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Print one line per scene too.
    #[arg(long)]
    pub per_scene: bool,
}

/// How nodes travel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Variant {
    /// Coded and validated by the default codec (`cogctl push --compress`).
    Coded,
    /// Dense features, as the paper's COGraph-512.
    Raw,
}

/// One scene run once.
#[derive(Clone, Debug, Serialize)]
struct Run {
    seed: u64,
    variant: Variant,
    score: SceneScore,
    /// Bytes sent per robot, robot order.
    bytes_per_robot: Vec<usize>,
    /// Client-side latency of each upload, milliseconds.
    delta_ms: Vec<f64>,
}

/// Runs `cogctl sim eval`.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    let table = shipped::table();
    let codec = shipped::codec(shipped::DEFAULT_CODEC)
        .context("the default codec is shipped")?
        .context("loading the default codec")?;
    let vocabulary = shipped::vocabulary();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let bar = ProgressBar::new(a.seeds * 2).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} scene runs  {elapsed} {msg}")
            .context("progress bar template")?,
    );
    let mut runs = Vec::new();
    for seed in a.first_seed..a.first_seed + a.seeds {
        let sim = Simulation::generate(&table, &a.scene.config(seed)?);
        for variant in [Variant::Coded, Variant::Raw] {
            bar.set_message(format!("seed {seed} {variant:?}"));
            let ctx = Scene {
                sim: &sim,
                table: &table,
                codec: &codec,
                vocabulary: &vocabulary,
            };
            let run = rt
                .block_on(ctx.run(seed, variant))
                .with_context(|| format!("seed {seed}, {variant:?}"))?;
            if a.per_scene {
                bar.suspend(|| println!("{}", scene_line(&run)));
            }
            runs.push(run);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let summary = [Variant::Coded, Variant::Raw].map(|v| {
        let mine: Vec<&Run> = runs.iter().filter(|r| r.variant == v).collect();
        Summary::of(&mine)
    });
    print_tables(&a, &summary);
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "seeds": a.seeds,
            "first_seed": a.first_seed,
            "robots": a.scene.robots,
            "heading": format!("{:?}", a.scene.heading).to_lowercase(),
            "layout": format!("{:?}", a.scene.layout).to_lowercase(),
            "noise": a.scene.noise,
            "summary": { "coded": summary[0], "raw": summary[1] },
            "runs": runs,
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

struct Scene<'a> {
    sim: &'a Simulation,
    table: &'a EmbeddingTable,
    codec: &'a FeatureCodec,
    vocabulary: &'a LabelVocabulary,
}

impl Scene<'_> {
    // A fresh server on loopback with a fresh database; every delta in the
    // team's order; then the robots, the map and every query, scored.
    async fn run(&self, seed: u64, variant: Variant) -> anyhow::Result<Run> {
        let server = LocalServer::start(Default::default()).await?;
        let result = self.stream_and_score(&server.client, seed, variant).await;
        server.stop().await?;
        result
    }

    async fn stream_and_score(
        &self,
        client: &Client,
        seed: u64,
        variant: Variant,
    ) -> anyhow::Result<Run> {
        let sim = self.sim;
        let mut bytes_per_robot = vec![0usize; sim.robots.len()];
        let mut delta_ms = Vec::new();
        for (r, k) in sim.upload_order() {
            let body = self.body(&sim.robots[r].deltas[k], variant)?;
            bytes_per_robot[r] += body.len();
            let started = Instant::now();
            client
                .push_protobuf(sim.robots[r].robot.as_str(), body)
                .await
                .with_context(|| format!("{} delta {}", sim.robots[r].robot, k + 1))?;
            delta_ms.push(started.elapsed().as_secs_f64() * 1e3);
        }
        let robots = client.robots().await?;
        let alignments: Vec<Option<Transform>> = sim
            .robots
            .iter()
            .map(|r| {
                let view = robots.robots.iter().find(|x| x.robot == r.robot.as_str())?;
                match (
                    view.alignment.state,
                    view.alignment.yaw,
                    view.alignment.translation,
                ) {
                    (AlignmentState::Aligned, Some(yaw), Some(translation)) => {
                        Some(Transform { yaw, translation })
                    }
                    _ => None,
                }
            })
            .collect();
        let map = client.map(false).await?;
        let mut nodes = Vec::with_capacity(map.nodes.len());
        for n in map.nodes {
            let members = n
                .members
                .into_iter()
                .map(|m| Ok((RobotName::new(m.robot)?, m.node)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            nodes.push(MapNodeTruth {
                position: n.position,
                members,
            });
        }
        let mut queries = Vec::new();
        for q in sim.queries(self.table) {
            let answer = client
                .query(&QueryRequest {
                    embedding: self.table.embedding(q.row).to_vec(),
                    text: None,
                    k: 5,
                    robot: None,
                    near: None,
                    at: None,
                })
                .await?;
            let centres = answer.results.iter().map(|r| r.position).collect();
            queries.push((q, centres));
        }
        Ok(Run {
            seed,
            variant,
            score: sim.score(&nodes, &alignments, &queries),
            bytes_per_robot,
            delta_ms,
        })
    }

    // The protobuf body of one delta: coded and validated as `cogctl push
    // --compress` does, or with every feature dense.
    fn body(&self, delta: &GraphDelta, variant: Variant) -> anyhow::Result<Vec<u8>> {
        let mut d = delta.clone();
        if variant == Variant::Coded {
            Compressor::new(self.codec, CompressionPolicy::default()).compress(&mut d)?;
        }
        Ok(encode_delta(&d, self.vocabulary)?)
    }
}

/// Averages over the scenes of one variant.
#[derive(Clone, Debug, Default, Serialize)]
struct Summary {
    scenes: usize,
    /// Found / observed, over all scenes.
    r_obj: f64,
    /// Duplicates / observed.
    duplicates: f64,
    conflated: usize,
    /// (R@1, R@5) per query kind, over all queries.
    recall: Vec<(QueryKind, f64, f64)>,
    median_translation_m: Option<f64>,
    median_yaw_degrees: Option<f64>,
    max_translation_m: Option<f64>,
    /// Robots aligned more than 1 m off.
    wrong: usize,
    pending: usize,
    kb_per_robot: f64,
    ms_per_delta_p50: f64,
    ms_per_delta_mean: f64,
}

impl Summary {
    fn of(runs: &[&Run]) -> Self {
        let observed: usize = runs.iter().map(|r| r.score.observed).sum();
        let ratio = |x: usize| x as f64 / observed.max(1) as f64;
        let mut t: Vec<f64> = Vec::new();
        let mut y: Vec<f64> = Vec::new();
        let mut pending = 0;
        for a in runs.iter().flat_map(|r| &r.score.alignments) {
            match (a.translation, a.yaw_degrees) {
                (Some(tr), Some(yaw)) => {
                    t.push(tr as f64);
                    y.push(yaw as f64);
                }
                _ => pending += 1,
            }
        }
        let recall = QueryKind::ALL
            .iter()
            .map(|k| {
                let (n, h1, h5) = runs
                    .iter()
                    .filter_map(|r| r.score.retrieval.get(k))
                    .fold((0, 0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2));
                let d = n.max(1) as f64;
                (*k, h1 as f64 / d, h5 as f64 / d)
            })
            .collect();
        let robots: usize = runs.iter().map(|r| r.bytes_per_robot.len()).sum();
        let bytes: usize = runs.iter().flat_map(|r| &r.bytes_per_robot).sum();
        let mut ms: Vec<f64> = runs
            .iter()
            .flat_map(|r| r.delta_ms.iter().copied())
            .collect();
        ms.sort_by(f64::total_cmp);
        Self {
            scenes: runs.len(),
            r_obj: ratio(runs.iter().map(|r| r.score.found).sum()),
            duplicates: ratio(runs.iter().map(|r| r.score.duplicates).sum()),
            conflated: runs.iter().map(|r| r.score.conflated).sum(),
            recall,
            wrong: t.iter().filter(|&&x| x > 1.0).count(),
            max_translation_m: t.iter().copied().reduce(f64::max),
            median_translation_m: median(&mut t),
            median_yaw_degrees: median(&mut y),
            pending,
            kb_per_robot: bytes as f64 / robots.max(1) as f64 / 1024.0,
            ms_per_delta_p50: ms.get(ms.len() / 2).copied().unwrap_or(0.0),
            ms_per_delta_mean: ms.iter().sum::<f64>() / ms.len().max(1) as f64,
        }
    }
}

fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

fn scene_line(r: &Run) -> String {
    let s = &r.score;
    let align: Vec<String> = s
        .alignments
        .iter()
        .map(|a| match (a.translation, a.yaw_degrees) {
            (Some(t), Some(y)) => format!("{} {:.3} m {:.2}°", a.robot, t, y),
            _ => format!("{} pending", a.robot),
        })
        .collect();
    let r5: Vec<String> = s
        .retrieval
        .iter()
        .map(|(k, (n, _, h5))| format!("{k:?} {h5}/{n}"))
        .collect();
    format!(
        "seed {:>3} {:<5} found {}/{} dup {} | {} | R@5 {} | {:.1} KB/robot",
        r.seed,
        format!("{:?}", r.variant).to_lowercase(),
        s.found,
        s.observed,
        s.duplicates,
        align.join(", "),
        r5.join(" "),
        r.bytes_per_robot.iter().sum::<usize>() as f64
            / r.bytes_per_robot.len().max(1) as f64
            / 1024.0
    )
}

fn print_tables(a: &EvalArgs, s: &[Summary; 2]) {
    let opt = |x: Option<f64>, digits: usize| x.map_or("–".into(), |v| format!("{v:.digits$}"));
    println!(
        "{} scenes (seeds {}..{}), {} robots, heading {:?}, layout {:?}, σ = {} m\n",
        s[0].scenes,
        a.first_seed,
        a.first_seed + a.seeds - 1,
        a.scene.robots,
        a.scene.heading,
        a.scene.layout,
        a.scene.noise
    );
    println!("| | coded (default) | raw (COGraph-512 analog) |");
    println!("|---|---|---|");
    let row = |name: &str, f: &dyn Fn(&Summary) -> String| {
        println!("| {name} | {} | {} |", f(&s[0]), f(&s[1]));
    };
    row("objects found R_obj", &|x| format!("{:.3}", x.r_obj));
    row("duplicates / objects", &|x| format!("{:.3}", x.duplicates));
    row("nodes fusing two objects", &|x| x.conflated.to_string());
    for (i, name) in [
        "appeared (class name)",
        "similar (synonym)",
        "descriptive (name-free)",
    ]
    .iter()
    .enumerate()
    {
        row(&format!("{name} R@1 / R@5"), &|x| {
            format!("{:.3} / {:.3}", x.recall[i].1, x.recall[i].2)
        });
    }
    row("median translation error (m)", &|x| {
        opt(x.median_translation_m, 3)
    });
    row("median yaw error (°)", &|x| opt(x.median_yaw_degrees, 2));
    row("largest translation error (m)", &|x| {
        opt(x.max_translation_m, 3)
    });
    row("wrong alignments (> 1 m)", &|x| x.wrong.to_string());
    row("robots left pending", &|x| x.pending.to_string());
    row("KB sent per robot", &|x| format!("{:.1}", x.kb_per_robot));
    row("ms per delta, p50 / mean", &|x| {
        format!("{:.1} / {:.1}", x.ms_per_delta_p50, x.ms_per_delta_mean)
    });
}

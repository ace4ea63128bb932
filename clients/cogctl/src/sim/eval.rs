//! `cogctl sim eval`: each scene streamed through a real server (REST on
//! loopback, a fresh SQLite file) in each arrival order asked for, twice —
//! nodes coded, as robots send them by default, and nodes raw (the paper's
//! COGraph-512 variant) — then scored as the paper's Tables I and II, with
//! the merge's own table per order: wrong alignments at the end and on the
//! way (and how many deltas each lasted), withdrawals, and robots whose
//! final alignment differs from the batch order's (order independence).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use cograph_client::Client;
use cograph_core::codec::{CodecLadder, CompressionPolicy, Compressor};
use cograph_core::graph::{GraphDelta, RobotName};
use cograph_core::merge::{MergeConfig, Transform};
use cograph_core::shipped;
use cograph_core::simulation::{MapNodeTruth, Order, QueryKind, SceneScore, Simulation};
use cograph_core::table::EmbeddingTable;
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::api::{AlignmentState, QueryRequest, RobotList};
use cograph_core::wire::encode_delta;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::{OrderArg, SceneArgs};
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
    /// Arrival orders to run, comma-separated; each scene also runs in the
    /// batch order, the reference for order independence.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "interleaved")]
    pub order: Vec<OrderArg>,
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
    /// Coded and validated by the default ladder (`cogctl push --compress`).
    Coded,
    /// Dense features, as the paper's COGraph-512.
    Raw,
}

/// One scene run once.
#[derive(Clone, Debug, Serialize)]
struct Run {
    seed: u64,
    order: &'static str,
    variant: Variant,
    score: SceneScore,
    /// Bytes sent per robot, robot order.
    bytes_per_robot: Vec<usize>,
    /// Client-side latency of each upload, milliseconds.
    delta_ms: Vec<f64>,
    /// Each wrong alignment that a later delta undid: how many deltas it lasted.
    transient_wrong: Vec<usize>,
    /// `withdrawn` decisions in the robots' histories.
    withdrawn: usize,
    /// Robots whose final alignment differs from the batch run's (aligned
    /// or not; or a node more than twice `realign_distance` apart).
    violations: usize,
    #[serde(skip)]
    finals: Vec<Option<Transform>>,
}

/// Runs `cogctl sim eval`.
pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    let table = shipped::table();
    let codec = shipped::ladder(shipped::DEFAULT_LADDER)
        .context("the default ladder is shipped")?
        .context("loading the default ladder")?;
    let vocabulary = shipped::vocabulary();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let mut orders: Vec<Order> = vec![Order::Batch];
    for o in &a.order {
        let o = Order::from(*o);
        if !orders.contains(&o) {
            orders.push(o);
        }
    }
    let bar = ProgressBar::new(a.seeds * 2 * orders.len() as u64).with_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} scene runs  {elapsed} {msg}")
            .context("progress bar template")?,
    );
    let mut runs: Vec<Run> = Vec::new();
    for seed in a.first_seed..a.first_seed + a.seeds {
        let sim = Simulation::generate(&table, &a.scene.config(seed)?);
        let ctx = Scene {
            sim: &sim,
            table: &table,
            codec: &codec,
            vocabulary: &vocabulary,
        };
        for variant in [Variant::Coded, Variant::Raw] {
            let mut batch: Option<Vec<Option<Transform>>> = None;
            for &order in &orders {
                bar.set_message(format!("seed {seed} {} {variant:?}", order.as_str()));
                let mut run = rt
                    .block_on(ctx.run(seed, order, variant))
                    .with_context(|| format!("seed {seed}, {}, {variant:?}", order.as_str()))?;
                match &batch {
                    None => batch = Some(run.finals.clone()),
                    Some(b) => run.violations = violations(&sim, b, &run.finals),
                }
                if a.per_scene {
                    bar.suspend(|| println!("{}", scene_line(&run)));
                }
                runs.push(run);
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();
    let asked: Vec<&'static str> = a.order.iter().map(|o| Order::from(*o).as_str()).collect();
    let by_order: Vec<(&'static str, [Summary; 2])> = orders
        .iter()
        .map(|o| {
            let of = |v: Variant| {
                let mine: Vec<&Run> = runs
                    .iter()
                    .filter(|r| r.variant == v && r.order == o.as_str())
                    .collect();
                Summary::of(&mine)
            };
            (o.as_str(), [of(Variant::Coded), of(Variant::Raw)])
        })
        .collect();
    // The paper's tables over the orders asked for.
    let summary = [Variant::Coded, Variant::Raw].map(|v| {
        let mine: Vec<&Run> = runs
            .iter()
            .filter(|r| r.variant == v && asked.contains(&r.order))
            .collect();
        Summary::of(&mine)
    });
    print_tables(&a, &summary);
    print_merge_table(&by_order);
    if let Some(path) = &a.json {
        let doc = serde_json::json!({
            "seeds": a.seeds,
            "first_seed": a.first_seed,
            "robots": a.scene.robots,
            "heading": format!("{:?}", a.scene.heading).to_lowercase(),
            "layout": format!("{:?}", a.scene.layout).to_lowercase(),
            "noise": a.scene.noise,
            "drift": a.scene.drift,
            "orders": asked,
            "summary": { "coded": summary[0], "raw": summary[1] },
            "by_order": by_order
                .iter()
                .map(|(o, s)| serde_json::json!({ "order": o, "coded": s[0], "raw": s[1] }))
                .collect::<Vec<_>>(),
            "runs": runs,
        });
        std::fs::write(path, serde_json::to_string_pretty(&doc)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

// Robots whose final alignment in `got` differs from the batch run's: one
// aligned and the other not, or some node of the robot more than twice
// `realign_distance` plus `evidence_move` apart under the two (each order
// ends within that of what the final graphs give).
fn violations(sim: &Simulation, batch: &[Option<Transform>], got: &[Option<Transform>]) -> usize {
    let config = MergeConfig::default();
    let tolerance = 2.0 * (config.realign_distance + config.evidence_move) + 1e-3;
    (0..sim.robots.len())
        .filter(|&r| {
            match (
                batch.get(r).copied().flatten(),
                got.get(r).copied().flatten(),
            ) {
                (None, None) => false,
                (Some(b), Some(g)) => {
                    let nodes = sim.final_delta(r).nodes;
                    b.disagreement(&g, nodes.iter().map(|n| n.position)) > tolerance
                }
                _ => true,
            }
        })
        .count()
}

// The transforms of `sim`'s robots in a robot list (`None`: pending).
fn alignments_of(sim: &Simulation, robots: &RobotList) -> Vec<Option<Transform>> {
    sim.robots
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
        .collect()
}

struct Scene<'a> {
    sim: &'a Simulation,
    table: &'a EmbeddingTable,
    codec: &'a CodecLadder,
    vocabulary: &'a LabelVocabulary,
}

impl Scene<'_> {
    // A fresh server on loopback with a fresh database; every delta in the
    // team's order; then the robots, the map and every query, scored.
    async fn run(&self, seed: u64, order: Order, variant: Variant) -> anyhow::Result<Run> {
        // robot_a is the reference: the truth's frame, whenever it arrives.
        let mut config = cograph_server::ServiceConfig::default();
        config.merge.reference_robot = Some(self.sim.robots[0].robot.clone());
        // This measures the merge, not crash safety: no fsync per batch.
        config.durability = cograph_server::store::Durability::Normal;
        let server = LocalServer::start(config).await?;
        let result = self
            .stream_and_score(&server.client, seed, order, variant)
            .await;
        server.stop().await?;
        result
    }

    async fn stream_and_score(
        &self,
        client: &Client,
        seed: u64,
        order: Order,
        variant: Variant,
    ) -> anyhow::Result<Run> {
        let sim = self.sim;
        let mut bytes_per_robot = vec![0usize; sim.robots.len()];
        let mut delta_ms = Vec::new();
        // Per robot: for how many deltas it has been aligned wrong.
        let mut wrong_for = vec![0usize; sim.robots.len()];
        let mut transient_wrong = Vec::new();
        for (r, delta) in sim.arrivals(order) {
            let body = self.body(&delta, variant)?;
            bytes_per_robot[r] += body.len();
            let started = Instant::now();
            client
                .push_protobuf(sim.robots[r].robot.as_str(), body)
                .await
                .with_context(|| format!("{} delta {}", sim.robots[r].robot, delta.seq))?;
            delta_ms.push(started.elapsed().as_secs_f64() * 1e3);
            let now = alignments_of(sim, &client.robots().await?);
            for (i, t) in now.into_iter().enumerate().skip(1) {
                if sim.alignment_error(i, t).is_wrong() {
                    wrong_for[i] += 1;
                } else if wrong_for[i] > 0 {
                    transient_wrong.push(std::mem::take(&mut wrong_for[i]));
                }
            }
        }
        let robots = client.robots().await?;
        let alignments = alignments_of(sim, &robots);
        let mut withdrawn = 0;
        for r in &sim.robots {
            let h = client.alignments(r.robot.as_str()).await?;
            withdrawn += h
                .alignments
                .iter()
                .filter(|a| a.kind == "withdrawn")
                .count();
        }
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
                    exact: false,
                })
                .await?;
            let centres = answer.results.iter().map(|r| r.position).collect();
            queries.push((q, centres));
        }
        Ok(Run {
            seed,
            order: order.as_str(),
            variant,
            score: sim.score(&nodes, &alignments, &queries),
            bytes_per_robot,
            delta_ms,
            transient_wrong,
            withdrawn,
            violations: 0,
            finals: alignments,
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
    /// Robots aligned wrong at the end (more than 1 m or 10° off).
    wrong: usize,
    /// Robots aligned at the end (robot_a, the reference, not counted).
    aligned: usize,
    pending: usize,
    /// `withdrawn` decisions.
    withdrawn: usize,
    /// Wrong alignments that a later delta undid, and the most deltas one lasted.
    transient_wrong: usize,
    transient_max_deltas: usize,
    /// Robots whose final alignment differs from the batch order's.
    violations: usize,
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
        let mut wrong = 0;
        for a in runs.iter().flat_map(|r| &r.score.alignments) {
            wrong += usize::from(a.is_wrong());
            match (a.translation, a.yaw_degrees) {
                (Some(tr), Some(yaw)) => {
                    t.push(tr as f64);
                    y.push(yaw as f64);
                }
                _ => pending += 1,
            }
        }
        let transients: Vec<usize> = runs
            .iter()
            .flat_map(|r| r.transient_wrong.iter().copied())
            .collect();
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
            wrong,
            aligned: t.len(),
            withdrawn: runs.iter().map(|r| r.withdrawn).sum(),
            transient_wrong: transients.len(),
            transient_max_deltas: transients.iter().copied().max().unwrap_or(0),
            violations: runs.iter().map(|r| r.violations).sum(),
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
        "seed {:>3} {:<14} {:<5} found {}/{} dup {} | {} | R@5 {} | {:.1} KB/robot | transient wrong {:?}, withdrawn {}, violations {}",
        r.seed,
        r.order,
        format!("{:?}", r.variant).to_lowercase(),
        s.found,
        s.observed,
        s.duplicates,
        align.join(", "),
        r5.join(" "),
        r.bytes_per_robot.iter().sum::<usize>() as f64
            / r.bytes_per_robot.len().max(1) as f64
            / 1024.0,
        r.transient_wrong,
        r.withdrawn,
        r.violations
    )
}

// The merge per order: what the "Done when" reads.
fn print_merge_table(by_order: &[(&str, [Summary; 2])]) {
    println!(
        "\n| order | wrong at end | aligned / pending | withdrawn | transient wrong (most deltas) | order violations | R_obj | duplicates | R@5 appeared / similar / descriptive | median t (m) / yaw (°) |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    let pair =
        |s: &[Summary; 2], f: &dyn Fn(&Summary) -> String| format!("{} / {}", f(&s[0]), f(&s[1]));
    let opt = |x: Option<f64>, digits: usize| x.map_or("–".into(), |v| format!("{v:.digits$}"));
    for (order, s) in by_order {
        println!(
            "| {order} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            pair(s, &|x| x.wrong.to_string()),
            pair(s, &|x| format!("{}/{}", x.aligned, x.pending)),
            pair(s, &|x| x.withdrawn.to_string()),
            pair(s, &|x| format!(
                "{} ({})",
                x.transient_wrong, x.transient_max_deltas
            )),
            if *order == "batch" {
                "(reference)".to_owned()
            } else {
                pair(s, &|x| x.violations.to_string())
            },
            pair(s, &|x| format!("{:.3}", x.r_obj)),
            pair(s, &|x| format!("{:.3}", x.duplicates)),
            pair(s, &|x| x
                .recall
                .iter()
                .map(|r| format!("{:.3}", r.2))
                .collect::<Vec<_>>()
                .join("/")),
            pair(s, &|x| format!(
                "{}/{}",
                opt(x.median_translation_m, 3),
                opt(x.median_yaw_degrees, 2)
            )),
        );
    }
    println!("\n(each cell: coded / raw)");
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
    row("wrong alignments (> 1 m or 10°)", &|x| x.wrong.to_string());
    row("robots left pending", &|x| x.pending.to_string());
    row("KB sent per robot", &|x| format!("{:.1}", x.kb_per_robot));
    row("ms per delta, p50 / mean", &|x| {
        format!("{:.1} / {:.1}", x.ms_per_delta_p50, x.ms_per_delta_mean)
    });
}

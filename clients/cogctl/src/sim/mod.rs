//! `cogctl sim`: simulated houses and robot teams ([`cograph_core::simulation`]).
//!
//! - this file: the options, and writing a scene's deltas and truth to files
//!   that `cogctl push` replays;
//! - [`eval`]: `cogctl sim eval`, scenes streamed through a real server and
//!   scored as the paper's Tables I and II.

mod eval;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use cograph_core::shipped;
use cograph_core::simulation::{Layout, Order, SimConfig, Simulation};
use cograph_core::wire::JsonDelta;
use serde_json::json;

/// `cogctl sim [OPTIONS] --out DIR`, or `cogctl sim eval`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SimCommand {
    #[command(subcommand)]
    eval: Option<SimSub>,
    #[command(flatten)]
    generate: GenerateArgs,
}

#[derive(Subcommand, Debug)]
enum SimSub {
    /// Stream simulated scenes through a real server (coded and raw) and
    /// print the paper's Tables I and II for them.
    Eval(eval::EvalArgs),
}

/// Whether robots send a compass heading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Heading {
    /// Every delta carries the robot's heading (the paper's setting).
    Known,
    /// No heading: the merge estimates yaw too.
    Unknown,
}

/// The house layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LayoutArg {
    /// Rooms furnished at random from the table's room categories.
    House,
    /// Twin rooms and a row of identical chairs: must not align wrong.
    Symmetric,
    /// Twin rooms and a small room next to one of them, which only negative
    /// evidence can use: robot_b must align to the right twin.
    Twins,
    /// A furnished house with a classroom (a grid of identical desks and
    /// chairs) where the robots' routes meet.
    Grid,
}

/// How the team's deltas arrive ([`Order`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OrderArg {
    /// Every robot's final graph at once, one delta each, in name order.
    Batch,
    /// One delta per room, round robin, robot_a first.
    Interleaved,
    /// Round robin without robot_a (the reference), whose deltas come last.
    ReferenceLate,
    /// One node per delta, robots interleaved at random (seeded).
    Streaming,
    /// Round robin; the last robot joins when the others are half-way.
    Joining,
}

impl From<OrderArg> for Order {
    fn from(o: OrderArg) -> Self {
        match o {
            OrderArg::Batch => Order::Batch,
            OrderArg::Interleaved => Order::Interleaved,
            OrderArg::ReferenceLate => Order::ReferenceLate,
            OrderArg::Streaming => Order::Streaming,
            OrderArg::Joining => Order::Joining,
        }
    }
}

/// What a scene looks like (shared by `sim` and `sim eval`).
#[derive(Args, Debug, Clone)]
pub struct SceneArgs {
    /// Robots in the team (2 or more); robot_a anchors the global frame.
    #[arg(long, default_value_t = 2)]
    pub robots: usize,
    /// Whether robots send their heading.
    #[arg(long, value_enum, default_value_t = Heading::Known)]
    pub heading: Heading,
    /// House layout.
    #[arg(long, value_enum, default_value_t = LayoutArg::House)]
    pub layout: LayoutArg,
    /// Rooms each robot explores.
    #[arg(long, default_value_t = SimConfig::default().rooms_per_robot)]
    pub rooms_per_robot: usize,
    /// Rooms that neighbouring robots share.
    #[arg(long, default_value_t = SimConfig::default().overlap_rooms)]
    pub overlap_rooms: usize,
    /// σ (metres) of the noise on object centres and sizes.
    #[arg(long, default_value_t = SimConfig::default().noise)]
    pub noise: f32,
    /// Probability that a robot misses an object.
    #[arg(long, default_value_t = SimConfig::default().miss_rate)]
    pub miss_rate: f32,
    /// Expected false detections per robot and room.
    #[arg(long, default_value_t = SimConfig::default().false_rate)]
    pub false_rate: f32,
    /// Probability that a detection carries another class's label.
    #[arg(long, default_value_t = SimConfig::default().confusion_rate)]
    pub confusion_rate: f32,
    /// Odometry drift: a point d m from a robot's start is seen rotated by
    /// drift·d rad and scaled by 1 + drift·d.
    #[arg(long, default_value_t = SimConfig::default().drift)]
    pub drift: f32,
}

impl SceneArgs {
    /// The simulator's configuration for `seed`.
    pub fn config(&self, seed: u64) -> anyhow::Result<SimConfig> {
        anyhow::ensure!(self.robots >= 2, "--robots: a team needs at least 2 robots");
        anyhow::ensure!(
            self.rooms_per_robot >= 1 && self.overlap_rooms < self.rooms_per_robot,
            "--overlap-rooms must be smaller than --rooms-per-robot"
        );
        anyhow::ensure!(
            self.noise >= 0.0 && self.noise.is_finite(),
            "--noise must be ≥ 0"
        );
        for (name, p) in [
            ("--miss-rate", self.miss_rate),
            ("--confusion-rate", self.confusion_rate),
        ] {
            anyhow::ensure!((0.0..=1.0).contains(&p), "{name} must be in [0, 1]");
        }
        anyhow::ensure!(self.false_rate >= 0.0, "--false-rate must be ≥ 0");
        anyhow::ensure!(
            (0.0..=0.05).contains(&self.drift),
            "--drift must be in [0, 0.05]"
        );
        Ok(SimConfig {
            seed,
            layout: match self.layout {
                LayoutArg::House => Layout::House,
                LayoutArg::Symmetric => Layout::Symmetric,
                LayoutArg::Twins => Layout::Twins,
                LayoutArg::Grid => Layout::Grid,
            },
            robots: self.robots,
            rooms_per_robot: self.rooms_per_robot,
            overlap_rooms: self.overlap_rooms,
            heading_known: self.heading == Heading::Known,
            noise: self.noise,
            miss_rate: self.miss_rate,
            false_rate: self.false_rate,
            confusion_rate: self.confusion_rate,
            drift: self.drift,
            ..SimConfig::default()
        })
    }
}

/// Options of `cogctl sim` (generating one scene).
#[derive(Args, Debug)]
struct GenerateArgs {
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder to write into: `truth.json`, `order.txt` and `<robot>/NNNN.json`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The order (and pieces) the deltas are written for.
    #[arg(long, value_enum, default_value_t = OrderArg::Interleaved)]
    order: OrderArg,
    #[command(flatten)]
    scene: SceneArgs,
}

/// Runs `cogctl sim`.
pub fn run(c: SimCommand) -> anyhow::Result<()> {
    match c.eval {
        Some(SimSub::Eval(a)) => eval::run(a),
        None => generate(c.generate),
    }
}

fn generate(a: GenerateArgs) -> anyhow::Result<()> {
    let Some(out) = &a.out else {
        anyhow::bail!("--out DIR is required (or run `cogctl sim eval`); see `cogctl sim --help`");
    };
    let table = shipped::table();
    let sim = Simulation::generate(&table, &a.scene.config(a.seed)?);
    let files = write_scene(&sim, a.order.into(), out)?;
    println!(
        "{} rooms, {} objects, {} robots; {} delta files in {}",
        sim.house.rooms.len(),
        sim.house.objects.len(),
        sim.robots.len(),
        files,
        out.display()
    );
    println!(
        "replay in order: while read r f; do cogctl push --robot \"$r\" --compress \"{}/$f\"; done < {}/order.txt",
        out.display(),
        out.display()
    );
    Ok(())
}

// Writes each delta as JSON, the upload order, and the truth; returns the
// number of delta files.
fn write_scene(sim: &Simulation, order: Order, out: &Path) -> anyhow::Result<usize> {
    let write = |path: &Path, text: String| {
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
    };
    let arrivals = sim.arrivals(order);
    let mut lines = Vec::with_capacity(arrivals.len());
    for (_, d) in &arrivals {
        let dir = out.join(d.robot.as_str());
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let file = format!("{}/{:04}.json", d.robot, d.seq);
        write(
            &out.join(&file),
            serde_json::to_string(&JsonDelta::from_delta(d))?,
        )?;
        lines.push(format!("{} {file}", d.robot));
    }
    let order = lines;
    write(&out.join("order.txt"), order.join("\n") + "\n")?;
    let robots: Vec<_> = (0..sim.robots.len())
        .map(|i| {
            let r = &sim.robots[i];
            json!({
                "robot": r.robot.as_str(),
                "frame": r.frame,
                "true_alignment": sim.true_alignment(i),
                "rooms": r.rooms,
                "nodes": r.observed,
            })
        })
        .collect();
    let truth = json!({
        "config": sim.config,
        "rooms": sim.house.rooms,
        "objects": sim.house.objects,
        "robots": robots,
    });
    write(
        &out.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;
    Ok(order.len())
}

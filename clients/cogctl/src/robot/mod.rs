//! The robot side from the command line ([`cograph_robot`]):
//!
//! - `cogctl frames render`: a simulated run written in the input format;
//! - `cogctl build DIR --out FILE.json`: a frame folder (or `--bag`, a ROS 2
//!   bag, [`bag`]) into delta files;
//! - `cogctl build eval`: rendered runs built and scored ([`eval`]);
//! - `cogctl agent`: a frame folder (or a bag) streamed to the service
//!   ([`agent`]).

pub mod agent;
mod bag;
mod eval;

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use cograph_core::graph::{GraphDelta, RobotName};
use cograph_core::shipped;
use cograph_core::wire::JsonDelta;
use cograph_robot::builder::{BuilderConfig, StreamOptions, stream_deltas};
use cograph_robot::frames::{FrameSet, FrameSource};
use cograph_robot::render::{NoiseModel, RenderConfig, render};
use indicatif::{ProgressBar, ProgressStyle};

pub use agent::AgentArgs;
pub use bag::BagArgs;

/// `cogctl frames ...`.
#[derive(Subcommand, Debug)]
pub enum FramesCommand {
    /// Ray-cast a simulated robot run through a house into the input format
    /// (camera.json, poses.txt, map.yaml/pgm, frames/) plus truth.json.
    Render(RenderArgs),
}

/// Options of `cogctl frames render`.
#[derive(Args, Debug)]
pub struct RenderArgs {
    /// The house's seed (robots of one house share it).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Folder to write.
    #[arg(long)]
    out: PathBuf,
    /// The sensor and segmenter error model: `clean` (the renderer's
    /// perfect views) or `noisy` (a real segmenter's errors: bleeding and
    /// eroded masks, misses, label confusion, split and fused instances,
    /// false detections, feature noise, depth holes and range noise, pose
    /// drift; README "Renderer" lists every parameter).
    #[arg(long, default_value = "clean", value_parser = ["clean", "noisy"])]
    segmentation: String,
    #[command(flatten)]
    run: RunArgs,
}

/// What run to render (shared by `frames render` and `build eval`).
#[derive(Args, Debug, Clone)]
pub struct RunArgs {
    /// Which robot's route: 0 explores the first rooms, 1 the next ones (overlapping), ...
    #[arg(long, default_value_t = 0)]
    robot_index: usize,
    /// Robots sharing the house.
    #[arg(long, default_value_t = RenderConfig::default().robots)]
    robots: usize,
    /// Rooms each robot explores.
    #[arg(long, default_value_t = RenderConfig::default().rooms_per_robot)]
    rooms_per_robot: usize,
    /// Rooms neighbouring robots share.
    #[arg(long, default_value_t = RenderConfig::default().overlap_rooms)]
    overlap_rooms: usize,
    /// Image width, pixels.
    #[arg(long, default_value_t = 640)]
    width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// One parameter of the error model, NAME=VALUE (e.g. `bleed_rate=0.8`);
    /// may be repeated.
    #[arg(long = "noise", value_name = "NAME=VALUE")]
    pub noise: Vec<String>,
    /// σ of the depth noise, metres per metre (same as `--noise depth_noise=σ`).
    #[arg(long)]
    depth_noise: Option<f32>,
    /// σ of the pose drift, metres per view (same as `--noise pose_drift=σ`).
    #[arg(long)]
    pose_drift: Option<f32>,
}

impl RunArgs {
    /// The error model: the preset `name` with `--noise`, `--depth-noise`
    /// and `--pose-drift` applied.
    pub fn noise(&self, name: &str) -> anyhow::Result<NoiseModel> {
        let mut model = NoiseModel::preset(name)
            .with_context(|| format!("no error model {name:?}: clean or noisy"))?;
        let mut sets: Vec<(String, String)> = Vec::new();
        for s in &self.noise {
            let (k, v) = s
                .split_once('=')
                .with_context(|| format!("--noise {s:?}: expected NAME=VALUE"))?;
            sets.push((k.trim().to_string(), v.trim().to_string()));
        }
        if let Some(d) = self.depth_noise {
            sets.push(("depth_noise".into(), d.to_string()));
        }
        if let Some(d) = self.pose_drift {
            sets.push(("pose_drift".into(), d.to_string()));
        }
        for (k, v) in sets {
            model
                .set(&k, &v)
                .map_err(|e| anyhow::anyhow!("--noise {k}={v}: {e}"))?;
        }
        Ok(model)
    }

    /// The run of house `seed` under the error model `segmentation`.
    fn config(&self, seed: u64, segmentation: &str) -> anyhow::Result<RenderConfig> {
        let noise = self.noise(segmentation)?;
        anyhow::ensure!(self.robots >= 1, "--robots must be at least 1");
        anyhow::ensure!(
            self.robot_index < self.robots,
            "--robot-index must be below --robots"
        );
        anyhow::ensure!(
            self.overlap_rooms < self.rooms_per_robot,
            "--overlap-rooms must be smaller than --rooms-per-robot"
        );
        Ok(RenderConfig {
            seed,
            robot: self.robot_index,
            robots: self.robots,
            rooms_per_robot: self.rooms_per_robot,
            overlap_rooms: self.overlap_rooms,
            width: self.width,
            height: self.height,
            noise,
            ..RenderConfig::default()
        })
    }
}

/// A progress bar over `len` steps of `what`.
pub(crate) fn bar(len: usize, what: &str) -> anyhow::Result<ProgressBar> {
    Ok(ProgressBar::new(len as u64).with_style(
        ProgressStyle::with_template(&format!(
            "{{bar:30}} {{pos}}/{{len}} {what}  {{elapsed}} {{msg}}"
        ))
        .context("progress bar template")?,
    ))
}

/// Runs `cogctl frames`.
pub fn frames(c: FramesCommand) -> anyhow::Result<()> {
    let FramesCommand::Render(a) = c;
    let table = shipped::table();
    let config = a.run.config(a.seed, &a.segmentation)?;
    let progress = bar(0, "frames")?;
    let truth = render(&table, &config, &a.out, |done, total| {
        progress.set_length(total as u64);
        progress.set_position(done as u64);
    })
    .with_context(|| format!("rendering into {}", a.out.display()))?;
    progress.finish_and_clear();
    println!(
        "{} frames of {}×{} in {}: rooms {:?}, {} objects in the house",
        truth.frames,
        config.width,
        config.height,
        a.out.display(),
        truth.rooms,
        truth.objects.len()
    );
    Ok(())
}

/// `cogctl build DIR --out FILE.json`, or `cogctl build eval`.
#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BuildCommand {
    #[command(subcommand)]
    eval: Option<BuildSub>,
    #[command(flatten)]
    offline: BuildArgs,
}

#[derive(Subcommand, Debug)]
enum BuildSub {
    /// Render runs, build them and score the graphs against the truth.
    Eval(eval::EvalArgs),
}

/// Options of the offline `cogctl build`.
#[derive(Args, Debug)]
struct BuildArgs {
    /// The frame folder.
    #[arg(conflicts_with = "bag")]
    dir: Option<PathBuf>,
    #[command(flatten)]
    bag: BagArgs,
    /// Delta file to write; with `--every`, one file per delta, numbered
    /// (`run.json` → `run.0001.json`, `run.0002.json`, ...).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    stream: StreamArgs,
}

/// How a frame folder becomes deltas (shared by `build` and `agent`).
#[derive(Args, Debug, Clone)]
pub struct StreamArgs {
    /// The robot's name.
    #[arg(long, default_value = "robot")]
    pub robot: String,
    /// A delta every N frames (default: one delta after the last frame).
    #[arg(long)]
    pub every: Option<usize>,
    /// The robot's compass heading in radians, sent with every delta.
    #[arg(long)]
    pub heading: Option<f32>,
}

impl StreamArgs {
    /// The stream options for a run of `frames` frames.
    pub fn options(&self, frames: usize) -> anyhow::Result<StreamOptions> {
        let every = self.every.unwrap_or(frames.max(1));
        anyhow::ensure!(every >= 1, "--every must be at least 1");
        if let Some(h) = self.heading {
            anyhow::ensure!(h.is_finite(), "--heading must be finite");
        }
        Ok(StreamOptions {
            robot: RobotName::new(self.robot.clone())?,
            heading: self.heading,
            every,
            dim: shipped::feature_dim(),
            labels: shipped::vocabulary().names().to_vec(),
            builder: BuilderConfig::default(),
        })
    }
}

/// Opens the run, with its path for messages: the bag when `--bag` is
/// given, else the frame folder `dir`.
pub fn open_run(
    dir: Option<&Path>,
    bag: &BagArgs,
) -> anyhow::Result<(Box<dyn FrameSource>, String)> {
    match (dir, bag.path()) {
        (_, Some(path)) => Ok((Box::new(bag.open(path)?), path.display().to_string())),
        (Some(dir), None) => Ok((Box::new(open_frames(dir)?), dir.display().to_string())),
        (None, None) => anyhow::bail!("no run: give a frame folder or --bag RUN.mcap"),
    }
}

/// Opens a frame folder with a clear error.
pub fn open_frames(dir: &Path) -> anyhow::Result<FrameSet> {
    let set = FrameSet::open(dir)
        .with_context(|| format!("opening the frame folder {}", dir.display()))?;
    anyhow::ensure!(
        !set.is_empty(),
        "{}: poses.txt lists no frame",
        dir.display()
    );
    Ok(set)
}

/// Runs `cogctl build`.
pub fn build(c: BuildCommand) -> anyhow::Result<()> {
    if let Some(BuildSub::Eval(a)) = c.eval {
        return eval::run(a);
    }
    let a = c.offline;
    let Some(out) = &a.out else {
        anyhow::bail!(
            "usage: cogctl build DIR --out FILE.json, cogctl build --bag RUN.mcap --out FILE.json (or cogctl build eval); see --help"
        );
    };
    let (run, name) = open_run(a.dir.as_deref(), &a.bag)?;
    let options = a.stream.options(run.len())?;
    let numbered = a.stream.every.is_some();
    let progress = bar(run.len(), "frames")?;
    let mut written = Vec::new();
    let stats = stream_deltas(
        run.as_ref(),
        &options,
        |d: GraphDelta| -> Result<(), std::io::Error> {
            let path = if numbered {
                numbered_path(out, d.seq)
            } else {
                out.clone()
            };
            let json =
                serde_json::to_string(&JsonDelta::from_delta(&d)).map_err(std::io::Error::other)?;
            std::fs::write(&path, json)?;
            written.push(path);
            Ok(())
        },
        |i| progress.set_position(i as u64 + 1),
    )
    .with_context(|| format!("building {name}"))?;
    progress.finish_and_clear();
    println!(
        "{} frames, {} deltas written ({}), {:.2} ms per frame building, {:.2} ms reading",
        stats.frames,
        stats.deltas,
        written
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        stats.building.as_secs_f64() * 1e3 / stats.frames.max(1) as f64,
        stats.reading.as_secs_f64() * 1e3 / stats.frames.max(1) as f64
    );
    Ok(())
}

// `run.json`, 3 → `run.0003.json`.
fn numbered_path(out: &Path, seq: u64) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or("delta".into(), |s| s.to_string_lossy().into_owned());
    let ext = out
        .extension()
        .map_or("json".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}.{seq:04}.{ext}"))
}

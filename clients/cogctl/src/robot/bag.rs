//! `--bag RUN.mcap` of `cogctl build` and `cogctl agent`: a ROS 2 bag as the
//! run, with its topics and frames from `--topics FILE.toml` and flags
//! ([`cograph_robot::frames::bag::BagConfig`] holds the defaults).

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use cograph_robot::frames::bag::{Bag, BagConfig};

/// Where a bag's run is (shared by `build` and `agent`).
#[derive(Args, Debug, Clone, Default)]
pub struct BagArgs {
    /// A ROS 2 bag instead of a frame folder: a .mcap file or a rosbag2
    /// folder of MCAP files (README "With ROS 2 and Foxglove").
    #[arg(long, value_name = "RUN.mcap")]
    bag: Option<PathBuf>,
    /// The bag's topics, frames and matching as TOML (keys: camera_info,
    /// depth, fo, features, grid, tf, tf_static, odometry, map_frame,
    /// camera_frame, depth_scale, occupied_thresh, tolerance_ms,
    /// max_tf_gap_ms); the flags below override it.
    #[arg(long, value_name = "FILE.toml", requires = "bag")]
    topics: Option<PathBuf>,
    #[arg(long, requires = "bag", help = with_default("Camera info topic", |c| c.camera_info))]
    camera_info_topic: Option<String>,
    #[arg(long, requires = "bag", help = with_default("Depth image topic (16UC1, mono16 or 32FC1)", |c| c.depth))]
    depth_topic: Option<String>,
    #[arg(long, requires = "bag", help = with_default("FO image topic (rgb8)", |c| c.fo))]
    fo_topic: Option<String>,
    #[arg(long, requires = "bag", help = with_default("Instance features topic (cograph_msgs/msg/InstanceFeatures)", |c| c.features))]
    features_topic: Option<String>,
    #[arg(long, requires = "bag", help = with_default("Occupancy grid topic", |c| c.grid))]
    grid_topic: Option<String>,
    /// Take the poses from this nav_msgs/msg/Odometry topic as well as /tf.
    #[arg(long, requires = "bag")]
    odometry_topic: Option<String>,
    #[arg(long, requires = "bag", help = with_default("The robot's map frame", |c| c.map_frame))]
    map_frame: Option<String>,
    #[arg(long, requires = "bag", help = with_default("The depth camera's optical frame", |c| c.camera_frame))]
    camera_frame: Option<String>,
    #[arg(long, requires = "bag", help = with_default("Metres per unit of a 16-bit depth image", |c| c.depth_scale))]
    depth_scale: Option<f32>,
    #[arg(long, requires = "bag", help = with_default("How far apart a frame's messages may be stamped, ms", |c| c.tolerance_ms))]
    tolerance_ms: Option<f64>,
}

// A flag's help with the default it overrides, from `BagConfig::default()`
// (the one definition of the defaults).
fn with_default<T: std::fmt::Display>(what: &str, get: impl Fn(BagConfig) -> T) -> String {
    format!("{what} [default: {}]", get(BagConfig::default()))
}

impl BagArgs {
    /// The bag, when one is given.
    pub fn path(&self) -> Option<&Path> {
        self.bag.as_deref()
    }

    /// The configuration: the defaults, then `--topics`, then the flags.
    pub fn config(&self) -> anyhow::Result<BagConfig> {
        let mut c = match &self.topics {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                toml::from_str(&text).with_context(|| format!("{}", path.display()))?
            }
            None => BagConfig::default(),
        };
        let set = |slot: &mut String, v: &Option<String>| {
            if let Some(v) = v {
                slot.clone_from(v);
            }
        };
        set(&mut c.camera_info, &self.camera_info_topic);
        set(&mut c.depth, &self.depth_topic);
        set(&mut c.fo, &self.fo_topic);
        set(&mut c.features, &self.features_topic);
        set(&mut c.grid, &self.grid_topic);
        set(&mut c.map_frame, &self.map_frame);
        set(&mut c.camera_frame, &self.camera_frame);
        if self.odometry_topic.is_some() {
            c.odometry.clone_from(&self.odometry_topic);
        }
        c.depth_scale = self.depth_scale.unwrap_or(c.depth_scale);
        c.tolerance_ms = self.tolerance_ms.unwrap_or(c.tolerance_ms);
        anyhow::ensure!(
            c.depth_scale.is_finite() && c.depth_scale > 0.0,
            "depth_scale must be positive"
        );
        anyhow::ensure!(
            c.tolerance_ms >= 0.0 && c.max_tf_gap_ms >= 0.0,
            "tolerance_ms and max_tf_gap_ms must not be negative"
        );
        Ok(c)
    }

    /// Opens the bag at `path` and says what it matched and skipped.
    pub fn open(&self, path: &Path) -> anyhow::Result<Bag> {
        let bag = Bag::open(path, self.config()?)
            .with_context(|| format!("reading the bag {}", path.display()))?;
        eprintln!("{}: {}", path.display(), bag.report());
        Ok(bag)
    }
}

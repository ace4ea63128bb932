//! [`Bag`]: a run recorded as a ROS 2 bag (rosbag2, MCAP storage), read as
//! the same frames a frame folder gives.
//!
//! A frame is a depth image; the FO image and the instance features with
//! the nearest stamps within [`BagConfig::tolerance_ms`] join it, and the
//! camera's pose at its stamp comes from the transforms (`/tf`,
//! `/tf_static`, or odometry). The bag is read twice, streaming: once for
//! the small messages (camera info, transforms, the grid) and every image's
//! stamp, which fixes the frames before any is built ([`BagReport`] counts
//! what was skipped), and once for the pixels, holding only the parts of
//! frames not yet complete.
//!
//! - [`messages`]: the ROS 2 messages as CDR decodes them;
//! - [`tf`]: the transform tree; `pixels`: images into depth and FO pixels;
//!   `storage`: the bag's files and their messages.

pub mod messages;
mod pixels;
mod storage;
pub mod tf;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::{Camera, Frame, FrameError, FrameSource, OccupancyGrid, Pose};
use storage::{Stored, TopicInfo};
use tf::{Lookup, TfBuffer};

/// Which topics and frames a bag's run is on, and how its messages are
/// matched (the `--topics` TOML file's keys; every one has a default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BagConfig {
    /// `sensor_msgs/msg/CameraInfo` of the depth camera (its first message).
    pub camera_info: String,
    /// `sensor_msgs/msg/Image`, `16UC1`/`mono16` (depth units of
    /// `depth_scale`) or `32FC1` (metres), registered to the FO image.
    pub depth: String,
    /// `sensor_msgs/msg/Image`, `rgb8`: the FO image (label index high byte
    /// in red, low byte in green, instance index in blue).
    pub fo: String,
    /// `cograph_msgs/msg/InstanceFeatures`: row i is instance i's feature.
    pub features: String,
    /// `nav_msgs/msg/OccupancyGrid` (its last message); a bag without it
    /// builds without walls, as a folder without `map.yaml`.
    pub grid: String,
    /// `tf2_msgs/msg/TFMessage`, the moving transforms.
    pub tf: String,
    /// `tf2_msgs/msg/TFMessage`, the fixed transforms.
    pub tf_static: String,
    /// `nav_msgs/msg/Odometry`, when the robot's poses come from it rather
    /// than `/tf` (its frame → child frame joins the tree).
    pub odometry: Option<String>,
    /// The robot's map frame: the poses are the camera's in it.
    pub map_frame: String,
    /// The depth camera's optical frame (x right, y down, z forward).
    pub camera_frame: String,
    /// Metres per depth unit (0.001: millimetres, as `16UC1` is by REP 118).
    pub depth_scale: f32,
    /// A grid cell is occupied when its value / 100 is above this.
    pub occupied_thresh: f32,
    /// How far apart a frame's depth, FO image and features may be stamped,
    /// and how far the nearest transform may be when none lies on both sides.
    pub tolerance_ms: f64,
    /// How far apart the transforms around a frame may be to interpolate.
    pub max_tf_gap_ms: f64,
}

impl Default for BagConfig {
    fn default() -> Self {
        Self {
            camera_info: "/camera/depth/camera_info".into(),
            depth: "/camera/depth/image".into(),
            fo: "/cograph/fo".into(),
            features: "/cograph/features".into(),
            grid: "/map".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
            odometry: None,
            map_frame: "map".into(),
            camera_frame: "camera_optical".into(),
            depth_scale: 0.001,
            occupied_thresh: 0.65,
            tolerance_ms: 10.0,
            max_tf_gap_ms: 500.0,
        }
    }
}

/// The message types of the topics read.
pub mod types {
    /// Camera info.
    pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
    /// Depth and FO images.
    pub const IMAGE: &str = "sensor_msgs/msg/Image";
    /// Instance features (this repository's `ros2/cograph_msgs`).
    pub const FEATURES: &str = "cograph_msgs/msg/InstanceFeatures";
    /// The occupancy grid.
    pub const GRID: &str = "nav_msgs/msg/OccupancyGrid";
    /// Transforms.
    pub const TF: &str = "tf2_msgs/msg/TFMessage";
    /// Odometry.
    pub const ODOMETRY: &str = "nav_msgs/msg/Odometry";
}

/// What opening a bag matched and skipped.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BagReport {
    /// Depth images seen.
    pub depth_images: usize,
    /// Frames made.
    pub frames: usize,
    /// Depth images skipped: no FO image within the tolerance.
    pub no_fo: usize,
    /// Skipped: no features within the tolerance.
    pub no_features: usize,
    /// Skipped: no pose at the stamp.
    pub no_pose: usize,
    /// FO images no frame used.
    pub unused_fo: usize,
}

impl std::fmt::Display for BagReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} frames from {} depth images; skipped: {} without an FO image, {} without features, {} without a pose; {} FO images unused",
            self.frames,
            self.depth_images,
            self.no_fo,
            self.no_features,
            self.no_pose,
            self.unused_fo
        )
    }
}

// The three messages a frame is made of.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Part {
    Depth = 0,
    Fo = 1,
    Features = 2,
}

// A frame as planned: each part's position among its topic's messages.
#[derive(Clone, Debug)]
struct Planned {
    parts: [usize; 3],
    pose: Pose,
}

/// A bag, opened: its camera, grid and planned frames.
#[derive(Debug)]
pub struct Bag {
    files: Vec<PathBuf>,
    config: BagConfig,
    camera: Camera,
    grid: Option<OccupancyGrid>,
    plan: Vec<Planned>,
    report: BagReport,
}

// What the first pass gathers.
#[derive(Default)]
struct Scan {
    counts: BTreeMap<String, (Arc<TopicInfo>, usize)>,
    camera: Option<Camera>,
    grid: Option<OccupancyGrid>,
    tf: TfBuffer,
    // Per part: (stamp ns, position among the topic's messages).
    stamps: [Vec<(i64, usize)>; 3],
}

impl Bag {
    /// Opens the bag at `path` (a `.mcap` file or a rosbag2 folder): reads
    /// it once for the camera, the transforms, the grid and the frames'
    /// stamps, and plans the frames.
    pub fn open(path: &Path, config: BagConfig) -> Result<Self, FrameError> {
        let files = storage::files(path)?;
        let mut scan = Scan::default();
        for m in storage::messages(&files) {
            scan.add(&config, m?)?;
        }
        scan.tf.seal();
        let camera = scan
            .camera
            .ok_or_else(|| scan.missing(&config.camera_info, "camera info"))?;
        for (topic, what) in [
            (&config.depth, "depth images"),
            (&config.fo, "FO images"),
            (&config.features, "features"),
        ] {
            if !scan.counts.contains_key(topic) {
                return Err(scan.missing(topic, what));
            }
        }
        if let Err(Lookup::NoChain(chain)) = scan.tf.chain(&config.map_frame, &config.camera_frame)
        {
            return Err(FrameError::Invalid(format!(
                "no transforms join the camera frame {:?} to the map frame {:?} (its chain: {}); set map_frame and camera_frame, or the odometry topic",
                config.camera_frame,
                config.map_frame,
                chain.join(" → ")
            )));
        }
        let (plan, report) = scan.plan(&config);
        if plan.is_empty() {
            return Err(FrameError::Invalid(format!(
                "{}: no frame could be made: {report}",
                path.display()
            )));
        }
        Ok(Self {
            files,
            config,
            camera,
            grid: scan.grid,
            plan,
            report,
        })
    }

    /// What was matched and skipped.
    pub fn report(&self) -> &BagReport {
        &self.report
    }
}

impl Scan {
    // The error of a topic the bag lacks, listing the ones it has.
    fn missing(&self, topic: &str, what: &str) -> FrameError {
        let have: Vec<String> = self
            .counts
            .iter()
            .map(|(t, (i, n))| format!("{t} ({}, {n})", i.type_name))
            .collect();
        FrameError::Invalid(format!(
            "the bag has no messages on {topic} (the {what}); its topics: {}",
            if have.is_empty() {
                "none".into()
            } else {
                have.join(", ")
            }
        ))
    }

    fn add(&mut self, config: &BagConfig, (info, data): Stored) -> Result<(), FrameError> {
        let topic = info.topic.as_str();
        let slot = self
            .counts
            .entry(info.topic.clone())
            .or_insert_with(|| (info.clone(), 0));
        let n = slot.1;
        slot.1 += 1;
        let want = if topic == config.camera_info {
            types::CAMERA_INFO
        } else if topic == config.depth || topic == config.fo {
            types::IMAGE
        } else if topic == config.features {
            types::FEATURES
        } else if topic == config.grid {
            types::GRID
        } else if topic == config.tf || topic == config.tf_static {
            types::TF
        } else if config.odometry.as_deref() == Some(topic) {
            types::ODOMETRY
        } else {
            return Ok(());
        };
        if n == 0 {
            check_topic(&info, want)?;
        }
        let bad = |e: String| FrameError::Invalid(format!("{topic}, message {}: {e}", n + 1));
        if topic == config.camera_info {
            if self.camera.is_none() {
                let c: messages::CameraInfo = messages::decode(&data).map_err(bad)?;
                self.camera = Some(camera(&c, config.depth_scale).map_err(bad)?);
            }
        } else if topic == config.depth || topic == config.fo {
            let head: messages::ImageHead = messages::decode(&data).map_err(bad)?;
            let (part, ok) = if topic == config.depth {
                (
                    Part::Depth,
                    pixels::DEPTH_ENCODINGS.contains(&head.encoding.as_str()),
                )
            } else {
                (Part::Fo, head.encoding == pixels::FO_ENCODING)
            };
            if !ok {
                let want = match part {
                    Part::Depth => pixels::DEPTH_ENCODINGS.join(", "),
                    _ => pixels::FO_ENCODING.into(),
                };
                return Err(pixels::encoding_error(topic, &head.encoding, &want));
            }
            self.stamps[part as usize].push((head.header.stamp.nanos(), n));
        } else if topic == config.features {
            let s: messages::Stamped = messages::decode(&data).map_err(bad)?;
            self.stamps[Part::Features as usize].push((s.header.stamp.nanos(), n));
        } else if topic == config.grid {
            let g: messages::OccupancyGrid = messages::decode(&data).map_err(bad)?;
            self.grid = Some(grid(&g, config.occupied_thresh).map_err(bad)?);
        } else if topic == config.tf || topic == config.tf_static {
            let m: messages::TfMessage = messages::decode(&data).map_err(bad)?;
            for t in &m.transforms {
                self.tf
                    .insert(
                        &t.header.frame_id,
                        &t.child_frame_id,
                        t.header.stamp.nanos(),
                        tf::isometry(&t.transform),
                        topic == config.tf_static,
                    )
                    .map_err(bad)?;
            }
        } else {
            let o: messages::Odometry = messages::decode(&data).map_err(bad)?;
            self.tf
                .insert(
                    &o.header.frame_id,
                    &o.child_frame_id,
                    o.header.stamp.nanos(),
                    tf::isometry(&o.pose),
                    false,
                )
                .map_err(bad)?;
        }
        Ok(())
    }

    // The frames: each depth image, in stamp order, with its nearest FO
    // image and features and its pose.
    fn plan(&mut self, config: &BagConfig) -> (Vec<Planned>, BagReport) {
        let ns = |ms: f64| (ms * 1e6).round() as i64;
        let (tolerance, max_gap) = (ns(config.tolerance_ms), ns(config.max_tf_gap_ms));
        for s in &mut self.stamps {
            s.sort();
        }
        let [depth, fo, features] = &self.stamps;
        let mut report = BagReport {
            depth_images: depth.len(),
            ..BagReport::default()
        };
        let mut used_fo = vec![false; fo.len()];
        let mut plan = Vec::new();
        for &(t, d) in depth {
            let Some(f) = nearest(fo, t, tolerance) else {
                report.no_fo += 1;
                continue;
            };
            let Some(x) = nearest(features, t, tolerance) else {
                report.no_features += 1;
                continue;
            };
            let Ok(p) = self.tf.lookup(
                &config.map_frame,
                &config.camera_frame,
                t,
                tolerance,
                max_gap,
            ) else {
                report.no_pose += 1;
                continue;
            };
            let q = p.rotation.quaternion();
            let v = p.translation.vector;
            let Some(pose) = Pose::from_f64(t as f64 * 1e-9, v.into(), [q.i, q.j, q.k, q.w]) else {
                report.no_pose += 1;
                continue;
            };
            used_fo[f] = true;
            plan.push(Planned {
                parts: [d, fo[f].1, features[x].1],
                pose,
            });
        }
        report.frames = plan.len();
        report.unused_fo = used_fo.iter().filter(|u| !**u).count();
        (plan, report)
    }
}

// The index in `stamps` (sorted) nearest `t`, within `tolerance`.
fn nearest(stamps: &[(i64, usize)], t: i64, tolerance: i64) -> Option<usize> {
    let i = stamps.partition_point(|(s, _)| *s < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter(|&j| j < stamps.len() && stamps[j].0.abs_diff(t) <= tolerance.unsigned_abs())
        .min_by_key(|&j| stamps[j].0.abs_diff(t))
}

fn check_topic(info: &TopicInfo, want: &str) -> Result<(), FrameError> {
    if info.encoding != "cdr" {
        return Err(FrameError::Invalid(format!(
            "{}: message encoding {:?}, expected cdr (a ROS 2 bag)",
            info.topic, info.encoding
        )));
    }
    if info.type_name != want {
        return Err(FrameError::Invalid(format!(
            "{}: type {:?}, expected {want}",
            info.topic, info.type_name
        )));
    }
    Ok(())
}

fn camera(c: &messages::CameraInfo, depth_scale: f32) -> Result<Camera, String> {
    let camera = Camera {
        fx: c.k[0] as f32,
        fy: c.k[4] as f32,
        cx: c.k[2] as f32,
        cy: c.k[5] as f32,
        width: c.width,
        height: c.height,
        depth_scale,
    };
    camera.validate().map_err(|e| e.to_string())?;
    Ok(camera)
}

fn grid(g: &messages::OccupancyGrid<'_>, occupied_thresh: f32) -> Result<OccupancyGrid, String> {
    let info = &g.info;
    let (width, height) = (info.width as usize, info.height as usize);
    let r = &info.origin.rotation;
    if !(info.resolution.is_finite() && info.resolution > 0.0) || (r.x, r.y, r.z) != (0.0, 0.0, 0.0)
    {
        return Err("the grid's resolution must be positive and its origin unrotated".into());
    }
    if g.data.len() != width * height {
        return Err(format!(
            "{} cells for a {width}×{height} grid",
            g.data.len()
        ));
    }
    Ok(OccupancyGrid {
        resolution: info.resolution,
        origin: [
            info.origin.translation.x as f32,
            info.origin.translation.y as f32,
        ],
        width,
        height,
        occupied: g
            .data
            .iter()
            .map(|&v| f32::from(v as i8) / 100.0 > occupied_thresh)
            .collect(),
    })
}

impl FrameSource for Bag {
    fn camera(&self) -> Camera {
        self.camera
    }
    fn grid(&self) -> Option<&OccupancyGrid> {
        self.grid.as_ref()
    }
    fn len(&self) -> usize {
        self.plan.len()
    }
    fn frames(&self, dim: usize) -> Box<dyn Iterator<Item = Result<Frame, FrameError>> + '_> {
        let mut wanted: [HashMap<usize, usize>; 3] = Default::default();
        for p in &self.plan {
            for (k, &n) in p.parts.iter().enumerate() {
                *wanted[k].entry(n).or_default() += 1;
            }
        }
        Box::new(BagFrames {
            bag: self,
            dim,
            messages: Box::new(storage::messages(&self.files)),
            seen: [0; 3],
            wanted,
            pending: Default::default(),
            next: 0,
        })
    }
}

// The second pass: the planned frames in order, from the messages as they
// stream by.
struct BagFrames<'a> {
    bag: &'a Bag,
    dim: usize,
    messages: Box<dyn Iterator<Item = Result<Stored, FrameError>> + 'a>,
    // Messages read so far on each part's topic.
    seen: [usize; 3],
    // How many planned frames still use each message.
    wanted: [HashMap<usize, usize>; 3],
    pending: [HashMap<usize, Vec<u8>>; 3],
    next: usize,
}

impl BagFrames<'_> {
    fn part(&self, topic: &str) -> Option<Part> {
        let c = &self.bag.config;
        [
            (&c.depth, Part::Depth),
            (&c.fo, Part::Fo),
            (&c.features, Part::Features),
        ]
        .into_iter()
        .find(|(t, _)| t.as_str() == topic)
        .map(|(_, p)| p)
    }

    // Takes planned frame `i`'s part `k` (a copy while a later frame uses it).
    fn take(&mut self, k: usize, n: usize) -> Vec<u8> {
        let left = self.wanted[k].get_mut(&n).map_or(0, |u| {
            *u -= 1;
            *u
        });
        if left == 0 {
            self.pending[k].remove(&n).unwrap_or_default()
        } else {
            self.pending[k].get(&n).cloned().unwrap_or_default()
        }
    }

    fn build(&mut self, i: usize) -> Result<Frame, FrameError> {
        let planned = self.bag.plan[i].clone();
        let [d, f, x] = planned.parts;
        let (depth, fo, features) = (self.take(0, d), self.take(1, f), self.take(2, x));
        let c = &self.bag.config;
        let camera = &self.bag.camera;
        let bad = |topic: &str, e: String| FrameError::Invalid(format!("{topic}: frame {i}: {e}"));
        let image: messages::Image = messages::decode(&depth).map_err(|e| bad(&c.depth, e))?;
        let depth = pixels::depth(&image, camera, &c.depth)?;
        let image: messages::Image = messages::decode(&fo).map_err(|e| bad(&c.fo, e))?;
        let fo = pixels::fo(&image, camera, &c.fo)?;
        let feats: messages::InstanceFeatures =
            messages::decode(&features).map_err(|e| bad(&c.features, e))?;
        if feats.dim as usize != self.dim || !feats.data.len().is_multiple_of(self.dim.max(1)) {
            return Err(bad(
                &c.features,
                format!(
                    "{} floats of dim {}, the team's features have {} floats",
                    feats.data.len(),
                    feats.dim,
                    self.dim
                ),
            ));
        }
        super::images::check_finite(&feats.data).map_err(|e| bad(&c.features, e.to_string()))?;
        Frame {
            index: i,
            pose: planned.pose,
            depth,
            fo,
            features: feats.data,
        }
        .checked(self.dim)
    }
}

impl Iterator for BagFrames<'_> {
    type Item = Result<Frame, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        let i = self.next;
        let parts = self.bag.plan.get(i)?.parts;
        while (0..3).any(|k| !self.pending[k].contains_key(&parts[k])) {
            let (info, data) = match self.messages.next() {
                Some(Ok(m)) => m,
                Some(Err(e)) => {
                    self.next = usize::MAX;
                    return Some(Err(e));
                }
                None => {
                    self.next = usize::MAX;
                    return Some(Err(FrameError::Invalid(format!(
                        "frame {i}: the bag ended before its images (did it change since it was opened?)"
                    ))));
                }
            };
            let Some(part) = self.part(&info.topic) else {
                continue;
            };
            let k = part as usize;
            let n = self.seen[k];
            self.seen[k] += 1;
            if self.wanted[k].contains_key(&n) {
                self.pending[k].insert(n, data);
            }
        }
        self.next += 1;
        Some(self.build(i))
    }
}

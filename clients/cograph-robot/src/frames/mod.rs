//! The input format: what a robot records, as files in one folder.
//!
//! ```text
//! DIR/camera.json                  Camera (fx, fy, cx, cy, width, height, depth_scale)
//! DIR/poses.txt                    one TUM pose per frame, in frame order
//! DIR/map.yaml, DIR/map.pgm        the 2-D occupancy grid (ROS map_server)
//! DIR/frames/NNNNNN.depth.png      16-bit depth, depth_scale metres per unit, 0 = none
//! DIR/frames/NNNNNN.fo.png         FO image: label index (R, G) and instance (B)
//! DIR/frames/NNNNNN.features.f32   per-instance features, row i for instance i
//! ```
//!
//! - [`camera`]: [`Camera`]; [`poses`]: [`Pose`] and `poses.txt`;
//! - [`images`]: the PNG and feature files; [`occupancy`]: [`OccupancyGrid`];
//! - [`bag`]: the same run read from a ROS 2 bag (rosbag2, MCAP storage);
//! - [`FrameSource`]: a folder or a bag, as the builder reads them.

pub mod bag;
pub mod camera;
pub mod images;
pub mod occupancy;
pub mod poses;

use std::path::{Path, PathBuf};

pub use camera::Camera;
pub use images::FoPixel;
pub use occupancy::OccupancyGrid;
pub use poses::Pose;

/// Why a frame folder cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A file's content is wrong.
    #[error("{0}")]
    Invalid(String),
}

/// One frame as recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Its index.
    pub index: usize,
    /// Camera pose.
    pub pose: Pose,
    /// Depth, in camera units, row-major.
    pub depth: Vec<u16>,
    /// FO pixels, row-major.
    pub fo: Vec<FoPixel>,
    /// Per-instance features: row i (of `dim` floats) for instance i.
    pub features: Vec<f32>,
}

fn read(path: &Path) -> Result<Vec<u8>, FrameError> {
    std::fs::read(path).map_err(|source| FrameError::Io {
        path: path.to_owned(),
        source,
    })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), FrameError> {
    std::fs::write(path, bytes).map_err(|source| FrameError::Io {
        path: path.to_owned(),
        source,
    })
}

fn text(path: &Path) -> Result<String, FrameError> {
    String::from_utf8(read(path)?)
        .map_err(|_| FrameError::Invalid(format!("{}: not UTF-8", path.display())))
}

/// A folder of recorded frames, opened.
#[derive(Clone, Debug)]
pub struct FrameSet {
    dir: PathBuf,
    /// The camera.
    pub camera: Camera,
    /// One pose per frame.
    pub poses: Vec<Pose>,
    /// The occupancy grid, when the folder has one.
    pub grid: Option<OccupancyGrid>,
}

impl FrameSet {
    /// Opens `dir`: reads and checks `camera.json`, `poses.txt` and the map.
    pub fn open(dir: &Path) -> Result<Self, FrameError> {
        let camera: Camera = serde_json::from_str(&text(&dir.join("camera.json"))?)
            .map_err(|e| FrameError::Invalid(format!("camera.json: {e}")))?;
        camera.validate()?;
        let poses = poses::parse_poses(&text(&dir.join("poses.txt"))?)?;
        let yaml = dir.join("map.yaml");
        let grid = if yaml.exists() {
            let meta = occupancy::MapYaml::parse(&text(&yaml)?)?;
            Some(OccupancyGrid::from_meta(
                &meta,
                &read(&dir.join(&meta.image))?,
            )?)
        } else {
            None
        };
        Ok(Self {
            dir: dir.to_owned(),
            camera,
            poses,
            grid,
        })
    }

    /// Number of frames (one per pose).
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there is no frame.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Reads frame `i`, with features of `dim` floats.
    pub fn frame(&self, i: usize, dim: usize) -> Result<Frame, FrameError> {
        let pose = *self
            .poses
            .get(i)
            .ok_or_else(|| FrameError::Invalid(format!("no frame {i}")))?;
        let size = (self.camera.width, self.camera.height);
        let base = self.dir.join("frames").join(format!("{i:06}"));
        let with = |ext: &str| base.with_extension(ext);
        let depth = images::decode_depth(&read(&with("depth.png"))?, size)?;
        let fo = images::decode_fo(&read(&with("fo.png"))?, size)?;
        let features = images::decode_features(&read(&with("features.f32"))?, dim)?;
        Frame {
            index: i,
            pose,
            depth,
            fo,
            features,
        }
        .checked(dim)
    }
}

impl Frame {
    /// The frame, once every instance of its FO image has a feature row.
    pub fn checked(self, dim: usize) -> Result<Self, FrameError> {
        let rows = self.features.len() / dim.max(1);
        if let Some(p) = self.fo.iter().find(|p| p.instance as usize >= rows) {
            return Err(FrameError::Invalid(format!(
                "frame {}: instance {} has no feature row ({rows} rows)",
                self.index, p.instance
            )));
        }
        Ok(self)
    }
}

/// Where a run's frames come from: a frame folder ([`FrameSet`]) or a
/// ROS 2 bag ([`bag::Bag`]); the builder reads either the same way.
pub trait FrameSource {
    /// The camera.
    fn camera(&self) -> Camera;
    /// The occupancy grid, when the run has one.
    fn grid(&self) -> Option<&OccupancyGrid>;
    /// Number of frames.
    fn len(&self) -> usize;
    /// Whether there is no frame.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The frames in order, with features of `dim` floats.
    fn frames(&self, dim: usize) -> Box<dyn Iterator<Item = Result<Frame, FrameError>> + '_>;
}

impl FrameSource for FrameSet {
    fn camera(&self) -> Camera {
        self.camera
    }
    fn grid(&self) -> Option<&OccupancyGrid> {
        self.grid.as_ref()
    }
    fn len(&self) -> usize {
        self.poses.len()
    }
    fn frames(&self, dim: usize) -> Box<dyn Iterator<Item = Result<Frame, FrameError>> + '_> {
        Box::new((0..self.poses.len()).map(move |i| self.frame(i, dim)))
    }
}

/// Writes a frame folder (the renderer's output).
#[derive(Debug)]
pub struct FrameWriter {
    dir: PathBuf,
    camera: Camera,
    poses: Vec<Pose>,
}

impl FrameWriter {
    /// Creates `dir` and its `frames/` and writes `camera.json`.
    pub fn create(dir: &Path, camera: Camera) -> Result<Self, FrameError> {
        let frames = dir.join("frames");
        std::fs::create_dir_all(&frames).map_err(|source| FrameError::Io {
            path: frames.clone(),
            source,
        })?;
        // A plain struct serialises.
        let json = serde_json::to_string_pretty(&camera).expect("camera serialises");
        write(&dir.join("camera.json"), json.as_bytes())?;
        Ok(Self {
            dir: dir.to_owned(),
            camera,
            poses: Vec::new(),
        })
    }

    /// Writes the next frame.
    pub fn push(&mut self, frame: &Frame) -> Result<(), FrameError> {
        let i = self.poses.len();
        let base = self.dir.join("frames").join(format!("{i:06}"));
        let (w, h) = (self.camera.width, self.camera.height);
        write(
            &base.with_extension("depth.png"),
            &images::encode_depth(w, h, &frame.depth),
        )?;
        write(
            &base.with_extension("fo.png"),
            &images::encode_fo(w, h, &frame.fo),
        )?;
        write(
            &base.with_extension("features.f32"),
            &images::encode_features(&frame.features),
        )?;
        self.poses.push(frame.pose);
        Ok(())
    }

    /// Writes `poses.txt` and the occupancy grid.
    pub fn finish(self, grid: &OccupancyGrid) -> Result<(), FrameError> {
        let mut poses = String::from("# timestamp tx ty tz qx qy qz qw\n");
        for p in &self.poses {
            poses.push_str(&p.to_line());
            poses.push('\n');
        }
        write(&self.dir.join("poses.txt"), poses.as_bytes())?;
        let (yaml, pgm) = grid.to_files("map.pgm");
        write(&self.dir.join("map.yaml"), yaml.as_bytes())?;
        write(&self.dir.join("map.pgm"), &pgm)
    }
}

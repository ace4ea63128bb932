//! The synthetic renderer behind `cogctl frames render`: a house of the
//! scenario simulator (rooms, box-shaped objects) with walls and doors, a
//! robot that stops at four spots per room of its route and turns a full
//! circle at each, and for every view the input format: depth by ray
//! casting, the FO image, and per-instance features from description rows
//! of each object's class (the robot's own rows: different robots, different
//! views). A [`NoiseModel`] damages each view the way real sensors, SLAM
//! and segmenters do (clean by default). The ground truth (objects, walls,
//! the robot's frame, how often each object was seen) goes alongside.
//!
//! - [`scene`]: [`Scene`], the boxes and the ray cast;
//! - [`noise`]: [`NoiseModel`] and [`Damage`], the error model.

pub mod noise;
pub mod scene;

use std::path::Path;

use cograph_core::merge::Transform;
use cograph_core::simulation::robots::{gaussian, route, view_rows};
use cograph_core::simulation::{House, SimConfig, SimObject};
use cograph_core::table::EmbeddingTable;
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use noise::{Damage, Detection, Labelling, NoiseModel};
pub use scene::{Scene, Wall};

use crate::frames::{Camera, FoPixel, Frame, FrameError, FrameWriter, OccupancyGrid, Pose};

/// What to render.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Seed of the house (shared by every robot of one house).
    pub seed: u64,
    /// Which robot's run (0 explores the first rooms).
    pub robot: usize,
    /// Robots sharing the house (their routes overlap as in `cogctl sim`).
    pub robots: usize,
    /// Rooms each robot explores.
    pub rooms_per_robot: usize,
    /// Rooms neighbouring robots share.
    pub overlap_rooms: usize,
    /// Image width and height, pixels.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// Views per full turn at each spot.
    pub views_per_turn: usize,
    /// Camera height above the floor, metres.
    pub camera_height: f32,
    /// How the sensor, the SLAM and the segmenter err ([`NoiseModel`]).
    pub noise: NoiseModel,
    /// Beyond this range (metres) depth reads 0.
    pub max_range: f32,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            robot: 0,
            robots: 2,
            rooms_per_robot: 3,
            overlap_rooms: 1,
            width: 640,
            height: 480,
            views_per_turn: 16,
            camera_height: 1.2,
            noise: NoiseModel::clean(),
            max_range: 8.0,
        }
    }
}

impl RenderConfig {
    /// The simulator configuration whose house this renders.
    pub fn sim(&self) -> SimConfig {
        SimConfig {
            seed: self.seed,
            robots: self.robots.max(1),
            rooms_per_robot: self.rooms_per_robot,
            overlap_rooms: self.overlap_rooms,
            // One whole house, with no detector errors: the renderer makes
            // its own observations.
            miss_rate: 0.0,
            false_rate: 0.0,
            confusion_rate: 0.0,
            ..SimConfig::default()
        }
    }
}

/// One object in the truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthObject {
    /// The object (world frame).
    #[serde(flatten)]
    pub object: SimObject,
    /// Its centre in the robot's map frame.
    pub local_position: [f32; 3],
    /// Frames in which at least `SEEN_PIXELS` of its pixels showed.
    pub frames_seen: usize,
}

/// What was rendered, in truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RenderTruth {
    /// What was asked for.
    pub config: RenderConfig,
    /// The robot's map frame in the world: `p_world = frame.apply(p_local)`.
    pub frame: Transform,
    /// Rooms it visited.
    pub rooms: Vec<usize>,
    /// Every object of the house.
    pub objects: Vec<TruthObject>,
    /// Walls, world frame.
    pub walls: Vec<Wall>,
    /// Frames written.
    pub frames: usize,
}

/// Pixels an object must show in a frame to count as seen there.
pub const SEEN_PIXELS: usize = 50;

/// The shared robot frame of run `config.robot`: where its SLAM started.
fn robot_frame(config: &RenderConfig, house: &House, rooms: &[usize]) -> Transform {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ (0x5eed_0000 + config.robot as u64));
    let start = rooms.first().map_or([0.0; 2], |&i| {
        let r = &house.rooms[i];
        [r.origin[0] + r.size[0] / 2.0, r.origin[1] + r.size[1] / 2.0]
    });
    Transform {
        yaw: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
        translation: [
            start[0] + rng.random_range(-1.0..1.0),
            start[1] + rng.random_range(-1.0..1.0),
            0.0,
        ],
    }
}

/// Renders robot `config.robot`'s run through house `config.seed` into
/// `out` (the input format plus `truth.json`); `progress` is called after
/// each frame with (done, total).
pub fn render(
    table: &EmbeddingTable,
    config: &RenderConfig,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<RenderTruth, FrameError> {
    let sim = config.sim();
    let mut house_rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut house = House::generate(table, &sim, &mut house_rng);
    // The simulator's boxes (up to 1.2 m a side, centres 0.8 m apart) may
    // overlap, which solid objects cannot: shrink them into 0.2 to 0.5 m.
    for o in &mut house.objects {
        o.size = o.size.map(|s| 0.2 + (s - 0.2).clamp(0.0, 1.0) * 0.3);
    }
    let rooms: Vec<usize> = route(&sim, &house, config.robot)
        .into_iter()
        .map(|(r, _)| r)
        .collect();
    let frame = robot_frame(config, &house, &rooms);
    let scene = Scene::of(&house);
    let camera = Camera::scaled(config.width, config.height);
    camera.validate()?;
    let views = view_rows(table, config.robot, config.robots.max(1));
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed.wrapping_mul(31) + config.robot as u64);
    // The error model draws from its own stream, so a clean run renders
    // the same views whatever the model's parameters would have drawn.
    let mut noise_rng =
        ChaCha8Rng::seed_from_u64(config.seed ^ (0x015e_0000 + config.robot as u64));
    config.noise.validate().map_err(FrameError::Invalid)?;
    let mut damage = Damage::new(&config.noise, table, &views, &camera);
    let mut writer = FrameWriter::create(out, camera)?;
    let mut seen = vec![0usize; house.objects.len()];
    // Spots: four per room, a quarter and three quarters along, a third and
    // two thirds across, so most objects are seen from several sides.
    let spots: Vec<[f32; 2]> = rooms
        .iter()
        .flat_map(|&i| {
            let r = &house.rooms[i];
            [
                (0.25, 1.0 / 3.0),
                (0.75, 1.0 / 3.0),
                (0.75, 2.0 / 3.0),
                (0.25, 2.0 / 3.0),
            ]
            .map(|(fx, fy)| [r.origin[0] + fx * r.size[0], r.origin[1] + fy * r.size[1]])
        })
        .collect();
    let total = spots.len() * config.views_per_turn;
    let mut drift = [0.0f32; 3];
    let mut index = 0;
    for spot in &spots {
        for k in 0..config.views_per_turn {
            let heading = k as f32 * std::f32::consts::TAU / config.views_per_turn as f32;
            let world = [spot[0], spot[1], config.camera_height];
            let view = View {
                table,
                scene: &scene,
                house: &house,
                camera: &camera,
                config,
                views: &views,
            };
            let mut labelling = view.render(world, heading, &mut rng, &mut seen);
            if !damage.is_clean() {
                let pose = Pose::looking(0.0, world, heading);
                damage.apply(&mut labelling, &camera, &pose, &mut noise_rng);
            }
            let (depth, fo, features) = encode(&labelling, &camera, table.dim);
            for d in &mut drift[..2] {
                *d += gaussian(&mut rng) * config.noise.pose_drift;
            }
            let local = frame.inverse().apply(world);
            let recorded = [local[0] + drift[0], local[1] + drift[1], local[2]];
            let pose = Pose::looking(index as f64 / 10.0, recorded, heading - frame.yaw);
            writer.push(&Frame {
                index,
                pose,
                depth,
                fo,
                features,
            })?;
            index += 1;
            progress(index, total);
        }
    }
    writer.finish(&grid_of(&scene.walls, &frame))?;
    let objects = house
        .objects
        .iter()
        .zip(&seen)
        .map(|(o, &frames_seen)| TruthObject {
            object: o.clone(),
            local_position: frame.inverse().apply(o.position),
            frames_seen,
        })
        .collect();
    let truth = RenderTruth {
        config: config.clone(),
        frame,
        rooms,
        objects,
        walls: scene.walls.clone(),
        frames: index,
    };
    let json = serde_json::to_string_pretty(&truth).expect("truth serialises");
    std::fs::write(out.join("truth.json"), json).map_err(|source| FrameError::Io {
        path: out.join("truth.json"),
        source,
    })?;
    Ok(truth)
}

// Everything one view needs but the camera's place.
struct View<'a> {
    table: &'a EmbeddingTable,
    scene: &'a Scene,
    house: &'a House,
    camera: &'a Camera,
    config: &'a RenderConfig,
    // The robot's description rows per class.
    views: &'a [Vec<usize>],
}

impl View<'_> {
    // The perfect view from `origin` along `heading`: depth (with the
    // linear depth noise), one instance per object shown, each with a
    // feature row of its class; counts the objects seen into `seen`.
    fn render(
        &self,
        origin: [f32; 3],
        heading: f32,
        rng: &mut ChaCha8Rng,
        seen: &mut [usize],
    ) -> Labelling {
        let (scene, house, camera, config) = (self.scene, self.house, self.camera, self.config);
        let pose = Pose::looking(0.0, origin, heading);
        let rot = pose.matrix();
        let forward = [heading.cos(), heading.sin()];
        let boxes = scene.candidates(origin, forward, config.max_range + 2.0);
        let (w, h) = (camera.width as usize, camera.height as usize);
        // Rows in two halves on two threads: the cast dominates the run.
        let cast_rows = |rows: std::ops::Range<usize>| {
            let mut hits = Vec::with_capacity(rows.len() * w);
            for v in rows {
                for u in 0..w {
                    let d = [
                        (u as f32 - camera.cx) / camera.fx,
                        (v as f32 - camera.cy) / camera.fy,
                        1.0,
                    ];
                    let dw = rot * nalgebra::Vector3::from(d);
                    hits.push(scene.cast(origin, [dw.x, dw.y, dw.z], &boxes));
                }
            }
            hits
        };
        let (top, bottom) = std::thread::scope(|s| {
            let a = s.spawn(|| cast_rows(0..h / 2));
            let b = cast_rows(h / 2..h);
            (a.join().expect("render thread"), b)
        });
        let hits: Vec<_> = top.into_iter().chain(bottom).collect();
        let mut instance_of: Vec<u8> = vec![0; house.objects.len()];
        let mut order: Vec<usize> = Vec::new();
        let mut pixels = vec![0usize; house.objects.len()];
        let mut view = Labelling {
            width: w,
            height: h,
            depth: vec![0.0; w * h],
            instance: vec![0; w * h],
            detections: Vec::new(),
        };
        for (i, hit) in hits.iter().enumerate() {
            let Some(hit) = hit else { continue };
            let z = hit.t * (1.0 + gaussian(rng) * config.noise.depth_noise);
            if z <= 0.0 || z > config.max_range {
                continue;
            }
            view.depth[i] = z;
            if let Some(o) = hit.object {
                if instance_of[o] == 0 && order.len() < 255 {
                    order.push(o);
                    instance_of[o] = order.len() as u8;
                }
                if instance_of[o] != 0 {
                    pixels[o] += 1;
                    view.instance[i] = instance_of[o];
                }
            }
        }
        let dim = self.table.dim;
        for &o in &order {
            if pixels[o] >= SEEN_PIXELS {
                seen[o] += 1;
            }
            let class = house.objects[o].class;
            let feature = match self.views[class].choose(rng) {
                Some(&row) => self.table.embedding(row).to_vec(),
                None => vec![0.0; dim],
            };
            view.detections.push(Detection {
                label: class as u16,
                feature,
                object: Some(o),
            });
        }
        view
    }
}

// A view in the input format: depth in camera units, FO pixels, and the
// feature rows (row 0, no object, stays zero; row k is instance k's).
fn encode(view: &Labelling, camera: &Camera, dim: usize) -> (Vec<u16>, Vec<FoPixel>, Vec<f32>) {
    let depth = view
        .depth
        .iter()
        .map(|&z| (z / camera.depth_scale).round().min(u16::MAX as f32) as u16)
        .collect();
    let fo = view
        .instance
        .iter()
        .map(|&k| match k {
            0 => FoPixel::default(),
            k => FoPixel {
                label: view.detections[k as usize - 1].label,
                instance: k,
            },
        })
        .collect();
    let mut features = vec![0.0f32; (view.detections.len() + 1) * dim];
    for (k, d) in view.detections.iter().enumerate() {
        if d.feature.len() == dim {
            features[(k + 1) * dim..(k + 2) * dim].copy_from_slice(&d.feature);
        }
    }
    (depth, fo, features)
}

// The walls rasterised into a grid of the robot's map frame (5 cm cells),
// covering the house with a margin.
fn grid_of(walls: &[Wall], frame: &Transform) -> OccupancyGrid {
    let to_local = frame.inverse();
    let corners: Vec<[f32; 3]> = walls
        .iter()
        .flat_map(|w| {
            [
                [w.min[0], w.min[1], 0.0],
                [w.max[0], w.min[1], 0.0],
                [w.min[0], w.max[1], 0.0],
                [w.max[0], w.max[1], 0.0],
            ]
        })
        .map(|p| to_local.apply(p))
        .collect();
    let lo = [0, 1].map(|j| corners.iter().map(|c| c[j]).fold(f32::INFINITY, f32::min) - 1.0);
    let hi = [0, 1].map(|j| {
        corners
            .iter()
            .map(|c| c[j])
            .fold(f32::NEG_INFINITY, f32::max)
            + 1.0
    });
    let mut grid = OccupancyGrid::empty(lo, hi, 0.05);
    for cy in 0..grid.height {
        for cx in 0..grid.width {
            let local = [
                grid.origin[0] + (cx as f32 + 0.5) * grid.resolution,
                grid.origin[1] + (cy as f32 + 0.5) * grid.resolution,
                0.0,
            ];
            let p = frame.apply(local);
            if walls.iter().any(|w| {
                p[0] >= w.min[0] && p[0] <= w.max[0] && p[1] >= w.min[1] && p[1] <= w.max[1]
            }) {
                grid.occupied[cy * grid.width + cx] = true;
            }
        }
    }
    grid
}

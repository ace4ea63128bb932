//! [`GraphBuilder`]: a COGraph from RGB-D frames and instance segmentation
//! (the paper's Sec. III-B).
//!
//! Each frame's instances are back-projected with depth, intrinsics and pose
//! into voxels of the robot's map frame. An instance joins the object of its
//! label whose voxels it overlaps most (the paper: point clouds of adjacent
//! frames with one label merge when their overlap exceeds a threshold), or
//! starts a new one; objects of one label that grow into each other are
//! merged. A node is an object's voxel box (centre and size), its label, and
//! the unit mean of its instances' features. Edges join nodes closer than a
//! threshold with no occupied cell of the occupancy grid between them, so no
//! edge crosses a wall. Objects hold voxels, not points: memory grows with
//! the surface mapped, not with the frames seen. Every depth point also marks
//! the floor-plan square it falls in: the cells the robot observed go out in
//! its deltas, the merge's negative evidence.
//!
//! - [`coverage`]: [`Coverage`], the cells observed so far.
//! - [`object`]: [`MapObject`], one object's voxels and feature sum.
//! - [`deltas`]: [`DeltaTracker`], what changed since the last delta.
//! - [`stream`]: [`stream_deltas`], a frame folder into deltas every N frames.

pub mod coverage;
pub mod deltas;
pub mod object;
pub mod stream;

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use cograph_core::graph::{Edge, Feature, Node, NodeId};
use serde::{Deserialize, Serialize};

pub use coverage::Coverage;
pub use deltas::DeltaTracker;
pub use object::{MapObject, Voxel};
pub use stream::{StreamError, StreamOptions, StreamStats, stream_deltas};

use crate::frames::{Camera, Frame, FrameError, OccupancyGrid};

/// Parameters of the builder. Distances in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BuilderConfig {
    /// Voxel edge.
    pub voxel: f32,
    /// Every `pixel_stride`-th pixel along each axis is back-projected.
    pub pixel_stride: usize,
    /// Sampled pixels an instance needs to count (smaller ones are slivers).
    pub min_samples: usize,
    /// Depths beyond this are ignored (the sensor's range).
    pub max_depth: f32,
    /// An instance joins an object when this fraction of its coarse voxels
    /// are the object's.
    pub overlap: f32,
    /// Two objects of one label merge when this fraction of the smaller's
    /// coarse voxels are the other's.
    pub merge_overlap: f32,
    /// Nodes closer than this are joined by an edge (unless a wall is between).
    pub edge_distance: f32,
}

impl Default for BuilderConfig {
    fn default() -> Self {
        Self {
            voxel: 0.05,
            pixel_stride: 2,
            min_samples: 12,
            max_depth: 8.0,
            overlap: 0.15,
            merge_overlap: 0.3,
            edge_distance: 2.5,
        }
    }
}

/// What one frame did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Instances large enough to use.
    pub instances: usize,
    /// Objects it started.
    pub created: usize,
}

/// Builds one robot's COGraph, frame by frame.
#[derive(Clone, Debug)]
pub struct GraphBuilder {
    config: BuilderConfig,
    camera: Camera,
    dim: usize,
    labels: Vec<String>,
    grid: Option<OccupancyGrid>,
    objects: BTreeMap<NodeId, MapObject>,
    next_id: NodeId,
    coverage: Coverage,
}

// One instance of one frame, while its pixels are gathered.
#[derive(Default)]
struct Instance {
    label: u16,
    voxels: HashSet<Voxel>,
    samples: usize,
}

impl GraphBuilder {
    /// A builder for frames of `camera` with `dim`-float features, labels
    /// indexing `labels`, edges checked against `grid` when given.
    pub fn new(
        config: BuilderConfig,
        camera: Camera,
        dim: usize,
        labels: Vec<String>,
        grid: Option<OccupancyGrid>,
    ) -> Self {
        Self {
            config,
            camera,
            dim,
            labels,
            grid,
            objects: BTreeMap::new(),
            next_id: 1,
            coverage: Coverage::default(),
        }
    }

    /// The objects, by node id.
    pub fn objects(&self) -> &BTreeMap<NodeId, MapObject> {
        &self.objects
    }

    /// The cells of the map frame observed so far ([`Coverage`]).
    pub fn explored(&self) -> BTreeSet<[i32; 2]> {
        self.coverage.observed()
    }

    /// Adds one frame's instances to the map.
    pub fn add_frame(&mut self, frame: &Frame) -> Result<FrameStats, FrameError> {
        let cam = &self.camera;
        if frame.depth.len() != cam.pixels() || frame.fo.len() != cam.pixels() {
            return Err(FrameError::Invalid(format!(
                "frame {}: image sizes differ from the camera's",
                frame.index
            )));
        }
        let rot = frame.pose.matrix();
        let t = frame.pose.translation;
        let inv_voxel = 1.0 / self.config.voxel;
        let stride = self.config.pixel_stride.max(1);
        let mut instances: HashMap<u8, Instance> = HashMap::new();
        let mut seen = Coverage::default();
        let (w, h) = (cam.width as usize, cam.height as usize);
        for v in (0..h).step_by(stride) {
            for u in (0..w).step_by(stride) {
                let i = v * w + u;
                let px = frame.fo[i];
                let d = frame.depth[i];
                if d == 0 {
                    continue;
                }
                let z = d as f32 * cam.depth_scale;
                if z > self.config.max_depth {
                    continue;
                }
                let c = cam.back_project(u as f32, v as f32, z);
                let p = rot * nalgebra::Vector3::from(c) + t;
                // Background too: floor and walls are what was observed.
                // Near points only: far off, an object the segmenter missed
                // would read as empty floor.
                if z <= coverage::MAX_RANGE_M {
                    seen.mark(p.x, p.y);
                }
                if px.instance == 0 {
                    continue;
                }
                let vox = [p.x, p.y, p.z].map(|x| (x * inv_voxel).floor() as i32);
                let inst = instances.entry(px.instance).or_insert_with(|| Instance {
                    label: px.label,
                    ..Instance::default()
                });
                inst.voxels.insert(vox);
                inst.samples += 1;
            }
        }
        self.coverage.merge(seen);
        let mut stats = FrameStats::default();
        let mut ordered: Vec<(u8, Instance)> = instances.into_iter().collect();
        ordered.sort_by_key(|(k, _)| *k);
        for (k, inst) in ordered {
            if inst.samples < self.config.min_samples {
                continue;
            }
            if inst.label as usize >= self.labels.len() {
                return Err(FrameError::Invalid(format!(
                    "frame {}: label index {} is not in the vocabulary ({} labels)",
                    frame.index,
                    inst.label,
                    self.labels.len()
                )));
            }
            let row = k as usize * self.dim;
            let Some(f) = frame.features.get(row..row + self.dim) else {
                return Err(FrameError::Invalid(format!(
                    "frame {}: no feature row for instance {k}",
                    frame.index
                )));
            };
            let mut feature = f.to_vec();
            cograph_core::vector::normalize(&mut feature);
            stats.instances += 1;
            if self.associate(inst, &feature) {
                stats.created += 1;
            }
        }
        Ok(stats)
    }

    // Joins the instance to its best-overlapping object of its label, or
    // starts one; true when it started one.
    fn associate(&mut self, inst: Instance, feature: &[f32]) -> bool {
        let coarse: HashSet<Voxel> = inst.voxels.iter().map(|&v| object::coarse(v)).collect();
        let mut min = [i32::MAX; 3];
        let mut max = [i32::MIN; 3];
        for v in &inst.voxels {
            for j in 0..3 {
                min[j] = min[j].min(v[j]);
                max[j] = max[j].max(v[j]);
            }
        }
        let best = self
            .objects
            .iter()
            .filter(|(_, o)| o.label == inst.label && o.near(min, max, 2))
            .map(|(&id, o)| (o.overlap(&coarse), id))
            .filter(|&(ov, _)| ov >= self.config.overlap)
            .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        match best {
            Some((_, id)) => {
                if let Some(o) = self.objects.get_mut(&id) {
                    o.absorb(inst.voxels, feature);
                }
                false
            }
            None => {
                let id = self.next_id;
                self.next_id += 1;
                self.objects
                    .insert(id, MapObject::new(inst.label, inst.voxels, feature));
                true
            }
        }
    }

    /// Merges objects of one label that grew into each other (the later
    /// into the earlier, so node ids stay); returns the ids merged away.
    pub fn consolidate(&mut self) -> Vec<NodeId> {
        let mut gone = Vec::new();
        let ids: Vec<NodeId> = self.objects.keys().copied().collect();
        for (x, &a) in ids.iter().enumerate() {
            if gone.contains(&a) {
                continue;
            }
            for &b in &ids[x + 1..] {
                if gone.contains(&b) {
                    continue;
                }
                let (Some(oa), Some(ob)) = (self.objects.get(&a), self.objects.get(&b)) else {
                    continue;
                };
                if oa.label != ob.label || !oa.near(ob.min, ob.max, 1) {
                    continue;
                }
                let (small, big) = if oa.coarse.len() <= ob.coarse.len() {
                    (oa, ob)
                } else {
                    (ob, oa)
                };
                if big.overlap(&small.coarse) >= self.config.merge_overlap
                    && let Some(taken) = self.objects.remove(&b)
                    && let Some(keep) = self.objects.get_mut(&a)
                {
                    keep.merge(taken);
                    gone.push(b);
                }
            }
        }
        gone
    }

    /// The graph's nodes now, in id order.
    pub fn nodes(&self) -> Vec<Node> {
        self.objects
            .iter()
            .map(|(&id, o)| {
                let (position, size) = o.bounds(self.config.voxel);
                Node {
                    id,
                    position,
                    size,
                    label: self.labels[o.label as usize].clone(),
                    feature: Feature::Dense(o.feature()),
                }
            })
            .collect()
    }

    /// Edges between nodes closer than `edge_distance` with no occupied cell
    /// between their centres.
    pub fn edges(&self, nodes: &[Node]) -> BTreeSet<Edge> {
        let d2 = self.config.edge_distance * self.config.edge_distance;
        let mut out = BTreeSet::new();
        for (x, a) in nodes.iter().enumerate() {
            for b in &nodes[x + 1..] {
                let e2: f32 = (0..3)
                    .map(|j| (a.position[j] - b.position[j]).powi(2))
                    .sum();
                if e2 >= d2 {
                    continue;
                }
                let walled = self.grid.as_ref().is_some_and(|g| {
                    g.blocked(
                        [a.position[0], a.position[1]],
                        [b.position[0], b.position[1]],
                    )
                });
                if !walled && let Ok(e) = Edge::new(a.id, b.id) {
                    out.insert(e);
                }
            }
        }
        out
    }
}

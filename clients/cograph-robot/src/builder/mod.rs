//! [`GraphBuilder`]: a COGraph from RGB-D frames and instance segmentation
//! (the paper's Sec. III-B).
//!
//! Each frame's instances are back-projected with depth, intrinsics and pose
//! into voxels of the robot's map frame, without pixels at depth edges and
//! cut to their largest connected cluster ([`instances`]): a real segmenter's
//! masks bleed into what lies behind. An instance joins the object whose
//! voxels it overlaps most when their features agree or their labels do
//! (the paper: point clouds of adjacent frames merge when their overlap
//! exceeds a threshold; a label that flips in a few frames must not start a
//! second object), or starts a new one; objects that grow into each other
//! (the parts of an over-segmented object) are merged. An object's label is
//! the vote of its instances, its feature their unit mean. It becomes a node
//! once seen in `min_frames` frames, and goes again when views contradict it
//! ([`contradiction`]). A node is an object's voxel box (centre and size),
//! its label, and its feature. Edges join nodes closer than a
//! threshold with no occupied cell of the occupancy grid between them, so no
//! edge crosses a wall. Objects hold voxels, not points: memory grows with
//! the surface mapped, not with the frames seen. Every depth point also marks
//! the floor-plan square it falls in: the cells the robot observed go out in
//! its deltas, the merge's negative evidence.
//!
//! - [`instances`]: one frame's instances as voxel clusters.
//! - [`contradiction`]: views that show an object's place without it.
//! - [`coverage`]: [`Coverage`], the cells observed so far.
//! - [`object`]: [`MapObject`], one object's voxels, label votes and
//!   feature sum.
//! - [`deltas`]: [`DeltaTracker`], what changed since the last delta.
//! - [`stream`]: [`stream_deltas`], a frame folder into deltas every N frames.

pub mod contradiction;
pub mod coverage;
pub mod deltas;
pub mod instances;
pub mod object;
pub mod stream;

use std::collections::{BTreeMap, BTreeSet, HashSet};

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
    /// An edge passing closer than this to an occupied cell counts as
    /// crossing it: the poses the nodes were placed with drift from those
    /// the grid was mapped with, and a door frame grazed by a few
    /// centimetres may be a wall.
    pub wall_margin: f32,
    /// A sampled pixel whose 4-neighbour lies this share of its depth
    /// nearer (it is behind an occluding edge) is not used (0: every pixel
    /// is).
    pub depth_edge: f32,
    /// An instance keeps only its largest connected cluster of voxels.
    pub cluster: bool,
    /// An instance may join an object of another label when their
    /// features agree (`feature_gate`); false: only objects of its label.
    pub associate_by_feature: bool,
    /// The feature cosine that lets an instance join, or an object merge
    /// with, one of another label.
    pub feature_gate: f32,
    /// Objects of different labels whose features agree merge when they
    /// grow into each other (the parts of a split object); false: only
    /// objects of one label merge.
    pub merge_parts: bool,
    /// Frames an object must be seen in before it becomes a node.
    pub min_frames: usize,
    /// Voxels that views see through more often than they hit them leave
    /// their object's box.
    pub carve: bool,
    /// Views that must hit a voxel before it counts in its object's box.
    pub voxel_views: u32,
    /// Contradicting views that remove an object (when they also outnumber
    /// the frames that saw it); 0: objects are never removed.
    pub contradiction_min: usize,
}

impl BuilderConfig {
    /// The builder before it was made to hold up against a real segmenter:
    /// every pixel, no clusters, labels must match, every object sent at
    /// once and never removed (the ablation's baseline).
    pub fn label_only() -> Self {
        Self {
            depth_edge: 0.0,
            cluster: false,
            associate_by_feature: false,
            merge_parts: false,
            min_frames: 1,
            contradiction_min: 0,
            carve: false,
            voxel_views: 1,
            wall_margin: 0.0,
            ..Self::default()
        }
    }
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
            wall_margin: 0.1,
            depth_edge: 0.05,
            cluster: true,
            associate_by_feature: true,
            feature_gate: 0.3,
            merge_parts: true,
            min_frames: 3,
            contradiction_min: 3,
            carve: true,
            voxel_views: 2,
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
    /// Objects its views contradicted, removed.
    pub removed: usize,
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

impl GraphBuilder {
    /// A builder for frames of `camera` with `dim`-float features, labels
    /// indexing `labels`, edges checked against `grid` (grown by
    /// `wall_margin`) when given.
    pub fn new(
        config: BuilderConfig,
        camera: Camera,
        dim: usize,
        labels: Vec<String>,
        grid: Option<OccupancyGrid>,
    ) -> Self {
        let grid = grid.map(|g| g.dilated(config.wall_margin));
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

    /// Adds one frame's instances to the map, and removes the objects its
    /// views contradict.
    pub fn add_frame(&mut self, frame: &Frame) -> Result<FrameStats, FrameError> {
        let cam = &self.camera;
        if frame.depth.len() != cam.pixels() || frame.fo.len() != cam.pixels() {
            return Err(FrameError::Invalid(format!(
                "frame {}: image sizes differ from the camera's",
                frame.index
            )));
        }
        let (found, seen) = instances::gather(&self.config, cam, frame);
        self.coverage.merge(seen);
        let mut stats = FrameStats::default();
        let mut joined = HashSet::new();
        for inst in found {
            if inst.label as usize >= self.labels.len() {
                return Err(FrameError::Invalid(format!(
                    "frame {}: label index {} is not in the vocabulary ({} labels)",
                    frame.index,
                    inst.label,
                    self.labels.len()
                )));
            }
            let row = inst.index as usize * self.dim;
            let Some(f) = frame.features.get(row..row + self.dim) else {
                return Err(FrameError::Invalid(format!(
                    "frame {}: no feature row for instance {}",
                    frame.index, inst.index
                )));
            };
            let mut feature = f.to_vec();
            cograph_core::vector::normalize(&mut feature);
            stats.instances += 1;
            let (id, created) = self.associate(frame.index, inst, &feature);
            joined.insert(id);
            stats.created += usize::from(created);
        }
        let removed = contradiction::remove_contradicted(
            &self.config,
            &self.camera,
            frame,
            &mut self.objects,
            &joined,
        );
        stats.removed = removed.len();
        Ok(stats)
    }

    // Whether an instance or object of `label` with `feature` may join
    // object `o`: the same label, or (when allowed) features that agree.
    fn compatible(&self, o: &MapObject, label: u16, feature: &[f32], allowed: bool) -> bool {
        o.label() == label
            || (allowed
                && cograph_core::vector::dot(&o.feature(), feature) >= self.config.feature_gate)
    }

    // Joins the instance to its best-overlapping compatible object, or
    // starts one; returns the object and whether it started one.
    fn associate(
        &mut self,
        frame: usize,
        inst: instances::Instance,
        feature: &[f32],
    ) -> (NodeId, bool) {
        let coarse: HashSet<Voxel> = inst.voxels.keys().map(|&v| object::coarse(v)).collect();
        let mut min = [i32::MAX; 3];
        let mut max = [i32::MIN; 3];
        for v in inst.voxels.keys() {
            for j in 0..3 {
                min[j] = min[j].min(v[j]);
                max[j] = max[j].max(v[j]);
            }
        }
        let by_feature = self.config.associate_by_feature;
        let best = self
            .objects
            .iter()
            .filter(|(_, o)| o.near(min, max, 2))
            .map(|(&id, o)| (o.overlap(&coarse), id, o))
            .filter(|&(ov, _, o)| {
                ov >= self.config.overlap && self.compatible(o, inst.label, feature, by_feature)
            })
            .map(|(ov, id, _)| (ov, id))
            .max_by(|a, b| a.0.total_cmp(&b.0).then(b.1.cmp(&a.1)));
        match best {
            Some((_, id)) => {
                if let Some(o) = self.objects.get_mut(&id) {
                    o.absorb(
                        frame,
                        inst.label,
                        inst.voxels.iter().map(|(&v, &n)| (v, n)),
                        feature,
                    );
                }
                (id, false)
            }
            None => {
                let id = self.next_id;
                self.next_id += 1;
                self.objects.insert(
                    id,
                    MapObject::new(
                        self.config.voxel_views,
                        frame,
                        inst.label,
                        inst.voxels.iter().map(|(&v, &n)| (v, n)),
                        feature,
                    ),
                );
                (id, true)
            }
        }
    }

    /// Merges objects that grew into each other, of one label or (with
    /// `merge_parts`) with features that agree: the later into the earlier,
    /// so node ids stay; returns the ids merged away.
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
                if !oa.near(ob.min, ob.max, 1)
                    || !self.compatible(oa, ob.label(), &ob.feature(), self.config.merge_parts)
                {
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

    /// The graph's nodes now (objects seen in `min_frames` frames), in id
    /// order.
    pub fn nodes(&self) -> Vec<Node> {
        self.objects
            .iter()
            .filter(|(_, o)| o.frames >= self.config.min_frames)
            .map(|(&id, o)| {
                let (position, size) = o.bounds(self.config.voxel);
                Node {
                    id,
                    position,
                    size,
                    label: self.labels[o.label() as usize].clone(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{FoPixel, Pose};
    use cograph_core::graph::RobotName;

    // A 64 × 48 view of a wall 3 m ahead, with (when `label` is given) one
    // 16 × 16-pixel instance in the middle: a patch of the wall that a
    // segmenter reported as an object.
    fn frame(index: usize, label: Option<u16>) -> Frame {
        let camera = Camera::scaled(64, 48);
        let mut fo = vec![FoPixel::default(); camera.pixels()];
        if let Some(label) = label {
            for v in 16..32 {
                for u in 24..40 {
                    fo[v * 64 + u] = FoPixel { label, instance: 1 };
                }
            }
        }
        Frame {
            index,
            pose: Pose::looking(index as f64, [0.0, 0.0, 1.0], 0.0),
            depth: vec![3000; camera.pixels()],
            fo,
            features: vec![0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        }
    }

    fn builder(config: BuilderConfig) -> GraphBuilder {
        let labels = ["chair", "stool", "table"].map(String::from).to_vec();
        GraphBuilder::new(config, Camera::scaled(64, 48), 4, labels, None)
    }

    #[test]
    fn a_detection_that_later_views_contradict_goes_out_as_a_removal() {
        let mut b = builder(BuilderConfig::default());
        let mut tracker = DeltaTracker::new(RobotName::new("r").unwrap(), None);
        let mut sent = Vec::new();
        for i in 0..10 {
            // Seen in frames 0 to 2, then the same view shows no object there.
            let f = frame(i, (i < 3).then_some(1));
            let stats = b.add_frame(&f).unwrap();
            assert_eq!(stats.created, usize::from(i == 0), "frame {i}");
            b.consolidate();
            let nodes = b.nodes();
            if i < 2 {
                assert!(nodes.is_empty(), "frame {i}: not yet seen in 3 frames");
            }
            let edges = b.edges(&nodes);
            if let Some(d) = tracker.next(nodes, edges, &b.explored()) {
                sent.push((i, d));
            }
        }
        let added: Vec<usize> = sent
            .iter()
            .filter(|(_, d)| !d.nodes.is_empty())
            .map(|(i, _)| *i)
            .collect();
        assert_eq!(added, vec![2], "sent once it was seen in 3 frames");
        let removed: Vec<(usize, Vec<NodeId>)> = sent
            .iter()
            .filter(|(_, d)| !d.removed_nodes.is_empty())
            .map(|(i, d)| (*i, d.removed_nodes.clone()))
            .collect();
        // Four contradicting views, more than the three that saw it.
        assert_eq!(removed, vec![(6, vec![1])]);
        assert!(b.objects().is_empty());
    }

    #[test]
    fn a_label_that_flips_in_some_frames_stays_one_object_labelled_by_the_vote() {
        let labels = [0, 0, 1, 0, 1, 0];
        let mut b = builder(BuilderConfig::default());
        for (i, &l) in labels.iter().enumerate() {
            b.add_frame(&frame(i, Some(l))).unwrap();
        }
        b.consolidate();
        let nodes = b.nodes();
        assert_eq!(nodes.len(), 1, "{nodes:?}");
        assert_eq!(nodes[0].label, "chair");
        let o = &b.objects()[&nodes[0].id];
        assert!((o.label_confidence() - 4.0 / 6.0).abs() < 1e-6);
        // Matching labels alone, each flip starts or feeds a second object.
        let mut b = builder(BuilderConfig::label_only());
        for (i, &l) in labels.iter().enumerate() {
            b.add_frame(&frame(i, Some(l))).unwrap();
        }
        b.consolidate();
        assert_eq!(b.nodes().len(), 2);
    }
}

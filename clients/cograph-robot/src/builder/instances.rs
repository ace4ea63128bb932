//! One frame's instances as voxel sets: the sampled pixels of each instance
//! back-projected into the map frame, without the pixels just behind an
//! occluding edge (where a bled mask lands on the background), and cut down to their
//! largest 26-connected cluster of voxels (what a bled mask drags in from
//! metres behind, or a neighbour fused into the instance, is not connected
//! to the object). ConceptGraphs does the same with DBSCAN on points; on
//! voxels it costs a flood fill.

use std::collections::{HashMap, HashSet};

use super::BuilderConfig;
use super::coverage::{self, Coverage};
use super::object::Voxel;
use crate::frames::{Camera, Frame};

/// One instance of one frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Instance {
    /// Its index in the FO image.
    pub index: u8,
    /// Its label.
    pub label: u16,
    /// Its voxels, with the samples each holds.
    pub voxels: HashMap<Voxel, u32>,
    /// Samples in `voxels`.
    pub samples: usize,
    // Sum of the samples' depths (metres).
    depth_sum: f32,
}

/// The instances of `frame` (by FO index), and the floor-plan squares its
/// depth points observed.
pub fn gather(config: &BuilderConfig, camera: &Camera, frame: &Frame) -> (Vec<Instance>, Coverage) {
    let rot = frame.pose.matrix();
    let t = frame.pose.translation;
    let inv_voxel = 1.0 / config.voxel;
    let stride = config.pixel_stride.max(1);
    let mut instances: HashMap<u8, Instance> = HashMap::new();
    let mut seen = Coverage::default();
    let (w, h) = (camera.width as usize, camera.height as usize);
    let z_of = |i: usize| frame.depth[i] as f32 * camera.depth_scale;
    for v in (0..h).step_by(stride) {
        for u in (0..w).step_by(stride) {
            let i = v * w + u;
            let d = frame.depth[i];
            if d == 0 {
                continue;
            }
            let z = z_of(i);
            if z > config.max_depth {
                continue;
            }
            let c = camera.back_project(u as f32, v as f32, z);
            let p = rot * nalgebra::Vector3::from(c) + t;
            // Background too: floor and walls are what was observed.
            // Near points only: far off, an object the segmenter missed
            // would read as empty floor.
            if z <= coverage::MAX_RANGE_M {
                seen.mark(p.x, p.y);
            }
            let px = frame.fo[i];
            if px.instance == 0 {
                continue;
            }
            if config.depth_edge > 0.0 && at_depth_edge(frame, camera, u, v, z, config.depth_edge) {
                continue;
            }
            let vox = [p.x, p.y, p.z].map(|x| (x * inv_voxel).floor() as i32);
            let inst = instances.entry(px.instance).or_insert_with(|| Instance {
                index: px.instance,
                label: px.label,
                ..Instance::default()
            });
            *inst.voxels.entry(vox).or_insert(0) += 1;
            inst.samples += 1;
            inst.depth_sum += z;
        }
    }
    let mut out: Vec<Instance> = instances.into_values().collect();
    out.sort_by_key(|i| i.index);
    if config.cluster {
        for inst in &mut out {
            // The distance between neighbouring samples at the instance's
            // mean depth, in voxels.
            let z = inst.depth_sum / inst.samples.max(1) as f32;
            let spacing = z * stride as f32 / camera.fx;
            let reach = (spacing / config.voxel).ceil().clamp(1.0, 4.0) as i32;
            largest_cluster(inst, reach);
        }
    }
    out.retain(|i| i.samples >= config.min_samples);
    (out, seen)
}

// Whether a 4-neighbour of (u, v) lies more than `edge` (a fraction of
// depth) nearer: the pixel is on the far side of an occluding edge, where
// a mask that bleeds past its object lands on what lies behind. (The near
// side, the object's own outline, stays.)
fn at_depth_edge(frame: &Frame, camera: &Camera, u: usize, v: usize, z: f32, edge: f32) -> bool {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let limit = edge * z;
    [(1i64, 0i64), (0, 1), (-1, 0), (0, -1)]
        .iter()
        .any(|&(du, dv)| {
            let (x, y) = (u as i64 + du, v as i64 + dv);
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                return false;
            }
            let n = frame.depth[y as usize * w + x as usize];
            n > 0 && z - n as f32 * camera.depth_scale > limit
        })
}

// Keeps the instance's largest cluster (by samples) of voxels joined
// through voxels at most `reach` apart along each axis.
fn largest_cluster(inst: &mut Instance, reach: i32) {
    let mut unvisited: HashSet<Voxel> = inst.voxels.keys().copied().collect();
    let mut best: (u32, Vec<Voxel>) = (0, Vec::new());
    // Sorted seeds: which of two equal clusters wins must not depend on
    // the hash order.
    let mut seeds: Vec<Voxel> = unvisited.iter().copied().collect();
    seeds.sort_unstable();
    for start in seeds {
        if !unvisited.remove(&start) {
            continue;
        }
        let mut cluster = vec![start];
        let mut samples = 0;
        let mut next = 0;
        while next < cluster.len() {
            let v = cluster[next];
            next += 1;
            samples += inst.voxels[&v];
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    for dz in -reach..=reach {
                        let n = [v[0] + dx, v[1] + dy, v[2] + dz];
                        if unvisited.remove(&n) {
                            cluster.push(n);
                        }
                    }
                }
            }
        }
        if samples > best.0 {
            best = (samples, cluster);
        }
    }
    let keep: HashSet<Voxel> = best.1.into_iter().collect();
    inst.voxels.retain(|v, _| keep.contains(v));
    inst.samples = best.0 as usize;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::{FoPixel, Pose};

    // A 64 × 48 view of a wall 5 m ahead with an object 2 m ahead whose
    // mask bleeds four pixels to the right, onto the wall.
    fn bled_frame() -> Frame {
        let camera = Camera::scaled(64, 48);
        let mut depth = vec![5000u16; camera.pixels()];
        let mut fo = vec![FoPixel::default(); camera.pixels()];
        for v in 16..32 {
            for u in 24..44 {
                if u < 40 {
                    depth[v * 64 + u] = 2000;
                }
                fo[v * 64 + u] = FoPixel {
                    label: 3,
                    instance: 1,
                };
            }
        }
        Frame {
            index: 0,
            pose: Pose::looking(0.0, [0.0, 0.0, 1.0], 0.0),
            depth,
            fo,
            features: vec![0.0; 8],
        }
    }

    #[test]
    fn an_instance_keeps_its_largest_cluster_and_not_what_its_mask_bled_onto() {
        let camera = Camera::scaled(64, 48);
        let frame = bled_frame();
        let config = BuilderConfig {
            depth_edge: 0.0,
            ..BuilderConfig::default()
        };
        let (found, _) = gather(&config, &camera, &frame);
        assert_eq!(found.len(), 1);
        // 8 × 8 samples on the object, 2 × 8 on the wall.
        assert_eq!(found[0].samples, 64);
        let x = |inst: &Instance| {
            inst.voxels
                .keys()
                .map(|v| v[0])
                .fold((i32::MAX, i32::MIN), |(a, b), x| (a.min(x), b.max(x)))
        };
        assert_eq!(x(&found[0]), (40, 40), "all 2 m ahead");
        let (all, _) = gather(
            &BuilderConfig {
                cluster: false,
                ..config.clone()
            },
            &camera,
            &frame,
        );
        assert_eq!(all[0].samples, 80);
        assert_eq!(x(&all[0]).1, 100, "the bled samples lie 5 m ahead");
        // Rejecting pixels behind an occluding edge drops the first column
        // of the bleed (every second pixel is sampled: u = 40).
        let (edged, _) = gather(
            &BuilderConfig {
                cluster: false,
                ..BuilderConfig::default()
            },
            &camera,
            &frame,
        );
        assert_eq!(edged[0].samples, 72);
    }
}

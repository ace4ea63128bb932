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
            if config.depth_edge > 0.0
                && at_depth_edge(frame, w, h, u, v, z, config.depth_edge, camera)
            {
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
        }
    }
    let mut out: Vec<Instance> = instances.into_values().collect();
    out.sort_by_key(|i| i.index);
    if config.cluster {
        out.iter_mut().for_each(largest_cluster);
    }
    out.retain(|i| i.samples >= config.min_samples);
    (out, seen)
}

// Whether a 4-neighbour of (u, v) lies more than `edge` (a fraction of
// depth) nearer: the pixel is on the far side of an occluding edge, where
// a mask that bleeds past its object lands on what lies behind. (The near
// side, the object's own outline, stays.)
#[allow(clippy::too_many_arguments)]
fn at_depth_edge(
    frame: &Frame,
    w: usize,
    h: usize,
    u: usize,
    v: usize,
    z: f32,
    edge: f32,
    camera: &Camera,
) -> bool {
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

// Keeps the instance's largest 26-connected cluster of voxels (by samples).
fn largest_cluster(inst: &mut Instance) {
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
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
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

    #[test]
    fn an_instance_keeps_its_largest_connected_cluster() {
        let mut inst = Instance::default();
        // A 3 × 3 × 1 sheet, a voxel touching its corner, and two voxels
        // away a lone voxel with more samples than any one of the sheet's.
        for x in 0..3 {
            for y in 0..3 {
                inst.voxels.insert([x, y, 0], 2);
            }
        }
        inst.voxels.insert([3, 3, 1], 1);
        inst.voxels.insert([5, 0, 0], 5);
        inst.samples = 24;
        largest_cluster(&mut inst);
        assert_eq!(inst.voxels.len(), 10, "the sheet and its corner neighbour");
        assert_eq!(inst.samples, 19);
        assert!(!inst.voxels.contains_key(&[5, 0, 0]));
    }
}

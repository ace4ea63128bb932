//! Views that contradict an object, or part of it.
//!
//! A voxel of an object that a view sees through (every pixel around where
//! it projects reads depth well behind it) gets a free view; voxels seen
//! through more often than hit leave the object's box. Depth noise that
//! grows with range scatters a far view's samples in front of the surface,
//! where views from the side see through them.
//!
//! A whole object is contradicted by a view with its centre in full view, large enough
//! to be segmented, and either depth shows something behind where it
//! should be (the place is empty) or depth shows it there and no instance
//! of the frame joined it. A false detection or a duplicate gathers such
//! views quickly; a real object only when the segmenter missed it. An
//! object with at least `contradiction_min` of them, and more than the
//! frames that saw it, is removed (a node already sent goes out as a
//! removal).

use std::collections::{BTreeMap, HashSet};

use cograph_core::graph::NodeId;

use super::BuilderConfig;
use super::object::MapObject;
use crate::frames::{Camera, Frame};

// Depth agrees with an object's centre within its half size plus this
// margin (metres, and a share of range: depth noise grows with it).
const MARGIN_M: f32 = 0.1;
const MARGIN_PER_M: f32 = 0.05;

/// Carves the voxels this frame sees through (with `carve`), counts its
/// contradictions of the objects not in `joined` and removes the
/// contradicted ones; returns their ids.
pub fn remove_contradicted(
    config: &BuilderConfig,
    camera: &Camera,
    frame: &Frame,
    objects: &mut BTreeMap<NodeId, MapObject>,
    joined: &HashSet<NodeId>,
) -> Vec<NodeId> {
    if config.contradiction_min == 0 && !config.carve {
        return Vec::new();
    }
    let rot_t = frame.pose.matrix().transpose();
    let t = frame.pose.translation;
    let (w, h) = (camera.width as f32, camera.height as f32);
    let stride = config.pixel_stride.max(1) as f32;
    let mut removed = Vec::new();
    for (&id, o) in objects.iter_mut() {
        let (centre, size) = o.bounds(config.voxel);
        let c = rot_t * (nalgebra::Vector3::from(centre) - t);
        if c.z < 0.3 || c.z > config.max_depth {
            continue;
        }
        if config.carve {
            carve(config, camera, frame, &rot_t, o);
        }
        if joined.contains(&id) || config.contradiction_min == 0 {
            continue;
        }
        let (u, v) = (
            camera.fx * c.x / c.z + camera.cx,
            camera.fy * c.y / c.z + camera.cy,
        );
        let half = size.iter().copied().fold(0.0, f32::max) / 2.0;
        let half_px = half * camera.fx / c.z;
        // Wholly in the image, and big enough for the segmenter to report.
        let inside = u - half_px >= 0.0 && v - half_px >= 0.0 && u + half_px < w && v + half_px < h;
        let samples = (2.0 * half_px / stride).powi(2);
        if !inside || samples < 2.0 * config.min_samples as f32 {
            continue;
        }
        let Some(d) = depth_near(frame, camera, u as usize, v as usize) else {
            continue;
        };
        let margin = half + MARGIN_M + MARGIN_PER_M * c.z;
        // Nearer: something in front hides it, which says nothing.
        if d >= c.z - margin {
            o.misses += 1;
        }
        if o.misses >= config.contradiction_min && o.misses > o.frames {
            removed.push(id);
        }
    }
    for id in &removed {
        objects.remove(id);
    }
    removed
}

// Counts a free view for each voxel of `o` (not hit by this frame) that
// the frame sees through; `rot_t` is the frame's rotation, transposed.
fn carve(
    config: &BuilderConfig,
    camera: &Camera,
    frame: &Frame,
    rot_t: &nalgebra::Matrix3<f32>,
    o: &mut MapObject,
) {
    let t = frame.pose.translation;
    let (w, h) = (camera.width as i64, camera.height as i64);
    let mut changed = false;
    for (v, views) in o.voxels.iter_mut() {
        if views.hit_in(frame.index) {
            continue;
        }
        let p = v.map(|c| (c as f32 + 0.5) * config.voxel);
        let c = rot_t * (nalgebra::Vector3::from(p) - t);
        if c.z < 0.3 || c.z > config.max_depth {
            continue;
        }
        let (u, vv) = (
            camera.fx * c.x / c.z + camera.cx,
            camera.fy * c.y / c.z + camera.cy,
        );
        // The voxel's footprint: its centre and four points half a voxel out.
        let r = (0.5 * config.voxel * camera.fx / c.z).max(1.0);
        let behind = c.z + config.voxel + MARGIN_M + MARGIN_PER_M * c.z;
        let through = [(0.0, 0.0), (r, 0.0), (-r, 0.0), (0.0, r), (0.0, -r)]
            .iter()
            .all(|&(du, dv)| {
                let (x, y) = ((u + du).round() as i64, (vv + dv).round() as i64);
                if x < 0 || y < 0 || x >= w || y >= h {
                    return false;
                }
                let d = frame.depth[y as usize * w as usize + x as usize];
                d > 0 && d as f32 * camera.depth_scale > behind
            });
        if through {
            views.free += 1;
            changed = true;
        }
    }
    if changed {
        o.refresh();
    }
}

// The median depth (metres) of the pixels around (u, v) that have one.
fn depth_near(frame: &Frame, camera: &Camera, u: usize, v: usize) -> Option<f32> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut ds: Vec<u16> = Vec::with_capacity(9);
    for dv in [-2i64, 0, 2] {
        for du in [-2i64, 0, 2] {
            let (x, y) = (u as i64 + du, v as i64 + dv);
            if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                let d = frame.depth[y as usize * w + x as usize];
                if d > 0 {
                    ds.push(d);
                }
            }
        }
    }
    if ds.len() < 3 {
        return None;
    }
    ds.sort_unstable();
    Some(ds[ds.len() / 2] as f32 * camera.depth_scale)
}

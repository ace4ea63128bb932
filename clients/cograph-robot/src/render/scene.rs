//! [`Scene`]: the house as boxes (objects and walls) in the world frame, and
//! ray casting against them.

use cograph_core::simulation::House;
use serde::{Deserialize, Serialize};

/// A wall: an axis-aligned slab from the floor up, world frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Least x, y.
    pub min: [f32; 2],
    /// Greatest x, y.
    pub max: [f32; 2],
}

/// Wall thickness and height, and the width of a door between rooms (m).
const THICKNESS: f32 = 0.1;
const HEIGHT: f32 = 2.5;
const DOOR: f32 = 1.0;

/// An axis-aligned box.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Aabb {
    min: [f32; 3],
    max: [f32; 3],
    // Index of the object (walls: None).
    object: Option<usize>,
}

/// Objects and walls, ready to be ray cast.
#[derive(Clone, Debug)]
pub struct Scene {
    boxes: Vec<Aabb>,
    /// The walls.
    pub walls: Vec<Wall>,
}

/// What a ray hit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the ray's direction (its z-depth when the direction
    /// has optical z = 1).
    pub t: f32,
    /// The object hit; `None` for a wall or the floor.
    pub object: Option<usize>,
}

impl Scene {
    /// The house's objects, its outer walls, and walls between neighbouring
    /// rooms with a door in the middle.
    pub fn of(house: &House) -> Self {
        let mut walls = Vec::new();
        let Some(first) = house.rooms.first() else {
            return Self {
                boxes: Vec::new(),
                walls,
            };
        };
        let depth = first.size[1];
        let x_end = house
            .rooms
            .iter()
            .map(|r| r.origin[0] + r.size[0])
            .fold(0.0, f32::max);
        let h = THICKNESS / 2.0;
        walls.push(Wall {
            min: [-h, -h],
            max: [x_end + h, h],
        });
        walls.push(Wall {
            min: [-h, depth - h],
            max: [x_end + h, depth + h],
        });
        walls.push(Wall {
            min: [-h, -h],
            max: [h, depth + h],
        });
        walls.push(Wall {
            min: [x_end - h, -h],
            max: [x_end + h, depth + h],
        });
        for r in &house.rooms[1..] {
            let x = r.origin[0];
            let (d0, d1) = (depth / 2.0 - DOOR / 2.0, depth / 2.0 + DOOR / 2.0);
            walls.push(Wall {
                min: [x - h, -h],
                max: [x + h, d0],
            });
            walls.push(Wall {
                min: [x - h, d1],
                max: [x + h, depth + h],
            });
        }
        let mut boxes: Vec<Aabb> = house
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| Aabb {
                min: [0, 1, 2].map(|j| o.position[j] - o.size[j] / 2.0),
                max: [0, 1, 2].map(|j| o.position[j] + o.size[j] / 2.0),
                object: Some(i),
            })
            .collect();
        boxes.extend(walls.iter().map(|w| Aabb {
            min: [w.min[0], w.min[1], 0.0],
            max: [w.max[0], w.max[1], HEIGHT],
            object: None,
        }));
        Self { boxes, walls }
    }

    /// Indices of the boxes a camera at `origin` looking along `forward`
    /// (horizontal) can see within `range`: the rest are skipped per ray.
    pub fn candidates(&self, origin: [f32; 3], forward: [f32; 2], range: f32) -> Vec<usize> {
        (0..self.boxes.len())
            .filter(|&i| {
                let b = &self.boxes[i];
                // Nearest point of the box to the camera, in xy.
                let near = [0, 1].map(|j| origin[j].clamp(b.min[j], b.max[j]));
                let d = [near[0] - origin[0], near[1] - origin[1]];
                let dist = d[0].hypot(d[1]);
                // Boxes wholly behind the camera cannot be hit; the corner
                // test keeps boxes straddling the image plane.
                let corners_ahead = [b.min[0], b.max[0]].iter().any(|&x| {
                    [b.min[1], b.max[1]]
                        .iter()
                        .any(|&y| (x - origin[0]) * forward[0] + (y - origin[1]) * forward[1] > 0.0)
                });
                dist <= range && corners_ahead
            })
            .collect()
    }

    /// The nearest hit of the ray `origin + t·dir` (t > 0) among `boxes`
    /// (from [`Self::candidates`]) and the floor (z = 0).
    pub fn cast(&self, origin: [f32; 3], dir: [f32; 3], boxes: &[usize]) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        if dir[2] < 0.0 {
            let t = -origin[2] / dir[2];
            best = Some(Hit { t, object: None });
        }
        let inv = dir.map(|d| 1.0 / d);
        for &i in boxes {
            let b = &self.boxes[i];
            let mut t0 = 0.0f32;
            let mut t1 = best.map_or(f32::INFINITY, |h| h.t);
            let mut hit = true;
            for j in 0..3 {
                let (a, c) = (
                    (b.min[j] - origin[j]) * inv[j],
                    (b.max[j] - origin[j]) * inv[j],
                );
                let (lo, hi) = if a < c { (a, c) } else { (c, a) };
                t0 = t0.max(lo);
                t1 = t1.min(hi);
                if t0 > t1 {
                    hit = false;
                    break;
                }
            }
            if hit && t0 > 0.0 {
                best = Some(Hit {
                    t: t0,
                    object: b.object,
                });
            }
        }
        best
    }
}

//! [`MapObject`]: one object being built: the voxels its instances filled,
//! and the sum of their features.

use std::collections::HashSet;

/// A voxel's integer coordinates.
pub type Voxel = [i32; 3];

/// An object as built so far.
#[derive(Clone, Debug, PartialEq)]
pub struct MapObject {
    /// Label index in the vocabulary.
    pub label: u16,
    /// Occupied voxels (bounded by the object's surface, not by frames).
    pub voxels: HashSet<Voxel>,
    /// Voxels at twice the size, for overlap tests that tolerate a view
    /// seeing a neighbouring part of the surface.
    pub coarse: HashSet<Voxel>,
    /// Least and greatest voxel coordinates.
    pub min: Voxel,
    /// See `min`.
    pub max: Voxel,
    /// Sum of the unit features of the instances that formed it.
    pub feature_sum: Vec<f32>,
    /// Frames it was seen in.
    pub frames: usize,
}

/// A coarse voxel: the fine voxel's coordinates halved (rounding down).
pub fn coarse(v: Voxel) -> Voxel {
    v.map(|x| x.div_euclid(2))
}

impl MapObject {
    /// An object from one instance's voxels and unit feature.
    pub fn new(label: u16, voxels: HashSet<Voxel>, feature: &[f32]) -> Self {
        let mut o = Self {
            label,
            voxels: HashSet::new(),
            coarse: HashSet::new(),
            min: [i32::MAX; 3],
            max: [i32::MIN; 3],
            feature_sum: vec![0.0; feature.len()],
            frames: 0,
        };
        o.absorb(voxels, feature);
        o
    }

    /// Adds one more view: its voxels and unit feature.
    pub fn absorb(&mut self, voxels: HashSet<Voxel>, feature: &[f32]) {
        for v in voxels {
            for (j, &c) in v.iter().enumerate() {
                self.min[j] = self.min[j].min(c);
                self.max[j] = self.max[j].max(c);
            }
            self.coarse.insert(coarse(v));
            self.voxels.insert(v);
        }
        if self.feature_sum.len() == feature.len() {
            self.feature_sum
                .iter_mut()
                .zip(feature)
                .for_each(|(a, b)| *a += b);
        }
        self.frames += 1;
    }

    /// Takes in another object of the same thing.
    pub fn merge(&mut self, other: MapObject) {
        let frames = other.frames;
        self.absorb(other.voxels, &other.feature_sum);
        self.frames += frames - 1;
    }

    /// Fraction of `coarse` (an instance's coarse voxels) that this object
    /// already holds.
    pub fn overlap(&self, coarse: &HashSet<Voxel>) -> f32 {
        if coarse.is_empty() {
            return 0.0;
        }
        let shared = coarse.iter().filter(|v| self.coarse.contains(*v)).count();
        shared as f32 / coarse.len() as f32
    }

    /// Whether the boxes of voxels `[min, max]` and this object's, grown by
    /// `margin` voxels, intersect.
    pub fn near(&self, min: Voxel, max: Voxel, margin: i32) -> bool {
        (0..3).all(|j| min[j] <= self.max[j] + margin && max[j] >= self.min[j] - margin)
    }

    /// Centre and size (metres) of the voxels' box, voxels of `voxel` metres.
    pub fn bounds(&self, voxel: f32) -> ([f32; 3], [f32; 3]) {
        let lo = self.min.map(|v| v as f32 * voxel);
        let hi = self.max.map(|v| (v + 1) as f32 * voxel);
        (
            [0, 1, 2].map(|j| (lo[j] + hi[j]) / 2.0),
            [0, 1, 2].map(|j| hi[j] - lo[j]),
        )
    }

    /// The unit mean feature.
    pub fn feature(&self) -> Vec<f32> {
        let mut f = self.feature_sum.clone();
        cograph_core::vector::normalize(&mut f);
        f
    }
}

//! [`MapObject`]: one object being built: the voxels its instances filled
//! (each with the views that hit it and the views that saw through it), the
//! vote of their labels, the sum of their features, and how often views
//! confirmed or contradicted it.

use std::collections::{HashMap, HashSet};

/// A voxel's integer coordinates.
pub type Voxel = [i32; 3];

/// Samples from one view that make a voxel solid by themselves (a 5 cm
/// voxel of a surface 4 m away gets about 10 at every second pixel).
pub const DENSE_SAMPLES: u32 = 4;

/// What the views said of one voxel of an object.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VoxelViews {
    /// Frames whose instance had a sample in it.
    pub hit: u32,
    /// Frames that saw through it to something behind.
    pub free: u32,
    /// Samples that fell in it.
    pub samples: u32,
    // The last frame counted in `hit`.
    last: Option<usize>,
}

impl VoxelViews {
    /// Whether it belongs to the object's box: `min_hits` views hit it or
    /// one view hit it densely (depth noise scatters a view's samples
    /// thinly into voxels no other view confirms), and more views hit it
    /// than saw through it (a sample that noise or a bled mask put in front
    /// of the surface is seen through from the side).
    pub fn solid(&self, min_hits: u32) -> bool {
        let confirmed = self.hit >= min_hits || self.samples >= DENSE_SAMPLES;
        self.hit > self.free && confirmed
    }

    /// Whether frame `frame` hit it.
    pub fn hit_in(&self, frame: usize) -> bool {
        self.last == Some(frame)
    }
}

/// An object as built so far.
#[derive(Clone, Debug, PartialEq)]
pub struct MapObject {
    /// Votes per label index: instances that carried it.
    pub votes: Vec<(u16, u32)>,
    /// Voxels its instances reached (bounded by the object's surface, not
    /// by frames).
    pub voxels: HashMap<Voxel, VoxelViews>,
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
    /// Views that showed its place and no instance on it, or showed it
    /// empty (see [`super::contradiction`]).
    pub misses: usize,
    // The last frame counted in `frames` (two parts of one split instance
    // are one sighting).
    last_frame: Option<usize>,
    // The box of the solid voxels, kept up to date.
    solid: (Voxel, Voxel),
    // Views a voxel needs to be solid.
    min_hits: u32,
}

/// A coarse voxel: the fine voxel's coordinates halved (rounding down).
pub fn coarse(v: Voxel) -> Voxel {
    v.map(|x| x.div_euclid(2))
}

impl MapObject {
    /// An object from one instance of frame `frame`: its voxels, label and
    /// unit feature; its box holds the voxels that `min_hits` views hit.
    pub fn new(
        min_hits: u32,
        frame: usize,
        label: u16,
        voxels: impl IntoIterator<Item = (Voxel, u32)>,
        feature: &[f32],
    ) -> Self {
        let mut o = Self {
            votes: Vec::new(),
            voxels: HashMap::new(),
            coarse: HashSet::new(),
            min: [i32::MAX; 3],
            max: [i32::MIN; 3],
            feature_sum: vec![0.0; feature.len()],
            frames: 0,
            misses: 0,
            last_frame: None,
            solid: ([0; 3], [0; 3]),
            min_hits,
        };
        o.absorb(frame, label, voxels, feature);
        o
    }

    /// The label with the most votes (the earliest among equals).
    pub fn label(&self) -> u16 {
        let mut best = (0u16, 0u32);
        for &(l, n) in &self.votes {
            if n > best.1 {
                best = (l, n);
            }
        }
        best.0
    }

    /// The share of votes the label has: 1 when every view agreed.
    pub fn label_confidence(&self) -> f32 {
        let total: u32 = self.votes.iter().map(|v| v.1).sum();
        let top = self.votes.iter().map(|v| v.1).max().unwrap_or(0);
        top as f32 / total.max(1) as f32
    }

    fn vote(&mut self, label: u16, n: u32) {
        match self.votes.iter_mut().find(|v| v.0 == label) {
            Some(v) => v.1 += n,
            None => self.votes.push((label, n)),
        }
    }

    /// Adds one more instance of frame `frame`: its voxels (with their
    /// samples), label and unit feature.
    pub fn absorb(
        &mut self,
        frame: usize,
        label: u16,
        voxels: impl IntoIterator<Item = (Voxel, u32)>,
        feature: &[f32],
    ) {
        for (v, n) in voxels {
            self.extend_to(v);
            let e = self.voxels.entry(v).or_default();
            e.samples += n;
            if e.last != Some(frame) {
                e.hit += 1;
                e.last = Some(frame);
            }
        }
        self.vote(label, 1);
        if self.feature_sum.len() == feature.len() {
            self.feature_sum
                .iter_mut()
                .zip(feature)
                .for_each(|(a, b)| *a += b);
        }
        if self.last_frame != Some(frame) {
            self.frames += 1;
            self.last_frame = Some(frame);
        }
        self.refresh();
    }

    fn extend_to(&mut self, v: Voxel) {
        for (j, &c) in v.iter().enumerate() {
            self.min[j] = self.min[j].min(c);
            self.max[j] = self.max[j].max(c);
        }
        self.coarse.insert(coarse(v));
    }

    /// Recomputes the solid box after voxels' views changed.
    pub fn refresh(&mut self) {
        let (mut lo, mut hi) = ([i32::MAX; 3], [i32::MIN; 3]);
        for (v, _) in self.voxels.iter().filter(|(_, s)| s.solid(self.min_hits)) {
            for j in 0..3 {
                lo[j] = lo[j].min(v[j]);
                hi[j] = hi[j].max(v[j]);
            }
        }
        // No voxel left solid: the box of all of them.
        self.solid = if lo[0] <= hi[0] {
            (lo, hi)
        } else {
            (self.min, self.max)
        };
    }

    /// Takes in another object of the same thing: voxels, votes, features
    /// and the views of both.
    pub fn merge(&mut self, other: MapObject) {
        for (v, s) in other.voxels {
            self.extend_to(v);
            let e = self.voxels.entry(v).or_default();
            e.hit += s.hit;
            e.free += s.free;
            e.samples += s.samples;
            e.last = e.last.max(s.last);
        }
        for (l, n) in other.votes {
            self.vote(l, n);
        }
        if self.feature_sum.len() == other.feature_sum.len() {
            self.feature_sum
                .iter_mut()
                .zip(&other.feature_sum)
                .for_each(|(a, b)| *a += b);
        }
        self.frames += other.frames;
        self.misses += other.misses;
        self.last_frame = self.last_frame.max(other.last_frame);
        self.refresh();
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

    /// Centre and size (metres) of the solid voxels' box, voxels of `voxel`
    /// metres.
    pub fn bounds(&self, voxel: f32) -> ([f32; 3], [f32; 3]) {
        let (lo, hi) = self.solid;
        let lo = lo.map(|v| v as f32 * voxel);
        let hi = hi.map(|v| (v + 1) as f32 * voxel);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_label_is_the_vote_of_the_views_and_split_parts_are_one_sighting() {
        let v = |x| [([x, 0, 0], 1)];
        let mut o = MapObject::new(1, 0, 7, v(0), &[1.0, 0.0]);
        o.absorb(1, 3, v(1), &[1.0, 0.0]);
        assert_eq!(o.label(), 7, "a tie keeps the first label");
        o.absorb(2, 3, v(2), &[0.0, 1.0]);
        o.absorb(2, 3, v(3), &[0.0, 1.0]);
        assert_eq!(o.label(), 3);
        assert_eq!(o.frames, 3, "frame 2's two parts are one sighting");
        assert!((o.label_confidence() - 0.75).abs() < 1e-6);
        let f = o.feature();
        assert!((f[0] - f[1]).abs() < 1e-6 && (f[0] - 0.5f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn voxels_seen_through_more_often_than_hit_leave_the_box() {
        let mut o = MapObject::new(
            1,
            0,
            1,
            [([0, 0, 0], 1), ([1, 0, 0], 1), ([9, 0, 0], 1)],
            &[1.0],
        );
        assert!(
            (o.bounds(0.1).1[0] - 1.0).abs() < 1e-6,
            "all three voxels, 0 to 9"
        );
        o.voxels.get_mut(&[9, 0, 0]).unwrap().free = 1;
        o.refresh();
        let (centre, size) = o.bounds(0.1);
        assert!((size[0] - 0.2).abs() < 1e-6 && (centre[0] - 0.1).abs() < 1e-6);
        // Needing two views, only what a second view confirmed, or one
        // view filled densely, is solid.
        let one = |v: Voxel, n| (v, n);
        let mut o = MapObject::new(
            2,
            0,
            1,
            [
                one([0, 0, 0], 1),
                one([1, 0, 0], 1),
                one([9, 0, 0], 1),
                one([-5, 0, 0], DENSE_SAMPLES),
            ],
            &[1.0],
        );
        o.absorb(
            1,
            1,
            [one([0, 0, 0], 1), one([1, 0, 0], 1), one([2, 0, 0], 1)],
            &[1.0],
        );
        let (centre, size) = o.bounds(0.1);
        assert!((size[0] - 0.7).abs() < 1e-6, "-5 to 1: {size:?}");
        assert!((centre[0] + 0.15).abs() < 1e-6, "{centre:?}");
    }
}

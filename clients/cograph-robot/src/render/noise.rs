//! [`NoiseModel`]: how a real RGB-D sensor, SLAM and open-vocabulary
//! instance segmenter get a view wrong, applied to the renderer's perfect
//! view ([`Labelling`]) by [`Damage::apply`].
//!
//! The failure modes and the `noisy` defaults follow what is reported of
//! SAM- or detector-based pipelines with CLIP-like features (ConceptGraphs,
//! the paper's own segmenter) and of structured-light depth:
//! - masks bleed one to a few pixels past an object's outline, into the
//!   background metres behind it or into a neighbour, or are eroded;
//! - a detector misses an object in some frames and names it a similar
//!   class in others (a chair a stool, more often than a chair a bathtub);
//! - one object comes out as two instances (sometimes with two labels), two
//!   touching ones as one;
//! - short-lived false detections on walls and floor;
//! - the feature of one view is off the object's by view-dependent noise;
//! - depth has holes (at depth edges, and in blobs) and noise that grows
//!   with the square of range (Kinect: 1.5 mm at 1 m, 2.5 cm at 4 m);
//! - the SLAM pose drifts.
//!
//! Pixel sizes are given for a 640-pixel-wide image and scale with width.

use cograph_core::simulation::robots::gaussian;
use cograph_core::table::{Domain, EmbeddingTable};
use rand::seq::IndexedRandom;
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use crate::frames::{Camera, Pose};

/// The sensor and segmenter error model of a rendered run. All rates are
/// probabilities per instance and frame unless said otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseModel {
    /// σ of the depth noise, metres per metre of depth.
    pub depth_noise: f32,
    /// σ of the depth noise that grows with range: metres per metre².
    pub depth_noise_quadratic: f32,
    /// Chance that a pixel at a depth edge (a neighbour 10% nearer or
    /// farther) reads no depth.
    pub edge_holes: f32,
    /// Blobs of missing depth per frame (mean; 4 to 16 pixels across).
    pub hole_blobs: f32,
    /// σ of the random walk added to the recorded positions, metres per view.
    pub pose_drift: f32,
    /// A visible object is not detected.
    pub miss_rate: f32,
    /// A mask is eroded by 1 to `erode_px` pixels.
    pub erode_rate: f32,
    /// See `erode_rate`.
    pub erode_px: f32,
    /// A mask bleeds 1 to `bleed_px` pixels past the outline, over the
    /// background and neighbouring objects.
    pub bleed_rate: f32,
    /// See `bleed_rate`.
    pub bleed_px: f32,
    /// A detection carries another class's label.
    pub confusion_rate: f32,
    /// Of confusions, the share that goes to one of the `similar_classes`
    /// classes nearest by name (the rest: any indoor class).
    pub confusion_similar: f32,
    /// See `confusion_similar`.
    pub similar_classes: usize,
    /// An object is split into two instances along its longer image axis.
    pub split_rate: f32,
    /// The second part of a split carries a confused label.
    pub split_relabel: f32,
    /// Two objects that touch in the image come out as one instance (per
    /// touching pair and frame): the larger's label, the mean feature.
    pub merge_rate: f32,
    /// False detections starting per frame (mean), each on a wall or the
    /// floor, 0.1 to 0.3 m across, with a random label and feature.
    pub spurious_rate: f32,
    /// A false detection lasts 1 to this many consecutive frames.
    pub spurious_frames: usize,
    /// Norm of the Gaussian noise added to each view's unit feature before
    /// it is normalised again.
    pub feature_noise: f32,
}

impl Default for NoiseModel {
    fn default() -> Self {
        Self::clean()
    }
}

impl NoiseModel {
    /// No noise at all: the renderer's perfect view.
    pub fn clean() -> Self {
        Self {
            depth_noise: 0.0,
            depth_noise_quadratic: 0.0,
            edge_holes: 0.0,
            hole_blobs: 0.0,
            pose_drift: 0.0,
            miss_rate: 0.0,
            erode_rate: 0.0,
            erode_px: 2.0,
            bleed_rate: 0.0,
            bleed_px: 3.0,
            confusion_rate: 0.0,
            confusion_similar: 0.8,
            similar_classes: 5,
            split_rate: 0.0,
            split_relabel: 0.5,
            merge_rate: 0.0,
            spurious_rate: 0.0,
            spurious_frames: 2,
            feature_noise: 0.0,
        }
    }

    /// A real segmenter's errors, at rates typical of the pipelines above.
    pub fn noisy() -> Self {
        Self {
            depth_noise_quadratic: 0.0016,
            edge_holes: 0.5,
            hole_blobs: 2.0,
            pose_drift: 0.002,
            miss_rate: 0.1,
            erode_rate: 0.2,
            bleed_rate: 0.5,
            confusion_rate: 0.15,
            split_rate: 0.08,
            merge_rate: 0.15,
            spurious_rate: 0.3,
            feature_noise: 0.3,
            ..Self::clean()
        }
    }

    /// A preset by name: `clean` or `noisy`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "clean" => Some(Self::clean()),
            "noisy" => Some(Self::noisy()),
            _ => None,
        }
    }

    /// Sets one parameter by its name (as in JSON) from text.
    pub fn set(&mut self, name: &str, value: &str) -> Result<(), String> {
        let mut doc = serde_json::to_value(&*self).map_err(|e| e.to_string())?;
        let fields = doc
            .as_object_mut()
            .ok_or_else(|| "the noise model is not an object".to_string())?;
        if !fields.contains_key(name) {
            let names: Vec<&String> = fields.keys().collect();
            return Err(format!("no noise parameter {name:?}; there are {names:?}"));
        }
        let parsed: serde_json::Value = serde_json::from_str(value)
            .map_err(|_| format!("{name}: {value:?} is not a number"))?;
        fields.insert(name.to_string(), parsed);
        let next: Self = serde_json::from_value(doc).map_err(|e| format!("{name}: {e}"))?;
        next.validate()?;
        *self = next;
        Ok(())
    }

    /// Checks that rates are probabilities and sizes are not negative.
    pub fn validate(&self) -> Result<(), String> {
        let rates = [
            ("edge_holes", self.edge_holes),
            ("miss_rate", self.miss_rate),
            ("erode_rate", self.erode_rate),
            ("bleed_rate", self.bleed_rate),
            ("confusion_rate", self.confusion_rate),
            ("confusion_similar", self.confusion_similar),
            ("split_rate", self.split_rate),
            ("split_relabel", self.split_relabel),
            ("merge_rate", self.merge_rate),
        ];
        for (name, r) in rates {
            if !(0.0..=1.0).contains(&r) {
                return Err(format!("{name} must lie in 0..=1, not {r}"));
            }
        }
        let sizes = [
            ("depth_noise", self.depth_noise),
            ("depth_noise_quadratic", self.depth_noise_quadratic),
            ("hole_blobs", self.hole_blobs),
            ("pose_drift", self.pose_drift),
            ("erode_px", self.erode_px),
            ("bleed_px", self.bleed_px),
            ("spurious_rate", self.spurious_rate),
            ("feature_noise", self.feature_noise),
        ];
        for (name, s) in sizes {
            if !(s.is_finite() && s >= 0.0) {
                return Err(format!("{name} must be a number ≥ 0, not {s}"));
            }
        }
        Ok(())
    }
}

/// One detection of a view: its label and unit feature.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// Label index.
    pub label: u16,
    /// Feature.
    pub feature: Vec<f32>,
    /// The object it shows (`None`: a false detection); for the error model.
    pub object: Option<usize>,
}

/// A view as the segmenter reports it: depth (metres, 0 = none) and the
/// instance of each pixel (0 = none, k = `detections[k - 1]`).
#[derive(Clone, Debug, PartialEq)]
pub struct Labelling {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Depth per pixel, metres.
    pub depth: Vec<f32>,
    /// Instance per pixel.
    pub instance: Vec<u8>,
    /// The instances.
    pub detections: Vec<Detection>,
}

/// A false detection that lasts a few frames.
#[derive(Clone, Debug)]
struct Phantom {
    point: [f32; 3],
    radius: f32,
    label: u16,
    feature: Vec<f32>,
    frames_left: usize,
}

/// The error model at work over one run: its state across frames (false
/// detections that last) and what it needs of the table.
pub struct Damage<'a> {
    model: &'a NoiseModel,
    table: &'a EmbeddingTable,
    views: &'a [Vec<usize>],
    // For each class, the classes it is mistaken for most.
    similar: Vec<Vec<u16>>,
    indoor: Vec<u16>,
    phantoms: Vec<Phantom>,
    // Pixel sizes scale with the image width.
    scale: f32,
}

impl<'a> Damage<'a> {
    /// The model for a run of `camera` whose objects' features come from
    /// `views` (description rows per class).
    pub fn new(
        model: &'a NoiseModel,
        table: &'a EmbeddingTable,
        views: &'a [Vec<usize>],
        camera: &Camera,
    ) -> Self {
        let names = table.name_rows();
        let indoor: Vec<u16> = (0..table.classes.len())
            .filter(|&c| {
                table.classes[c].domain == Domain::Indoor
                    && views.get(c).is_some_and(|rows| !rows.is_empty())
            })
            .map(|c| c as u16)
            .collect();
        let similar = (0..table.classes.len())
            .map(|c| {
                let Some(own) = names[c] else {
                    return Vec::new();
                };
                let mut near: Vec<(f32, u16)> = indoor
                    .iter()
                    .filter(|&&o| o as usize != c)
                    .filter_map(|&o| {
                        let row = names[o as usize]?;
                        let s =
                            cograph_core::vector::dot(table.embedding(own), table.embedding(row));
                        Some((s, o))
                    })
                    .collect();
                near.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
                near.into_iter()
                    .take(model.similar_classes)
                    .map(|(_, o)| o)
                    .collect()
            })
            .collect();
        Self {
            model,
            table,
            views,
            similar,
            indoor,
            phantoms: Vec::new(),
            scale: camera.width as f32 / 640.0,
        }
    }

    /// Whether the model changes nothing (the view stays as rendered).
    pub fn is_clean(&self) -> bool {
        let m = self.model;
        m.depth_noise_quadratic == 0.0
            && m.edge_holes == 0.0
            && m.hole_blobs == 0.0
            && m.miss_rate == 0.0
            && m.erode_rate == 0.0
            && m.bleed_rate == 0.0
            && m.confusion_rate == 0.0
            && m.split_rate == 0.0
            && m.merge_rate == 0.0
            && m.spurious_rate == 0.0
            && m.feature_noise == 0.0
    }

    /// Damages one view seen from `pose` with `camera`.
    pub fn apply(
        &mut self,
        view: &mut Labelling,
        camera: &Camera,
        pose: &Pose,
        rng: &mut impl RngCore,
    ) {
        let m = self.model;
        if view.detections.len() > 1 && m.merge_rate > 0.0 {
            merge_touching(view, m.merge_rate, rng);
        }
        if m.split_rate > 0.0 {
            for k in 1..=view.detections.len() {
                if rng.random::<f32>() < m.split_rate {
                    self.split(view, k as u8, rng);
                }
            }
        }
        let pixels = |px: f32, rng: &mut dyn RngCore| -> usize {
            let max = (px * self.scale).round().max(1.0) as usize;
            rng.random_range(1..=max)
        };
        for k in 1..=view.detections.len() {
            let k = k as u8;
            if rng.random::<f32>() < m.miss_rate {
                view.instance
                    .iter_mut()
                    .filter(|i| **i == k)
                    .for_each(|i| *i = 0);
            } else if rng.random::<f32>() < m.erode_rate {
                let r = pixels(m.erode_px, rng);
                grow(view, k, r, false);
            } else if rng.random::<f32>() < m.bleed_rate {
                let r = pixels(m.bleed_px, rng);
                grow(view, k, r, true);
            }
        }
        for d in &mut view.detections {
            if d.object.is_some() && rng.random::<f32>() < m.confusion_rate {
                d.label = self.confused(d.label, rng);
            }
        }
        self.spurious(view, camera, pose, rng);
        if m.feature_noise > 0.0 {
            let sigma = m.feature_noise / (self.table.dim as f32).sqrt();
            for d in &mut view.detections {
                d.feature
                    .iter_mut()
                    .for_each(|x| *x += gaussian(rng) * sigma);
                cograph_core::vector::normalize(&mut d.feature);
            }
        }
        self.damage_depth(view, rng);
        compact(view);
    }

    // Another label for `label`: mostly a similar class.
    fn confused(&self, label: u16, rng: &mut impl RngCore) -> u16 {
        let similar = self.similar.get(label as usize).map_or(&[][..], |s| &s[..]);
        let pick = if rng.random::<f32>() < self.model.confusion_similar {
            similar.choose(rng)
        } else {
            self.indoor.choose(rng)
        };
        pick.copied().unwrap_or(label)
    }

    // A feature of one more view of `class`.
    fn feature_of(&self, class: usize, rng: &mut impl RngCore) -> Vec<f32> {
        match self.views.get(class).and_then(|rows| rows.choose(rng)) {
            Some(&row) => self.table.embedding(row).to_vec(),
            None => vec![0.0; self.table.dim],
        }
    }

    // Splits instance `k` in two across its longer image axis.
    fn split(&self, view: &mut Labelling, k: u8, rng: &mut impl RngCore) {
        if view.detections.len() >= 254 {
            return;
        }
        let w = view.width;
        let (mut n, mut su, mut sv) = (0usize, 0usize, 0usize);
        let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
        for (i, _) in view.instance.iter().enumerate().filter(|(_, x)| **x == k) {
            let (u, v) = (i % w, i / w);
            n += 1;
            su += u;
            sv += v;
            lo = [lo[0].min(u), lo[1].min(v)];
            hi = [hi[0].max(u), hi[1].max(v)];
        }
        if n < 2 {
            return;
        }
        let along_u = hi[0] - lo[0] >= hi[1] - lo[1];
        let cut = if along_u { su / n } else { sv / n };
        let source = view.detections[k as usize - 1].clone();
        let mut part = Detection {
            feature: source.object.map_or(source.feature.clone(), |_| {
                self.feature_of(source.label as usize, rng)
            }),
            ..source
        };
        if rng.random::<f32>() < self.model.split_relabel {
            part.label = self.confused(part.label, rng);
        }
        view.detections.push(part);
        let new = view.detections.len() as u8;
        for (i, x) in view.instance.iter_mut().enumerate() {
            let c = if along_u { i % w } else { i / w };
            if *x == k && c > cut {
                *x = new;
            }
        }
    }

    // Starts new false detections and paints the live ones.
    fn spurious(
        &mut self,
        view: &mut Labelling,
        camera: &Camera,
        pose: &Pose,
        rng: &mut impl RngCore,
    ) {
        let m = self.model;
        let (w, h) = (view.width, view.height);
        for _ in 0..poisson(m.spurious_rate, rng) {
            // A background pixel with depth: a wall or the floor.
            for _ in 0..50 {
                let i = rng.random_range(0..w * h);
                let z = view.depth[i];
                if view.instance[i] != 0 || z <= 0.0 {
                    continue;
                }
                let c = camera.back_project((i % w) as f32, (i / w) as f32, z);
                let Some(&label) = self.indoor.choose(rng) else {
                    break;
                };
                self.phantoms.push(Phantom {
                    point: pose.apply(c),
                    radius: rng.random_range(0.05..0.15),
                    label,
                    feature: self.feature_of(label as usize, rng),
                    frames_left: rng.random_range(1..=m.spurious_frames.max(1)),
                });
                break;
            }
        }
        let rot = pose.matrix();
        for p in &mut self.phantoms {
            p.frames_left -= 1;
            let local = rot.transpose() * (nalgebra::Vector3::from(p.point) - pose.translation);
            if local.z < 0.3 || view.detections.len() >= 254 {
                continue;
            }
            let (u, v) = (
                camera.fx * local.x / local.z + camera.cx,
                camera.fy * local.y / local.z + camera.cy,
            );
            let r = p.radius * camera.fx / local.z;
            let k = view.detections.len() as u8 + 1;
            let mut painted = false;
            let (u0, u1) = (
                (u - r).max(0.0) as usize,
                ((u + r).ceil().max(0.0) as usize).min(w),
            );
            let (v0, v1) = (
                (v - r).max(0.0) as usize,
                ((v + r).ceil().max(0.0) as usize).min(h),
            );
            for y in v0..v1 {
                for x in u0..u1 {
                    let i = y * w + x;
                    let near = (x as f32 - u).hypot(y as f32 - v) <= r;
                    // On the surface it sits on, not on what is in front.
                    if near && view.instance[i] == 0 && (view.depth[i] - local.z).abs() < 0.3 {
                        view.instance[i] = k;
                        painted = true;
                    }
                }
            }
            if painted {
                view.detections.push(Detection {
                    label: p.label,
                    feature: p.feature.clone(),
                    object: None,
                });
            }
        }
        self.phantoms.retain(|p| p.frames_left > 0);
    }

    // Range-dependent noise and holes.
    fn damage_depth(&self, view: &mut Labelling, rng: &mut impl RngCore) {
        let m = self.model;
        let (w, h) = (view.width, view.height);
        if m.edge_holes > 0.0 {
            let before = view.depth.clone();
            for y in 0..h {
                for x in 0..w {
                    let z = before[y * w + x];
                    let edge = [(1, 0), (0, 1), (-1, 0), (0, -1)].iter().any(|&(dx, dy)| {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx < 0 || ny < 0 || nx >= w as i64 || ny >= h as i64 {
                            return false;
                        }
                        let n = before[ny as usize * w + nx as usize];
                        (n - z).abs() > 0.1 * z.max(n)
                    });
                    if z > 0.0 && edge && rng.random::<f32>() < m.edge_holes {
                        view.depth[y * w + x] = 0.0;
                    }
                }
            }
        }
        for _ in 0..poisson(m.hole_blobs, rng) {
            let r = rng.random_range(2.0..8.0) * self.scale;
            let (cu, cv) = (rng.random_range(0..w) as f32, rng.random_range(0..h) as f32);
            for y in (cv - r).max(0.0) as usize..((cv + r).ceil() as usize).min(h) {
                for x in (cu - r).max(0.0) as usize..((cu + r).ceil() as usize).min(w) {
                    if (x as f32 - cu).hypot(y as f32 - cv) <= r {
                        view.depth[y * w + x] = 0.0;
                    }
                }
            }
        }
        if m.depth_noise_quadratic > 0.0 {
            for z in view.depth.iter_mut().filter(|z| **z > 0.0) {
                *z = (*z + gaussian(rng) * m.depth_noise_quadratic * *z * *z).max(0.0);
            }
        }
    }
}

// A Poisson draw of mean `mean` (Knuth's method: means here are small).
fn poisson(mean: f32, rng: &mut impl RngCore) -> usize {
    if mean <= 0.0 {
        return 0;
    }
    let limit = (-mean).exp();
    let (mut k, mut p) = (0, rng.random::<f32>());
    while p > limit && k < 100 {
        k += 1;
        p *= rng.random::<f32>();
    }
    k
}

// Fuses instances of objects that touch in the image, pair by pair with
// chance `rate`: the larger's label, the mean feature.
fn merge_touching(view: &mut Labelling, rate: f32, rng: &mut impl RngCore) {
    let (w, h) = (view.width, view.height);
    let mut pairs = std::collections::BTreeSet::new();
    for y in 0..h {
        for x in 0..w {
            let a = view.instance[y * w + x];
            if a == 0 {
                continue;
            }
            for (nx, ny) in [(x + 1, y), (x, y + 1)] {
                if nx < w && ny < h {
                    let b = view.instance[ny * w + nx];
                    if b != 0 && b != a {
                        pairs.insert((a.min(b), a.max(b)));
                    }
                }
            }
        }
    }
    let n = view.detections.len();
    let mut parent: Vec<u8> = (0..=n as u8).collect();
    let root = |parent: &[u8], mut k: u8| {
        while parent[k as usize] != k {
            k = parent[k as usize];
        }
        k
    };
    let mut size = vec![0usize; n + 1];
    view.instance.iter().for_each(|&k| size[k as usize] += 1);
    for (a, b) in pairs {
        if rng.random::<f32>() >= rate {
            continue;
        }
        let (ra, rb) = (root(&parent, a), root(&parent, b));
        if ra == rb {
            continue;
        }
        // The larger keeps its label; the feature is the sum of both.
        let (keep, gone) = if size[ra as usize] >= size[rb as usize] {
            (ra, rb)
        } else {
            (rb, ra)
        };
        parent[gone as usize] = keep;
        size[keep as usize] += size[gone as usize];
        let taken = view.detections[gone as usize - 1].feature.clone();
        let kept = &mut view.detections[keep as usize - 1].feature;
        kept.iter_mut().zip(&taken).for_each(|(x, y)| *x += y);
    }
    for d in &mut view.detections {
        cograph_core::vector::normalize(&mut d.feature);
    }
    for x in &mut view.instance {
        *x = root(&parent, *x);
    }
}

// Erodes (`bleed` false) or dilates instance `k`'s mask by `r` pixels
// (4-neighbour steps); a bleeding mask takes over whatever it covers.
fn grow(view: &mut Labelling, k: u8, r: usize, bleed: bool) {
    let (w, h) = (view.width, view.height);
    // The mask's box: each step looks one pixel around it, not at the image.
    let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
    for (i, _) in view.instance.iter().enumerate().filter(|(_, x)| **x == k) {
        let (x, y) = (i % w, i / w);
        lo = [lo[0].min(x), lo[1].min(y)];
        hi = [hi[0].max(x), hi[1].max(y)];
    }
    if lo[0] > hi[0] {
        return;
    }
    let mut changed = Vec::new();
    for _ in 0..r {
        let (x0, y0) = (lo[0].saturating_sub(1), lo[1].saturating_sub(1));
        let (x1, y1) = ((hi[0] + 1).min(w - 1), (hi[1] + 1).min(h - 1));
        // Judged against the mask before this step, applied after.
        changed.clear();
        for y in y0..=y1 {
            for x in x0..=x1 {
                let i = y * w + x;
                if (view.instance[i] == k) == bleed {
                    continue;
                }
                let touches = [(1i64, 0i64), (0, 1), (-1, 0), (0, -1)]
                    .iter()
                    .any(|&(dx, dy)| {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        let inside = nx >= 0 && ny >= 0 && nx < w as i64 && ny < h as i64;
                        let n = if inside {
                            view.instance[ny as usize * w + nx as usize]
                        } else {
                            0
                        };
                        (n == k) == bleed
                    });
                if touches {
                    changed.push(i);
                }
            }
        }
        for &i in &changed {
            view.instance[i] = if bleed { k } else { 0 };
        }
        if bleed {
            (lo, hi) = ([x0, y0], [x1, y1]);
        }
    }
}

// Drops instances left without pixels and numbers the rest 1.. in order.
fn compact(view: &mut Labelling) {
    let mut used = vec![false; view.detections.len() + 1];
    view.instance.iter().for_each(|&k| used[k as usize] = true);
    let mut map = vec![0u8; view.detections.len() + 1];
    let mut kept = Vec::new();
    for (k, d) in view.detections.drain(..).enumerate() {
        if used[k + 1] {
            kept.push(d);
            map[k + 1] = kept.len() as u8;
        }
    }
    view.detections = kept;
    view.instance.iter_mut().for_each(|k| *k = map[*k as usize]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use cograph_core::shipped;
    use cograph_core::simulation::robots::view_rows;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    // A 40 × 30 view of a wall 5 m ahead and two touching objects 2 m
    // ahead: object 0 (class 0) at u 5..15, object 1 (class 1) at u 15..25,
    // both at v 5..15.
    fn view(table: &EmbeddingTable) -> Labelling {
        let (w, h) = (40, 30);
        let mut depth = vec![5.0; w * h];
        let mut instance = vec![0u8; w * h];
        for v in 5..15 {
            for u in 5..25 {
                depth[v * w + u] = 2.0;
                instance[v * w + u] = if u < 15 { 1 } else { 2 };
            }
        }
        let detections = (0..2)
            .map(|o| Detection {
                label: o as u16,
                feature: table.embedding(o).to_vec(),
                object: Some(o),
            })
            .collect();
        Labelling {
            width: w,
            height: h,
            depth,
            instance,
            detections,
        }
    }

    // `view` damaged once by `model`.
    fn damaged(model: &NoiseModel, seed: u64) -> (Labelling, Labelling) {
        let table = shipped::table();
        let views = view_rows(&table, 0, 1);
        let camera = Camera::scaled(40, 30);
        let mut damage = Damage::new(model, &table, &views, &camera);
        let clean = view(&table);
        let mut v = clean.clone();
        let pose = Pose::looking(0.0, [0.0, 0.0, 1.0], 0.0);
        damage.apply(&mut v, &camera, &pose, &mut ChaCha8Rng::seed_from_u64(seed));
        (clean, v)
    }

    fn pixels(v: &Labelling, k: u8) -> usize {
        v.instance.iter().filter(|&&x| x == k).count()
    }

    #[test]
    fn parameters_are_set_by_name_and_bad_ones_are_refused() {
        let table = shipped::table();
        let views = view_rows(&table, 0, 1);
        for (model, clean) in [(NoiseModel::clean(), true), (NoiseModel::noisy(), false)] {
            assert_eq!(
                Damage::new(&model, &table, &views, &Camera::vga()).is_clean(),
                clean
            );
        }
        let mut m = NoiseModel::clean();
        m.set("bleed_rate", "0.7").unwrap();
        assert_eq!(m.bleed_rate, 0.7);
        let err = m.set("bleed", "0.7").unwrap_err();
        assert!(
            err.contains("bleed_rate") && err.contains("miss_rate"),
            "{err}"
        );
        assert!(m.set("miss_rate", "1.5").unwrap_err().contains("0..=1"));
        assert!(
            m.set("miss_rate", "often")
                .unwrap_err()
                .contains("not a number")
        );
        assert!(m.set("spurious_frames", "-1").is_err());
        assert_eq!(m.bleed_rate, 0.7, "a refused setting changes nothing");
        assert_eq!(NoiseModel::preset("noisy"), Some(NoiseModel::noisy()));
        assert_eq!(NoiseModel::preset("foggy"), None);
    }

    #[test]
    fn masks_bleed_onto_what_lies_behind_or_erode() {
        let bleed = NoiseModel {
            bleed_rate: 1.0,
            ..NoiseModel::clean()
        };
        let (clean, v) = damaged(&bleed, 1);
        assert_eq!(v.detections.len(), 2);
        let grown: Vec<usize> = (0..v.instance.len())
            .filter(|&i| v.instance[i] != 0 && clean.instance[i] == 0)
            .collect();
        assert!(!grown.is_empty());
        assert!(
            grown.iter().all(|&i| v.depth[i] == 5.0),
            "on the wall behind"
        );
        let erode = NoiseModel {
            erode_rate: 1.0,
            ..NoiseModel::clean()
        };
        let (_, v) = damaged(&erode, 1);
        assert!(pixels(&v, 1) < 100 && pixels(&v, 2) < 100);
        let miss = NoiseModel {
            miss_rate: 1.0,
            ..NoiseModel::clean()
        };
        let (_, v) = damaged(&miss, 1);
        assert!(v.detections.is_empty() && v.instance.iter().all(|&k| k == 0));
    }

    #[test]
    fn objects_split_in_two_and_touching_ones_fuse() {
        let split = NoiseModel {
            split_rate: 1.0,
            split_relabel: 0.0,
            ..NoiseModel::clean()
        };
        let (_, v) = damaged(&split, 2);
        assert_eq!(v.detections.len(), 4);
        for o in 0..2 {
            let parts: Vec<&Detection> = v
                .detections
                .iter()
                .filter(|d| d.object == Some(o))
                .collect();
            assert_eq!(parts.len(), 2, "object {o}");
            assert!(parts.iter().all(|d| d.label == o as u16));
        }
        assert_eq!((1..=4).map(|k| pixels(&v, k)).sum::<usize>(), 200);
        let merge = NoiseModel {
            merge_rate: 1.0,
            ..NoiseModel::clean()
        };
        let (_, v) = damaged(&merge, 2);
        assert_eq!(v.detections.len(), 1);
        assert_eq!(pixels(&v, 1), 200);
        let f = &v.detections[0].feature;
        assert!((cograph_core::vector::norm(f) - 1.0).abs() < 1e-5);
    }

    #[test]
    fn labels_are_confused_mostly_with_similar_classes() {
        let table = shipped::table();
        let model = NoiseModel {
            confusion_rate: 1.0,
            ..NoiseModel::clean()
        };
        let views = view_rows(&table, 0, 1);
        let camera = Camera::scaled(40, 30);
        let mut damage = Damage::new(&model, &table, &views, &camera);
        let similar = damage.similar[0].clone();
        assert_eq!(similar.len(), 5);
        let (mut near, mut changed) = (0, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let pose = Pose::looking(0.0, [0.0, 0.0, 1.0], 0.0);
        for _ in 0..200 {
            let mut v = view(&table);
            damage.apply(&mut v, &camera, &pose, &mut rng);
            let d = &v.detections[0];
            changed += usize::from(d.label != 0);
            near += usize::from(similar.contains(&d.label));
        }
        assert!(changed >= 195, "{changed}");
        assert!(
            (130..=190).contains(&near),
            "{near} of 200 to a similar class"
        );
    }

    #[test]
    fn false_detections_land_on_the_background_and_depth_loses_its_edges() {
        let model = NoiseModel {
            spurious_rate: 5.0,
            ..NoiseModel::clean()
        };
        let (clean, v) = damaged(&model, 3);
        let phantoms: Vec<u8> = (1..=v.detections.len() as u8)
            .filter(|&k| v.detections[k as usize - 1].object.is_none())
            .collect();
        assert!(!phantoms.is_empty());
        for i in 0..v.instance.len() {
            if phantoms.contains(&v.instance[i]) {
                assert_eq!(clean.instance[i], 0, "pixel {i} was the wall");
            }
        }
        let holes = NoiseModel {
            edge_holes: 1.0,
            ..NoiseModel::clean()
        };
        let (clean, v) = damaged(&holes, 3);
        let lost: Vec<usize> = (0..v.depth.len()).filter(|&i| v.depth[i] == 0.0).collect();
        // The outline of the objects' block on both sides of the edge: its
        // boundary (56 pixels) and the wall's pixels beside it (60; the
        // corners have no neighbour in the block).
        assert_eq!(lost.len(), 56 + 60);
        assert!(lost.iter().all(|&i| {
            let (u, w) = (i % 40, i / 40);
            (4..=25).contains(&u) && (4..=15).contains(&w)
        }));
        assert_eq!(clean.depth[0], v.depth[0]);
    }
}

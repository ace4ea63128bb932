//! [`Transform`]: where a robot's frame sits in the global frame.

use nalgebra::{Matrix2, Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// A robot frame in the global frame: `p_global = Rz(yaw) p_local + translation`.
/// Indoors the floor is level, so only yaw is estimated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Rotation about z, radians.
    pub yaw: f32,
    /// Translation, metres.
    pub translation: [f32; 3],
}

impl Transform {
    /// The global frame itself.
    pub const IDENTITY: Self = Self {
        yaw: 0.0,
        translation: [0.0; 3],
    };

    fn rotation(&self) -> Rotation3<f32> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw)
    }

    /// `Rz(yaw) p`, without the translation.
    pub fn rotate(&self, p: [f32; 3]) -> [f32; 3] {
        (self.rotation() * Vector3::from(p)).into()
    }

    /// A local point in the global frame.
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        let r = self.rotate(p);
        [
            r[0] + self.translation[0],
            r[1] + self.translation[1],
            r[2] + self.translation[2],
        ]
    }

    /// The transform back: `self.inverse().apply(self.apply(p)) == p`.
    pub fn inverse(&self) -> Self {
        let back = Self {
            yaw: -self.yaw,
            translation: [0.0; 3],
        };
        let t = back.rotate(self.translation);
        Self {
            yaw: -self.yaw,
            translation: [-t[0], -t[1], -t[2]],
        }
    }

    /// `self` after `inner`: `self.then_after(inner).apply(p) == self.apply(inner.apply(p))`.
    pub fn then_after(&self, inner: &Self) -> Self {
        Self {
            yaw: self.yaw + inner.yaw,
            translation: self.apply(inner.translation),
        }
    }

    /// The least-squares transform taking each `local` point onto its
    /// `global` partner: with `yaw` given, only the translation (the mean
    /// offset after rotating); without, yaw and translation together (the
    /// 2-D Procrustes problem in xy, solved in closed form, and the mean
    /// offset in z). `None` without a pair.
    pub fn fit(pairs: &[([f32; 3], [f32; 3])], yaw: Option<f32>) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let n = pairs.len() as f64;
        let mut pl = [0.0f64; 3];
        let mut pg = [0.0f64; 3];
        for (l, g) in pairs {
            for j in 0..3 {
                pl[j] += l[j] as f64 / n;
                pg[j] += g[j] as f64 / n;
            }
        }
        let yaw = yaw.unwrap_or_else(|| {
            // H = Σ (l − l̄)(g − ḡ)ᵀ in xy; the best rotation's angle is
            // atan2(H₀₁ − H₁₀, H₀₀ + H₁₁).
            let mut h = Matrix2::<f64>::zeros();
            for (l, g) in pairs {
                let dl = Vector2::new(l[0] as f64 - pl[0], l[1] as f64 - pl[1]);
                let dg = Vector2::new(g[0] as f64 - pg[0], g[1] as f64 - pg[1]);
                h += dl * dg.transpose();
            }
            (h[(0, 1)] - h[(1, 0)]).atan2(h[(0, 0)] + h[(1, 1)]) as f32
        });
        let rot = Self {
            yaw,
            translation: [0.0; 3],
        };
        let r = rot.rotate(pl.map(|x| x as f32));
        Some(Self {
            yaw,
            translation: [
                (pg[0] - r[0] as f64) as f32,
                (pg[1] - r[1] as f64) as f32,
                (pg[2] - r[2] as f64) as f32,
            ],
        })
    }

    /// How far apart `self` and `other` put any of `points` (metres): the
    /// largest distance between the two images of one point.
    pub fn disagreement(&self, other: &Self, points: impl IntoIterator<Item = [f32; 3]>) -> f32 {
        // Each rotation made once, not per point (a robot's every node is
        // asked at each re-alignment check); the same sums as `apply`.
        let (ra, rb) = (self.rotation(), other.rotation());
        let (ta, tb) = (
            Vector3::from(self.translation),
            Vector3::from(other.translation),
        );
        points
            .into_iter()
            .map(|p| {
                let p = Vector3::from(p);
                (ra * p + ta).metric_distance(&(rb * p + tb))
            })
            .fold(0.0, f32::max)
    }

    /// At least [`Self::disagreement`] over any points within `reach` of the
    /// local origin, found without them: the translations' distance plus
    /// how far the rotations' difference (`2 sin(Δyaw/2)` of the radius)
    /// moves a point at `reach`, widened well past `f32` rounding, so that
    /// a bound below a threshold means the points' own figure is below it.
    pub fn disagreement_bound(&self, other: &Self, reach: f32) -> f32 {
        let dt = Vector3::from(self.translation).metric_distance(&Vector3::from(other.translation));
        let turn = 2.0 * ((self.yaw - other.yaw) / 2.0).sin().abs();
        (turn * reach + dt) * 1.001 + 1e-6 * reach + 1e-4
    }

    /// The axis-aligned size, in the global frame, of a local axis-aligned box
    /// of size `s` (the box that holds the rotated box).
    pub fn apply_size(&self, s: [f32; 3]) -> [f32; 3] {
        let r = self.rotation().into_inner().abs();
        (r * Vector3::from(s)).into()
    }
}

/// `a` (radians) wrapped into (−π, π].
pub fn wrap_angle(a: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    let w = a.rem_euclid(tau);
    if w > std::f32::consts::PI { w - tau } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quarter_turn_maps_x_to_y_and_swaps_box_sides() {
        let t = Transform {
            yaw: std::f32::consts::FRAC_PI_2,
            translation: [1.0, 2.0, 3.0],
        };
        let p = t.apply([1.0, 0.0, 0.0]);
        assert!((p[0] - 1.0).abs() < 1e-6 && (p[1] - 3.0).abs() < 1e-6 && p[2] == 3.0);
        let s = t.apply_size([2.0, 1.0, 0.5]);
        assert!((s[0] - 1.0).abs() < 1e-6 && (s[1] - 2.0).abs() < 1e-6 && s[2] == 0.5);
        let back = t.inverse().apply(p);
        assert!((back[0] - 1.0).abs() < 1e-6 && back[1].abs() < 1e-6 && back[2].abs() < 1e-6);
        let twice = t.then_after(&t).apply([0.0; 3]);
        let want = t.apply(t.apply([0.0; 3]));
        assert!((0..3).all(|j| (twice[j] - want[j]).abs() < 1e-5));
    }

    #[test]
    fn fit_recovers_yaw_and_translation_and_keeps_a_given_yaw() {
        let t = Transform {
            yaw: -2.5,
            translation: [4.0, -1.0, 0.3],
        };
        let local = [
            [0.0, 0.0, 1.0],
            [3.0, 1.0, 0.5],
            [-2.0, 4.0, 0.2],
            [1.0, -3.0, 1.1],
        ];
        let pairs: Vec<_> = local.iter().map(|&p| (p, t.apply(p))).collect();
        let got = Transform::fit(&pairs, None).unwrap();
        assert!((got.yaw - t.yaw).abs() < 1e-4, "{got:?}");
        assert!(got.disagreement(&t, local) < 1e-4);
        // A wrong yaw, given, is kept: only the translation is fitted.
        let fixed = Transform::fit(&pairs, Some(0.0)).unwrap();
        assert_eq!(fixed.yaw, 0.0);
        assert!(fixed.disagreement(&t, local) > 1.0);
        assert!(Transform::fit(&[], None).is_none());
    }

    #[test]
    fn disagreement_is_the_largest_distance_between_the_two_images_exactly() {
        let a = Transform {
            yaw: 0.7,
            translation: [1.5, -0.25, 0.1],
        };
        let b = Transform {
            yaw: 0.71,
            translation: [1.52, -0.2, 0.1],
        };
        let points: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                let f = i as f32;
                [(f * 0.37).sin() * 9.0, (f * 0.11).cos() * 7.0, f * 0.01]
            })
            .collect();
        let want = points
            .iter()
            .map(|&p| Vector3::from(a.apply(p)).metric_distance(&Vector3::from(b.apply(p))))
            .fold(0.0, f32::max);
        // The very bits: re-alignment decisions replayed must not change.
        assert_eq!(a.disagreement(&b, points.iter().copied()), want);
        assert!(want > 0.05);
        assert_eq!(a.disagreement(&a, points.iter().copied()), 0.0);
        let reach = points
            .iter()
            .map(|p| Vector3::from(*p).norm())
            .fold(0.0, f32::max);
        let bound = a.disagreement_bound(&b, reach);
        assert!(
            bound >= want && bound < want * 1.5,
            "{bound} against {want}"
        );
    }

    #[test]
    fn disagreement_bound_holds_over_turns_shifts_and_far_points() {
        for i in 0..500 {
            let f = i as f32;
            let a = Transform {
                yaw: (f * 0.731).sin() * 3.1,
                translation: [(f * 0.3).cos() * 50.0, (f * 0.17).sin() * 50.0, f * 0.001],
            };
            let b = Transform {
                yaw: a.yaw + (f * 0.13).cos() * 10f32.powi(-(i % 7)),
                translation: a
                    .translation
                    .map(|t| t + (f * 0.07).sin() * 10f32.powi(-(i % 5))),
            };
            let scale = 10f32.powi(i % 4);
            let points: Vec<[f32; 3]> = (0..20)
                .map(|j| {
                    let g = (i * 20 + j) as f32;
                    [
                        (g * 0.9).sin() * scale,
                        (g * 0.4).cos() * scale,
                        (g * 0.2).sin(),
                    ]
                })
                .collect();
            let reach = points
                .iter()
                .map(|p| Vector3::from(*p).norm())
                .fold(0.0, f32::max);
            let exact = a.disagreement(&b, points);
            assert!(a.disagreement_bound(&b, reach) >= exact, "case {i}");
        }
    }
}

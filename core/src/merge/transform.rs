//! [`Transform`]: where a robot's frame sits in the global frame.

use nalgebra::{Rotation3, Vector3};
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

    /// The axis-aligned size, in the global frame, of a local axis-aligned box
    /// of size `s` (the box that holds the rotated box).
    pub fn apply_size(&self, s: [f32; 3]) -> [f32; 3] {
        let r = self.rotation().into_inner().abs();
        (r * Vector3::from(s)).into()
    }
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
}

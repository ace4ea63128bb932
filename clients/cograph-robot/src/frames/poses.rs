//! [`Pose`] and `poses.txt` in the TUM format: `t x y z qx qy qz qw` per
//! line, the camera's optical frame in the robot's map frame.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

use super::FrameError;

/// Where the camera was: optical frame → robot map frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Timestamp, seconds.
    pub time: f64,
    /// Camera centre, metres.
    pub translation: Vector3<f32>,
    /// Orientation of the optical frame.
    pub rotation: UnitQuaternion<f32>,
}

impl Pose {
    /// A camera at `position` looking horizontally along yaw `heading`
    /// (radians about z, from x), z up: optical z forward, x right, y down.
    pub fn looking(time: f64, position: [f32; 3], heading: f32) -> Self {
        let (s, c) = heading.sin_cos();
        let forward = Vector3::new(c, s, 0.0);
        let right = Vector3::new(s, -c, 0.0);
        let down = Vector3::new(0.0, 0.0, -1.0);
        let m = Matrix3::from_columns(&[right, down, forward]);
        Self {
            time,
            translation: Vector3::from(position),
            rotation: UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
        }
    }

    /// An optical-frame point in the map frame.
    pub fn apply(&self, p: [f32; 3]) -> [f32; 3] {
        (self.rotation * Vector3::from(p) + self.translation).into()
    }

    /// The rotation as a matrix (for applying it to many points).
    pub fn matrix(&self) -> Matrix3<f32> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// One line of `poses.txt`.
    pub fn to_line(&self) -> String {
        let q = self.rotation.quaternion();
        let t = self.translation;
        format!(
            "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
            self.time, t.x, t.y, t.z, q.i, q.j, q.k, q.w
        )
    }
}

/// Parses `poses.txt`: blank lines and `#` comments are skipped.
pub fn parse_poses(text: &str) -> Result<Vec<Pose>, FrameError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |why: &str| FrameError::Invalid(format!("poses.txt line {}: {why}", i + 1));
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|x| x.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| bad(&e.to_string()))?;
        let [time, x, y, z, qx, qy, qz, qw] = v[..] else {
            return Err(bad("expected 8 numbers: t x y z qx qy qz qw"));
        };
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad("not finite"));
        }
        out.push(
            Pose::from_f64(time, [x, y, z], [qx, qy, qz, qw])
                .ok_or_else(|| bad("zero quaternion"))?,
        );
    }
    Ok(out)
}

impl Pose {
    /// The pose of a translation and a quaternion (x, y, z, w) read in f64,
    /// as `poses.txt` and a bag's transforms are; `None` for a zero
    /// quaternion. One conversion for both, so a run reads the same from
    /// either.
    pub fn from_f64(time: f64, t: [f64; 3], q: [f64; 4]) -> Option<Self> {
        let [qx, qy, qz, qw] = q;
        let q = Quaternion::new(qw as f32, qx as f32, qy as f32, qz as f32);
        (q.norm() >= 1e-6).then(|| Pose {
            time,
            translation: Vector3::new(t[0] as f32, t[1] as f32, t[2] as f32),
            rotation: UnitQuaternion::from_quaternion(q),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_survives_its_line_and_looks_where_it_says() {
        let p = Pose::looking(1.5, [1.0, 2.0, 1.2], 0.7);
        let back = parse_poses(&format!("# t x y z qx qy qz qw\n{}\n", p.to_line())).unwrap();
        assert_eq!(back.len(), 1);
        let a = p.apply([0.1, 0.2, 3.0]);
        let b = back[0].apply([0.1, 0.2, 3.0]);
        assert!((0..3).all(|j| (a[j] - b[j]).abs() < 1e-4));
        // One metre along the optical axis is one metre along the heading.
        let f = p.apply([0.0, 0.0, 1.0]);
        assert!((f[0] - 1.0 - 0.7f32.cos()).abs() < 1e-5 && (f[2] - 1.2).abs() < 1e-5);
        assert!(parse_poses("1 2 3").is_err());
        assert!(parse_poses("0 0 0 0 0 0 0 0").is_err());
    }
}

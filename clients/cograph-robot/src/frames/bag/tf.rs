//! [`TfBuffer`]: the transforms of a bag (`/tf`, `/tf_static`, odometry),
//! looked up along the tree like tf2 does: each edge at the asked time,
//! interpolated between the samples around it (linear translation, slerp
//! rotation) when they are close enough, composed in f64.

use std::collections::HashMap;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::messages::Transform;

/// One edge of the tree: the child's pose in its parent over time.
#[derive(Debug, Default)]
struct Edge {
    parent: String,
    // Static edges hold one sample, valid at any time.
    fixed: bool,
    // (time in ns, child → parent), sorted by time once `seal`ed.
    samples: Vec<(i64, Isometry3<f64>)>,
}

/// The transforms of a bag, by child frame.
#[derive(Debug, Default)]
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
}

/// Why a pose could not be found.
#[derive(Debug, PartialEq)]
pub enum Lookup {
    /// No chain of frames joins the two (the frames the camera's chain
    /// reached, from the camera up).
    NoChain(Vec<String>),
    /// The chain exists but an edge has no sample near the time.
    NoSample,
}

/// A ROS transform as an isometry.
pub fn isometry(t: &Transform) -> Isometry3<f64> {
    let q = &t.rotation;
    Isometry3::from_parts(
        Translation3::new(t.translation.x, t.translation.y, t.translation.z),
        UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
    )
}

impl TfBuffer {
    /// Adds `child`'s pose in `parent` at `time` (ns); `fixed`: from
    /// `/tf_static`, true at any time (a later static sample replaces it).
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        time: i64,
        pose: Isometry3<f64>,
        fixed: bool,
    ) -> Result<(), String> {
        let edge = self.edges.entry(child.to_owned()).or_insert_with(|| Edge {
            parent: parent.to_owned(),
            fixed,
            samples: Vec::new(),
        });
        if edge.parent != parent {
            return Err(format!(
                "frame {child:?} has two parents, {:?} and {parent:?}: the transforms are not a tree",
                edge.parent
            ));
        }
        if fixed {
            edge.fixed = true;
            edge.samples.clear();
        }
        // A moving sample of a frame fixed by /tf_static is left out.
        if !edge.fixed || fixed {
            edge.samples.push((time, pose));
        }
        Ok(())
    }

    /// Sorts the samples by time: call once every sample is in.
    pub fn seal(&mut self) {
        for e in self.edges.values_mut() {
            e.samples.sort_by_key(|(t, _)| *t);
        }
    }

    /// `frame`'s pose in `root` at `time` (ns); `tolerance`: how far the
    /// nearest sample may be when none lies on each side, `max_gap`: how far
    /// apart the two samples around `time` may be to interpolate.
    pub fn lookup(
        &self,
        root: &str,
        frame: &str,
        time: i64,
        tolerance: i64,
        max_gap: i64,
    ) -> Result<Isometry3<f64>, Lookup> {
        let mut pose: Option<Isometry3<f64>> = None;
        let mut at = frame;
        let mut seen = vec![frame.to_owned()];
        while at != root {
            let Some(edge) = self.edges.get(at) else {
                return Err(Lookup::NoChain(seen));
            };
            if seen.contains(&edge.parent) {
                return Err(Lookup::NoChain(seen));
            }
            let step = edge.at(time, tolerance, max_gap).ok_or(Lookup::NoSample)?;
            // The first edge alone is its own sample, bit for bit.
            pose = Some(pose.map_or(step, |p| step * p));
            at = &edge.parent;
            seen.push(at.to_owned());
        }
        Ok(pose.unwrap_or_else(Isometry3::identity))
    }

    /// Whether a chain joins `frame` to `root` at some time.
    pub fn chain(&self, root: &str, frame: &str) -> Result<(), Lookup> {
        match self.lookup(root, frame, 0, i64::MAX, i64::MAX) {
            Err(Lookup::NoChain(seen)) => Err(Lookup::NoChain(seen)),
            _ => Ok(()),
        }
    }
}

impl Edge {
    fn at(&self, time: i64, tolerance: i64, max_gap: i64) -> Option<Isometry3<f64>> {
        if self.fixed {
            return self.samples.last().map(|(_, p)| *p);
        }
        let i = self.samples.partition_point(|(t, _)| *t < time);
        let after = self.samples.get(i);
        if let Some((t, p)) = after
            && *t == time
        {
            return Some(*p);
        }
        let before = i.checked_sub(1).and_then(|j| self.samples.get(j));
        match (before, after) {
            (Some((ta, a)), Some((tb, b))) if tb.saturating_sub(*ta) <= max_gap => {
                let s = (time - ta) as f64 / (tb - ta) as f64;
                Some(a.lerp_slerp(b, s))
            }
            (b, a) => [b, a]
                .into_iter()
                .flatten()
                .filter(|(t, _)| t.abs_diff(time) <= tolerance.unsigned_abs())
                .min_by_key(|(t, _)| t.abs_diff(time))
                .map(|(_, p)| *p),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn at(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::new(Vector3::new(x, 0.0, 0.0), Vector3::new(0.0, 0.0, yaw))
    }

    #[test]
    fn a_chain_is_composed_interpolated_and_refused_where_it_breaks() {
        let mut tf = TfBuffer::default();
        tf.insert("map", "odom", 0, at(1.0, 0.0), true).unwrap();
        tf.insert("odom", "base", 0, at(0.0, 0.0), false).unwrap();
        tf.insert("odom", "base", 1_000, at(2.0, 1.0), false)
            .unwrap();
        tf.insert("base", "camera", 5, at(0.5, 0.0), true).unwrap();
        tf.seal();
        // Half way: x = 1 (odom) + 1 (base) + 0.5 rotated by yaw 0.5.
        let p = tf.lookup("map", "camera", 500, 10, 10_000).unwrap();
        let want = 2.0 + 0.5 * 0.5f64.cos();
        assert!((p.translation.x - want).abs() < 1e-12, "{p}");
        assert!((p.rotation.angle() - 0.5).abs() < 1e-12);
        // An exact sample is used as it is.
        let p = tf.lookup("odom", "base", 1_000, 0, 0).unwrap();
        assert_eq!(p, at(2.0, 1.0));
        // Samples too far apart to interpolate, none near enough.
        assert_eq!(
            tf.lookup("map", "camera", 500, 10, 100),
            Err(Lookup::NoSample)
        );
        // Past the last sample, within the tolerance.
        assert!(tf.lookup("map", "camera", 1_005, 10, 100).is_ok());
        assert!(matches!(
            tf.lookup("world", "camera", 0, 10, 100),
            Err(Lookup::NoChain(s)) if s == ["camera", "base", "odom", "map"]
        ));
        assert!(tf.insert("map", "base", 0, at(0.0, 0.0), false).is_err());
    }
}

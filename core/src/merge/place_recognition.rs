//! [`PlaceRecognizer`]: which of a robot's nodes the global map has seen
//! (feature matches), and where the robot's frame must sit for those matches
//! to coincide (the translation vote).

use super::{GlobalMap, GlobalNodeId, MergeConfig, Transform};
use crate::vector::dot;

/// A robot node as recognition sees it.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// Centre in the robot's frame.
    pub position: [f32; 3],
    /// Unit-norm feature in the matching space.
    pub feature: &'a [f32],
}

/// What one recognition attempt found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Recognition {
    /// Pairs (robot node, global node) with cosine at or above τ_sim.
    pub matched_pairs: usize,
    /// The best translation and its inliers, when the vote ran.
    pub best: Option<(Transform, usize)>,
}

impl Recognition {
    /// The transform, when it has the inliers `config` asks for.
    pub fn accepted(&self, config: &MergeConfig) -> Option<(Transform, usize)> {
        self.best.filter(|&(_, inliers)| {
            self.matched_pairs >= config.n_match && inliers >= config.n_inlier
        })
    }
}

/// Matches a robot's nodes against the global map and votes on the translation.
#[derive(Clone, Copy, Debug)]
pub struct PlaceRecognizer<'a> {
    config: &'a MergeConfig,
}

// A candidate pair for the vote: robot node index, global node, cosine, the
// rotated local centre and the global centre.
struct Pair {
    obs: usize,
    global: GlobalNodeId,
    cos: f32,
    rotated: [f32; 3],
    target: [f32; 3],
}

impl<'a> PlaceRecognizer<'a> {
    /// A recognizer with `config`'s thresholds.
    pub fn new(config: &'a MergeConfig) -> Self {
        Self { config }
    }

    /// Compares every observation with every global node, keeps the matches
    /// (cosine ≥ τ_sim, at most `max_matches_per_node` per observation), and
    /// with at least N_match of them, lets each match propose a translation
    /// under rotation `yaw`; the proposal that most matches agree with (within
    /// d_merge, one global node per observation and back) wins, refined by
    /// least squares over its inliers.
    pub fn recognize(&self, robot: &[Observation<'_>], map: &GlobalMap, yaw: f32) -> Recognition {
        let rot = Transform {
            yaw,
            translation: [0.0; 3],
        };
        let mut pairs = Vec::new();
        for (i, o) in robot.iter().enumerate() {
            let mut best: Vec<(f32, GlobalNodeId, [f32; 3])> = map
                .nodes()
                .filter_map(|g| {
                    let c = dot(o.feature, &g.match_feature);
                    (c >= self.config.tau_sim).then_some((c, g.id, g.position))
                })
                .collect();
            best.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            best.truncate(self.config.max_matches_per_node.max(1));
            let rotated = rot.rotate(o.position);
            pairs.extend(best.into_iter().map(|(cos, global, target)| Pair {
                obs: i,
                global,
                cos,
                rotated,
                target,
            }));
        }
        let matched_pairs = pairs.len();
        if matched_pairs < self.config.n_match.max(1) {
            return Recognition {
                matched_pairs,
                best: None,
            };
        }
        // Most similar pairs first, so the one-to-one inlier count prefers them.
        pairs.sort_by(|a, b| {
            b.cos
                .total_cmp(&a.cos)
                .then(a.obs.cmp(&b.obs))
                .then(a.global.cmp(&b.global))
        });
        let mut best: Option<([f32; 3], Vec<usize>, f32)> = None;
        for p in &pairs {
            let t = sub(p.target, p.rotated);
            let (inliers, residual) = self.inliers(&pairs, t, robot.len());
            let better = match &best {
                None => true,
                Some((_, bi, br)) => {
                    inliers.len() > bi.len() || (inliers.len() == bi.len() && residual < *br)
                }
            };
            if better {
                best = Some((t, inliers, residual));
            }
        }
        let Some((mut t, mut inliers, _)) = best else {
            return Recognition {
                matched_pairs,
                best: None,
            };
        };
        // Least squares with the rotation fixed: the mean offset of the
        // inliers; then count again under the refined translation.
        for _ in 0..2 {
            let refined = mean_offset(&pairs, &inliers);
            let (again, _) = self.inliers(&pairs, refined, robot.len());
            if again.len() < inliers.len() {
                break;
            }
            t = refined;
            inliers = again;
        }
        Recognition {
            matched_pairs,
            best: Some((
                Transform {
                    yaw,
                    translation: t,
                },
                inliers.len(),
            )),
        }
    }

    // Pairs that agree with translation `t`, one-to-one, greedy in `pairs`
    // order; and the sum of their residuals.
    fn inliers(&self, pairs: &[Pair], t: [f32; 3], n_obs: usize) -> (Vec<usize>, f32) {
        let d2 = self.config.d_merge * self.config.d_merge;
        let mut used_obs = vec![false; n_obs];
        let mut used_global = std::collections::HashSet::new();
        let mut kept = Vec::new();
        let mut residual = 0.0;
        for (k, p) in pairs.iter().enumerate() {
            if used_obs[p.obs] || used_global.contains(&p.global) {
                continue;
            }
            let r = sub(p.target, add(p.rotated, t));
            let e2 = dot(&r, &r);
            if e2 <= d2 {
                used_obs[p.obs] = true;
                used_global.insert(p.global);
                kept.push(k);
                residual += e2.sqrt();
            }
        }
        (kept, residual)
    }
}

fn mean_offset(pairs: &[Pair], inliers: &[usize]) -> [f32; 3] {
    let mut s = [0.0f64; 3];
    for &k in inliers {
        let o = sub(pairs[k].target, pairs[k].rotated);
        for j in 0..3 {
            s[j] += o[j] as f64;
        }
    }
    let n = inliers.len().max(1) as f64;
    s.map(|x| (x / n) as f32)
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

//! [`PlaceRecognizer`]: given feature matches between one robot's nodes and
//! another's, where must the first robot's frame sit for those matches to
//! coincide, and does that answer win clearly?
//!
//! With both compass headings known, the rotation is known and each match
//! proposes a translation (the paper's vote). Without, each pair of matches
//! proposes a yaw and a translation (4 degrees of freedom). Either way the
//! proposals are ranked by the matches that agree with them, and the best
//! few that contradict each other are kept, each refined by least squares
//! over its inliers. The first is accepted only with a margin over the best
//! one that contradicts it ([`wins_clearly`]; the team map first weighs
//! them by negative evidence) — so a room of look-alike chairs, or two
//! identical rooms, leaves the robot pending instead of aligned wrong.

use super::{MergeConfig, Transform};

/// A candidate correspondence: source node ↔ target node, with their cosine
/// in the matching space and their centres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correspondence {
    /// The source (robot) node id.
    pub source: u64,
    /// The target node id.
    pub target: u64,
    /// Cosine of the two features.
    pub cos: f32,
    /// Source centre, in the source frame.
    pub local: [f32; 3],
    /// Target centre, in the target frame.
    pub target_position: [f32; 3],
}

/// A transform and the correspondences that agree with it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hypothesis {
    /// Source frame → target frame.
    pub transform: Transform,
    /// One-to-one correspondences within the vote radius under it.
    pub inliers: usize,
}

/// What one recognition attempt found.
#[derive(Clone, Debug, PartialEq)]
pub struct Recognition {
    /// Candidate correspondences considered.
    pub matched_pairs: usize,
    /// Whether yaw was estimated (no heading) rather than given.
    pub free_yaw: bool,
    /// Mutually contradicting hypotheses, refined, most inliers first (the
    /// vote's winner, then its runner-up, …): what negative evidence weighs
    /// before [`wins_clearly`] decides.
    pub hypotheses: Vec<Hypothesis>,
}

/// The acceptance rule, one definition for a first alignment and for every
/// re-verification: enough inliers, at least `min_margin` more than the
/// runner-up's and `min_ratio` times as many.
pub fn wins_clearly(
    config: &MergeConfig,
    free_yaw: bool,
    inliers: usize,
    runner_up: usize,
) -> bool {
    let need = if free_yaw {
        config.n_inlier_free_yaw
    } else {
        config.n_inlier
    };
    inliers >= need
        && inliers >= runner_up + config.min_margin
        && inliers as f32 >= config.min_ratio * runner_up as f32
}

// Hypotheses kept for re-ranking by negative evidence.
const MAX_HYPOTHESES: usize = 6;

/// Votes on where a robot's frame sits, from candidate correspondences.
#[derive(Clone, Copy, Debug)]
pub struct PlaceRecognizer<'a> {
    config: &'a MergeConfig,
}

// Correspondences with dense source/target indices, most similar first, so
// the greedy one-to-one inlier count prefers the better match.
struct Pairs {
    list: Vec<Correspondence>,
    source: Vec<usize>,
    target: Vec<usize>,
    n_source: usize,
    n_target: usize,
}

// The source and target nodes an inlier count has taken: a node is taken
// in the current count when its mark is the count's stamp, so a count
// clears nothing.
struct Used {
    source: Vec<u32>,
    target: Vec<u32>,
    stamp: u32,
}

impl Used {
    fn new(pairs: &Pairs) -> Self {
        Self {
            source: vec![0; pairs.n_source],
            target: vec![0; pairs.n_target],
            stamp: 0,
        }
    }

    // The next count's stamp; every mark is cleared once the stamps run out.
    fn next(&mut self) -> u32 {
        if self.stamp == u32::MAX {
            self.source.fill(0);
            self.target.fill(0);
            self.stamp = 0;
        }
        self.stamp += 1;
        self.stamp
    }
}

impl Pairs {
    fn new(mut list: Vec<Correspondence>) -> Self {
        list.sort_by(|a, b| {
            b.cos
                .total_cmp(&a.cos)
                .then(a.source.cmp(&b.source))
                .then(a.target.cmp(&b.target))
        });
        let dense = |key: fn(&Correspondence) -> u64| {
            let mut ids: Vec<u64> = list.iter().map(key).collect();
            ids.sort_unstable();
            ids.dedup();
            let idx = list
                .iter()
                .map(|c| ids.binary_search(&key(c)).unwrap_or(0))
                .collect::<Vec<_>>();
            (idx, ids.len())
        };
        let (source, n_source) = dense(|c| c.source);
        let (target, n_target) = dense(|c| c.target);
        Self {
            list,
            source,
            target,
            n_source,
            n_target,
        }
    }

    // Indices of the correspondences that agree with `t`, one-to-one, greedy
    // in similarity order.
    fn inliers(&self, t: &Transform, radius: f32) -> Vec<usize> {
        let mut kept = Vec::new();
        self.agreeing(t, radius, &mut Used::new(self), |k| kept.push(k));
        kept
    }

    // How many correspondences agree with `t` (`inliers`' length), with
    // `used` kept from count to count: a vote counts every proposal's
    // inliers but lists those of a few.
    fn inlier_count(&self, t: &Transform, radius: f32, used: &mut Used) -> usize {
        let mut n = 0;
        self.agreeing(t, radius, used, |_| n += 1);
        n
    }

    // Passes each correspondence that agrees with `t` to `keep`, one-to-one,
    // greedy in similarity order: the one rule `inliers` and
    // `inlier_count` share.
    fn agreeing(&self, t: &Transform, radius: f32, used: &mut Used, mut keep: impl FnMut(usize)) {
        let r2 = radius * radius;
        let stamp = used.next();
        // `Transform::apply` by hand: one sin/cos per call, not per pair.
        let (sin, cos) = t.yaw.sin_cos();
        let tr = t.translation;
        for (k, c) in self.list.iter().enumerate() {
            let (s, g) = (self.source[k], self.target[k]);
            if used.source[s] == stamp || used.target[g] == stamp {
                continue;
            }
            let [x, y, z] = c.local;
            let p = [
                cos * x - sin * y + tr[0],
                sin * x + cos * y + tr[1],
                z + tr[2],
            ];
            let e2: f32 = (0..3).map(|j| (p[j] - c.target_position[j]).powi(2)).sum();
            if e2 <= r2 {
                used.source[s] = stamp;
                used.target[g] = stamp;
                keep(k);
            }
        }
    }

    // Least squares over the inliers, then count again, twice.
    fn refine(
        &self,
        mut t: Transform,
        mut inliers: Vec<usize>,
        yaw: Option<f32>,
        radius: f32,
    ) -> (Transform, Vec<usize>) {
        for _ in 0..2 {
            let Some(refined) = self.fit(&inliers, yaw) else {
                break;
            };
            let again = self.inliers(&refined, radius);
            if again.len() < inliers.len() {
                break;
            }
            t = refined;
            inliers = again;
        }
        (t, inliers)
    }

    fn fit(&self, inliers: &[usize], yaw: Option<f32>) -> Option<Transform> {
        let pts: Vec<_> = inliers
            .iter()
            .map(|&k| (self.list[k].local, self.list[k].target_position))
            .collect();
        Transform::fit(&pts, yaw)
    }
}

impl<'a> PlaceRecognizer<'a> {
    /// A recognizer with `config`'s thresholds.
    pub fn new(config: &'a MergeConfig) -> Self {
        Self { config }
    }

    /// Votes over `candidates`. With `yaw` (from the headings) each
    /// correspondence proposes a translation; without, pairs of the most
    /// similar correspondences propose yaw and translation.
    pub fn recognize(&self, candidates: Vec<Correspondence>, yaw: Option<f32>) -> Recognition {
        let matched_pairs = candidates.len();
        let mut out = Recognition {
            matched_pairs,
            free_yaw: yaw.is_none(),
            hypotheses: Vec::new(),
        };
        if matched_pairs < self.config.n_match.max(1) {
            return out;
        }
        let pairs = Pairs::new(candidates);
        let proposals = match yaw {
            Some(yaw) => translation_proposals(&pairs, yaw),
            None => self.rigid_proposals(&pairs),
        };
        let d = self.config.vote_radius;
        // Every proposal with its inlier count, most inliers first (then by
        // order); the inliers themselves are listed only for the proposals
        // the greedy pass below looks at.
        let mut used = Used::new(&pairs);
        let mut scored: Vec<(Transform, usize)> = proposals
            .into_iter()
            .map(|t| {
                let n = pairs.inlier_count(&t, d, &mut used);
                (t, n)
            })
            .filter(|&(_, n)| n > 0)
            .collect();
        scored.sort_by_key(|s| std::cmp::Reverse(s.1));
        // Greedy: a proposal becomes a hypothesis when it contradicts every
        // one kept so far (the first is the winner, the next its runner-up).
        let mut kept: Vec<(Transform, Vec<[f32; 3]>)> = Vec::new();
        for (t, _) in &scored {
            if kept.len() == MAX_HYPOTHESES {
                break;
            }
            if !kept.iter().all(|(k, pts)| contradicts(k, pts, t, d)) {
                continue;
            }
            let (t, inl) = pairs.refine(*t, pairs.inliers(t, d), yaw, d);
            // Refinement can pull a variant onto a kept hypothesis.
            if !kept.iter().all(|(k, pts)| contradicts(k, pts, &t, d)) {
                continue;
            }
            let points = inl.iter().map(|&k| pairs.list[k].local).collect();
            out.hypotheses.push(Hypothesis {
                transform: t,
                inliers: inl.len(),
            });
            kept.push((t, points));
        }
        out
    }

    // Yaw and translation from pairs of the most similar correspondences
    // whose two source nodes are far enough apart to fix a direction and
    // whose distances agree in both frames.
    fn rigid_proposals(&self, pairs: &Pairs) -> Vec<Transform> {
        let seeds = pairs.list.len().min(self.config.max_seed_pairs.max(2));
        let d = 2.0 * self.config.vote_radius;
        let min_base = self.config.min_baseline;
        let mut out = Vec::new();
        for i in 0..seeds {
            for j in i + 1..seeds {
                if pairs.source[i] == pairs.source[j] || pairs.target[i] == pairs.target[j] {
                    continue;
                }
                let (a, b) = (&pairs.list[i], &pairs.list[j]);
                let dl = [b.local[0] - a.local[0], b.local[1] - a.local[1]];
                let dg = [
                    b.target_position[0] - a.target_position[0],
                    b.target_position[1] - a.target_position[1],
                ];
                let (ll, lg) = (dl[0].hypot(dl[1]), dg[0].hypot(dg[1]));
                if ll < min_base || (ll - lg).abs() > d {
                    continue;
                }
                let yaw = dg[1].atan2(dg[0]) - dl[1].atan2(dl[0]);
                if let Some(t) = pairs.fit(&[i, j], Some(yaw)) {
                    out.push(t);
                }
            }
        }
        out
    }
}

// Whether `other` puts fewer than half of `t`'s inlier nodes (`points`, in
// the source frame) where `t` puts them: a different place, not a variant.
fn contradicts(t: &Transform, points: &[[f32; 3]], other: &Transform, radius: f32) -> bool {
    let agree = points
        .iter()
        .filter(|&&p| t.disagreement(other, [p]) <= radius)
        .count();
    2 * agree < points.len()
}

// With yaw known, each correspondence proposes the translation that puts its
// source node on its target.
fn translation_proposals(pairs: &Pairs, yaw: f32) -> Vec<Transform> {
    (0..pairs.list.len())
        .filter_map(|k| pairs.fit(&[k], Some(yaw)))
        .collect()
}

//! [`MergeConfig`]: the thresholds of place recognition and fusion.

use serde::{Deserialize, Serialize};

use crate::graph::RobotName;

/// Thresholds of merging. The paper publishes none; the defaults come from
/// the measurements in the README ("Choosing the merge thresholds").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MergeConfig {
    /// τ_sim: feature cosine at or above which a robot node and a global node
    /// are a match (same class, seen by two robots).
    pub tau_sim: f32,
    /// Cosine at or above which a node fuses into a global node near it that
    /// carries the same label: the segmenter's label is evidence too, and a
    /// view that the codec decodes poorly would otherwise stay a duplicate.
    pub tau_sim_same_label: f32,
    /// N_match: matches needed before a translation is estimated.
    pub n_match: usize,
    /// d_merge (metres): a transformed node within this distance of a matching
    /// global node is the same object; also the inlier radius of the vote.
    pub d_merge: f32,
    /// N_inlier: inliers needed to accept a translation.
    pub n_inlier: usize,
    /// Most matches kept per robot node for the vote (the best by cosine), so
    /// a room of look-alike chairs does not make the vote quadratic in the map.
    pub max_matches_per_node: usize,
    /// The robot whose frame is the global frame; `None`: the first robot to upload.
    pub reference_robot: Option<RobotName>,
}

impl Default for MergeConfig {
    fn default() -> Self {
        Self {
            tau_sim: 0.55,
            tau_sim_same_label: 0.35,
            n_match: 3,
            d_merge: 0.5,
            n_inlier: 3,
            max_matches_per_node: 4,
            reference_robot: None,
        }
    }
}

//! [`MergeConfig`]: the thresholds of place recognition and fusion.

use serde::{Deserialize, Serialize};

use crate::graph::RobotName;

/// Thresholds of merging. The paper publishes none; the defaults come from
/// the measurements in the README ("Choosing the merge thresholds").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct MergeConfig {
    /// τ_sim: feature cosine at or above which a robot node and a global node
    /// are a match (same class, seen by two robots).
    pub tau_sim: f32,
    /// Cosine at or above which a node fuses into a global node near it that
    /// carries the same label: the segmenter's label is evidence too, and a
    /// view that the codec decodes poorly would otherwise stay a duplicate.
    pub tau_sim_same_label: f32,
    /// A correspondence agrees with a hypothesis when it puts the two centres
    /// within this distance (metres). Tighter than d_merge: two rooms that
    /// share classes put a few same-class pairs within 0.5 m of each other by
    /// chance under some translation, far fewer within 0.25 m.
    pub vote_radius: f32,
    /// N_match: matches needed before a translation is estimated.
    pub n_match: usize,
    /// d_merge (metres): a transformed node within this distance of a matching
    /// global node is the same object.
    pub d_merge: f32,
    /// N_inlier: inliers needed to accept a translation (heading known).
    pub n_inlier: usize,
    /// Inliers needed to accept yaw and translation (no heading): a pair of
    /// matches fixes a hypothesis, so both of its own are free.
    pub n_inlier_free_yaw: usize,
    /// The winner needs this many inliers more than the best hypothesis that
    /// contradicts it (a shifted chair row, the twin of a room).
    pub min_margin: usize,
    /// ... and at least this multiple of the runner-up's inliers.
    pub min_ratio: f32,
    /// Correspondences (the most similar) whose pairs propose a yaw: the
    /// free-yaw vote costs this squared over two, times the correspondences.
    pub max_seed_pairs: usize,
    /// Least distance (metres) between the two source nodes of a yaw
    /// proposal: closer pairs fix the direction too loosely.
    pub min_baseline: f32,
    /// An aligned robot is re-fused when the transform its current evidence
    /// gives moves one of its nodes by more than this (metres) from where
    /// its alignment puts it; smaller moves keep the alignment (and the
    /// global ids), so the final alignments agree with the batch ones
    /// within this distance whatever the arrival order.
    pub realign_distance: f32,
    /// The links between robots are judged again when a robot's evidence
    /// changes: a node new, removed, relabelled, with a new feature, or
    /// moved more than this (metres) from where its evidence last placed
    /// it (and new explored cells, a new heading). Smaller moves (a
    /// segmenter refining a box; the wire's 1 cm grid alone moves a still
    /// object by up to √3 cm) would cost every delta one vote per other
    /// robot; 0 judges again on every move. The final alignments then agree
    /// with the batch ones within `realign_distance` plus this.
    pub evidence_move: f32,
    /// A hypothesis is out of the vote when it puts at least this many more
    /// nodes where the other robot observed and mapped something else (or
    /// nothing) than the least contradicted hypothesis does ...
    pub contradiction_min: usize,
    /// ... and that excess is at least this share of its inliers: missed and
    /// false detections contradict every hypothesis a little.
    pub contradiction_ratio: f32,
    /// For a robot that sends no explored cells: it has observed a point
    /// when one of its nodes is within this distance (metres). Another
    /// robot's node put there with nothing like it within d_merge is
    /// contradicted. d_merge by default, so only "a different object right
    /// there" counts: free space needs the robot's own word (its cells).
    pub free_space_radius: f32,
    /// Most matches kept per robot node for the vote (the best by cosine), so
    /// a room of look-alike chairs does not make the vote quadratic in the map.
    pub max_matches_per_node: usize,
    /// Label buckets of the map searched for a robot node's matches besides
    /// its own label's: those whose mean feature is nearest the node's (a
    /// confused label still finds its class). 0 searches the whole map.
    pub probe_labels: usize,
    /// The robot whose frame is the global frame; `None`: the first robot to upload.
    pub reference_robot: Option<RobotName>,
}

impl Default for MergeConfig {
    fn default() -> Self {
        Self {
            tau_sim: 0.55,
            tau_sim_same_label: 0.35,
            vote_radius: 0.25,
            n_match: 3,
            d_merge: 0.5,
            n_inlier: 4,
            n_inlier_free_yaw: 5,
            min_margin: 2,
            min_ratio: 1.5,
            max_seed_pairs: 60,
            min_baseline: 1.0,
            realign_distance: 0.02,
            evidence_move: 0.02,
            contradiction_min: 3,
            contradiction_ratio: 0.5,
            free_space_radius: 0.5,
            max_matches_per_node: 4,
            probe_labels: 4,
            reference_robot: None,
        }
    }
}

//! The team map (the paper's Sec. III-D): every robot's graph, the alignment
//! of each robot's frame to the global frame, and the [`GlobalMap`] fused
//! from the aligned graphs.
//!
//! - [`config`]: [`MergeConfig`], every threshold with its default.
//! - [`transform`]: [`Transform`], a robot frame's yaw and translation, and
//!   its least-squares fit to point pairs.
//! - [`feature_index`]: [`FeatureIndex`], features as one matrix, compared in
//!   blocked matrix products.
//! - [`match_index`]: [`MatchIndex`], matching features bucketed by label
//!   (the global map's, and each robot's), so a node is compared with the
//!   buckets it can plausibly match.
//! - [`place_recognition`]: [`PlaceRecognizer`]: the vote over feature
//!   matches between two robots' graphs, its contradicting hypotheses, and
//!   [`place_recognition::wins_clearly`], the acceptance rule.
//! - [`query_index`]: [`QueryIndex`], the global nodes' query features as
//!   chunked rows (exact and int8) that a query scans from a snapshot.
//! - [`ann_index`]: [`AnnIndex`], an inverted file (rows in lists by their
//!   nearest k-means centroid) that follows the query index and proposes
//!   candidates on a large map.
//! - [`spatial`]: [`spatial::Spatial`], the R-trees of node centres.
//! - [`global_map`]: [`GlobalMap`], the fused nodes, their members and edges,
//!   and ranked queries over them.
//! - [`team_map`]: [`TeamMap`], which applies deltas, judges the links
//!   between robots, reads the alignments off them (aligning, re-aligning
//!   and withdrawing robots) and keeps the global map in step.
//!
//! The alignments are a function of the robots' current graphs, whatever
//! order their deltas came in (up to `realign_distance` plus
//! `evidence_move`); the global map is
//! a function of the deltas in their order of arrival and of the alignment
//! decisions: replaying both ([`AlignMode::Replay`]) rebuilds exactly the
//! same map.

pub mod ann_index;
pub mod config;
mod edit_stamp;
pub mod feature_index;
pub mod global_map;
pub mod match_index;
pub mod place_recognition;
pub mod query_index;
pub mod spatial;
pub mod team_map;
pub mod transform;

pub use ann_index::{AnnIndex, AnnParams, FollowStats};
pub use config::MergeConfig;
pub use feature_index::FeatureIndex;
pub use global_map::{GlobalMap, GlobalNode, GlobalNodeId, MapQuery, Member, QueryHit, QueryPlan};
pub use match_index::{MatchIndex, MatchQuery};
pub use place_recognition::{Correspondence, Hypothesis, PlaceRecognizer, Recognition};
pub use query_index::{QueryIndex, QueryRow, QueryRows, RowChanges, ScanMode, SeenRows};
pub use team_map::{
    AlignMode, Alignment, AlignmentDecision, AlignmentKind, Anchors, IngestOutcome, MapChanges,
    MergeError, PieceKey, RobotState, SavedBytes, SavedPiece, Segments, SnapshotError, TeamMap,
};
pub use transform::Transform;

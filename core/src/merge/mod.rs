//! The team map (the paper's Sec. III-D): every robot's graph, the alignment
//! of each robot's frame to the global frame, and the [`GlobalMap`] fused
//! from the aligned graphs.
//!
//! - [`config`]: [`MergeConfig`], every threshold with its default.
//! - [`transform`]: [`Transform`], a robot frame's yaw and translation, and
//!   its least-squares fit to point pairs.
//! - [`feature_index`]: [`FeatureIndex`], features as one matrix, compared in
//!   blocked matrix products.
//! - [`match_index`]: [`MatchIndex`], the map's matching features bucketed by
//!   label, so a node is compared with the buckets it can plausibly match.
//! - [`place_recognition`]: [`PlaceRecognizer`]: feature matches between a
//!   robot and the map, and the translation vote over them.
//! - [`global_map`]: [`GlobalMap`], the fused nodes, their members and edges,
//!   and ranked queries over them.
//! - [`team_map`]: [`TeamMap`], which applies deltas, aligns pending robots
//!   and keeps the global map in step with the robots' graphs.
//!
//! The global map is a function of the robots' deltas in their order of
//! arrival and of the alignment decisions: replaying both
//! ([`AlignMode::Replay`]) rebuilds exactly the same map.

pub mod config;
pub mod feature_index;
pub mod global_map;
pub mod match_index;
pub mod place_recognition;
pub mod team_map;
pub mod transform;

pub use config::MergeConfig;
pub use feature_index::FeatureIndex;
pub use global_map::{GlobalMap, GlobalNode, GlobalNodeId, MapQuery, Member, QueryHit};
pub use match_index::{MatchIndex, MatchQuery};
pub use place_recognition::{Correspondence, Hypothesis, PlaceRecognizer, Recognition};
pub use team_map::{
    AlignMode, Alignment, AlignmentDecision, AlignmentKind, IngestOutcome, MapChanges, MergeError,
    RobotState, TeamMap,
};
pub use transform::Transform;

//! The robot's half of cograph (the paper's Sec. III-B): from RGB-D frames,
//! the poses of the robot's SLAM and an open-vocabulary instance segmenter,
//! build the robot's own COGraph and the deltas that send only what is new.
//!
//! # Layout
//! - [`frames`]: the input format (camera, depth and FO images, per-instance
//!   features, TUM poses, the ROS occupancy grid), read and written; the
//!   same run read from a ROS 2 bag ([`frames::bag`]); [`frames::FrameSource`]
//!   for either.
//! - [`builder`]: [`builder::GraphBuilder`], objects from instances by 3-D
//!   overlap and feature or label, made to hold up against a real
//!   segmenter's errors (bled masks, flipped labels, split objects, false
//!   detections), voxelised, with wall-aware edges; and
//!   [`builder::DeltaTracker`], the delta since the last one sent.
//! - [`render`]: a ray-casting renderer of simulated runs through a house,
//!   writing the input format and its ground truth, clean or damaged by a
//!   sensor and segmenter error model ([`render::NoiseModel`]).
//! - [`eval`]: a built graph scored against a rendered run's truth.
//!
//! No network and no async: `cogctl agent` streams the deltas.

pub mod builder;
pub mod eval;
pub mod frames;
pub mod render;

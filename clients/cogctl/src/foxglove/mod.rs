//! cograph in the Foxglove world: the team map in Foxglove's schemas
//! ([`scene`]), served live (`cogctl view`, [`live`]) and its history
//! written as MCAP (`cogctl export --format mcap`, [`mcap`], with RViz's
//! `visualization_msgs/msg/MarkerArray` beside it, [`markers`]).

pub mod live;
pub mod markers;
pub mod mcap;
pub mod scene;

/// The scene's topic.
pub const MAP_TOPIC: &str = "/cograph/map";
/// The robots' frames' topic.
pub const TF_TOPIC: &str = "/tf";
/// The standing queries' hits' topic (live only).
pub const HITS_TOPIC: &str = "/cograph/hits";
/// The RViz markers' topic (MCAP only).
pub const MARKERS_TOPIC: &str = "/cograph/markers";

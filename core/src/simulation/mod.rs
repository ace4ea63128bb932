//! The scenario simulator behind `cogctl sim`: houses of rooms furnished
//! from the shipped table's room categories, robots that explore chains of
//! rooms in their own frames and send one delta per room, and the ground
//! truth to score a merged map against (the paper's Tables I and II).
//!
//! - [`house`]: [`House`], rooms and their objects (some classes repeated;
//!   the symmetric layout has twin rooms and a row of identical chairs).
//! - [`robots`]: [`SimRobot`], what each robot sees (noise, missed and false
//!   detections, label confusions, its own description rows) as deltas.
//! - [`clustered`]: clustered, realistic features for benchmarks (the
//!   shipped table's rows plus noise).
//! - [`grid`]: [`grid_robot`], a robot of many nodes that never fuse (a
//!   large map for tests).
//! - [`score`]: objects found, duplicates, retrieval hits and alignment
//!   errors of a merged map against the truth.
//!
//! Everything is a pure function of the table and a [`SimConfig`] (seeded).

pub mod arrival;
pub mod clustered;
pub mod grid;
pub mod house;
pub mod robots;
pub mod score;

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

pub use arrival::Order;
pub use clustered::clustered;
pub use grid::grid_robot;
pub use house::{House, Layout, Room, SimObject};
pub use robots::{Observed, SimRobot};
pub use score::{
    AlignmentError, MapNodeTruth, QueryKind, SceneScore, SimQuery, WRONG_TRANSLATION_M,
    WRONG_YAW_DEGREES,
};

use crate::merge::Transform;
use crate::table::EmbeddingTable;

/// What to simulate. Distances in metres.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Seed of everything random.
    pub seed: u64,
    /// The house's layout.
    pub layout: Layout,
    /// Robots (2 or more); robot 0 uploads first and anchors the global frame.
    pub robots: usize,
    /// Rooms each robot explores (a chain of adjacent rooms).
    pub rooms_per_robot: usize,
    /// Rooms that neighbouring robots both explore. The house has
    /// `robots × (rooms_per_robot − overlap_rooms) + overlap_rooms` rooms, so
    /// robot i overlaps only robots i − 1 and i + 1.
    pub overlap_rooms: usize,
    /// Room extent along x and y.
    pub room_size: [f32; 2],
    /// Least and most objects per room.
    pub objects_per_room: [usize; 2],
    /// Probability that an object repeats a class already in its room.
    pub repeat_probability: f32,
    /// Whether robots send their compass heading.
    pub heading_known: bool,
    /// σ of the noise on each coordinate of an object's centre and size.
    pub noise: f32,
    /// Probability that a robot misses an object it passes.
    pub miss_rate: f32,
    /// Expected false detections per robot per room.
    pub false_rate: f32,
    /// Probability that a detection carries the label of another class of
    /// its room (the feature stays the object's own).
    pub confusion_rate: f32,
    /// Objects of one room closer than this are joined by an edge.
    pub edge_distance: f32,
    /// Odometry drift: a point d metres from where a robot started is seen
    /// rotated by drift·d radians and scaled by 1 + drift·d.
    pub drift: f32,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            layout: Layout::House,
            robots: 2,
            rooms_per_robot: 4,
            overlap_rooms: 2,
            room_size: [5.0, 4.0],
            objects_per_room: [6, 10],
            repeat_probability: 0.2,
            heading_known: true,
            noise: 0.02,
            miss_rate: 0.05,
            false_rate: 0.3,
            confusion_rate: 0.05,
            edge_distance: 2.5,
            drift: 0.0,
        }
    }
}

/// One simulated scene: the house, the robots, and what each sent.
#[derive(Clone, Debug, PartialEq)]
pub struct Simulation {
    /// What was asked for.
    pub config: SimConfig,
    /// The house, world frame.
    pub house: House,
    /// The robots, robot 0 first.
    pub robots: Vec<SimRobot>,
}

impl Simulation {
    /// Generates a scene from the indoor classes of `table`.
    pub fn generate(table: &EmbeddingTable, config: &SimConfig) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
        let house = House::generate(table, config, &mut rng);
        let robots = robots::explore(table, config, &house, &mut rng);
        Self {
            config: config.clone(),
            house,
            robots,
        }
    }

    /// The true transform from robot `r`'s frame into robot 0's (the global frame).
    pub fn true_alignment(&self, r: usize) -> Transform {
        self.robots[0]
            .frame
            .inverse()
            .then_after(&self.robots[r].frame)
    }

    /// Object `i`'s centre in the global frame (robot 0's).
    pub fn global_position(&self, i: usize) -> [f32; 3] {
        self.robots[0]
            .frame
            .inverse()
            .apply(self.house.objects[i].position)
    }
}

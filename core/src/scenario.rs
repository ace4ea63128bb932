//! Synthetic scenes for tests, examples and benchmarks: indoor objects laid
//! out in one world, seen by several robots, each in its own frame, with
//! features from different description rows of each object's class (different
//! views) and noisy positions.

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::graph::{Edge, Feature, GraphDelta, Node, NodeId, RobotName};
use crate::merge::Transform;
use crate::simulation::robots::gaussian;
use crate::table::{Domain, EmbeddingTable, RowKind};
use crate::vector::distance;

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneConfig {
    /// Objects in the world (each of a different indoor class).
    pub objects: usize,
    /// Robots; robot i covers a band of the world along x that overlaps its neighbours'.
    pub robots: usize,
    /// World extent along x, metres.
    pub width: f32,
    /// World extent along y, metres.
    pub depth: f32,
    /// Fraction of the width that neighbouring robots both cover.
    pub overlap: f32,
    /// Standard deviation of the position noise per axis, metres.
    pub position_noise: f32,
    /// Objects closer than this (metres) are joined by an edge.
    pub edge_distance: f32,
    /// Least distance between two objects' centres, metres.
    pub min_separation: f32,
    /// Seed of everything random.
    pub seed: u64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        Self {
            objects: 24,
            robots: 2,
            width: 12.0,
            depth: 8.0,
            overlap: 0.5,
            position_noise: 0.02,
            edge_distance: 2.5,
            min_separation: 1.0,
            seed: 1,
        }
    }
}

/// One object of the world.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// Class index in the table.
    pub class: usize,
    /// Class name.
    pub label: String,
    /// Centre, world frame.
    pub position: [f32; 3],
    /// Box size.
    pub size: [f32; 3],
}

/// One robot's view of the world.
#[derive(Clone, Debug, PartialEq)]
pub struct RobotView {
    /// The robot.
    pub robot: RobotName,
    /// Its frame in the world: `p_world = frame.apply(p_local)`.
    pub frame: Transform,
    /// Its compass heading (the frame's yaw in the world).
    pub heading: f32,
    /// Object index → the node id it has in this robot's graph.
    pub seen: Vec<(usize, NodeId)>,
    /// Its whole graph as one delta (seq 1), dense features.
    pub delta: GraphDelta,
}

/// A generated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The objects.
    pub objects: Vec<SceneObject>,
    /// The robots, robot 0 first.
    pub robots: Vec<RobotView>,
}

impl Scene {
    /// Generates a scene from the indoor classes of `table`.
    pub fn generate(table: &EmbeddingTable, config: &SceneConfig) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let mut classes: Vec<usize> = (0..table.classes.len())
            .filter(|&c| table.classes[c].domain == Domain::Indoor)
            .collect();
        classes.shuffle(&mut rng);
        classes.truncate(config.objects);
        let mut objects: Vec<SceneObject> = Vec::with_capacity(classes.len());
        for &class in &classes {
            // Rejection sampling for the separation; a crowded world gives up
            // on it after a while rather than loop forever.
            let mut position = [0.0; 3];
            for _ in 0..200 {
                position = [
                    rng.random_range(0.0..config.width),
                    rng.random_range(0.0..config.depth),
                    rng.random_range(0.2..1.5),
                ];
                if objects
                    .iter()
                    .all(|o| distance(o.position, position) >= config.min_separation)
                {
                    break;
                }
            }
            objects.push(SceneObject {
                class,
                label: table.classes[class].name.clone(),
                position,
                size: [
                    rng.random_range(0.2..1.5),
                    rng.random_range(0.2..1.5),
                    rng.random_range(0.2..1.5),
                ],
            });
        }
        let descriptions = descriptions_by_class(table);
        let n = config.robots.max(1);
        let band = config.width / n as f32;
        let margin = band * config.overlap;
        let robots = (0..n)
            .map(|r| {
                let lo = r as f32 * band - margin;
                let hi = (r + 1) as f32 * band + margin;
                let frame = Transform {
                    yaw: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
                    translation: [
                        rng.random_range(-20.0..20.0),
                        rng.random_range(-20.0..20.0),
                        rng.random_range(-0.05..0.05),
                    ],
                };
                // One naming rule for every generated robot (past robot_z too).
                let robot = crate::simulation::robots::robot_name(r);
                let mut delta = GraphDelta::new(robot.clone(), 1);
                delta.heading = Some(frame.yaw);
                let mut seen = Vec::new();
                for (i, o) in objects.iter().enumerate() {
                    if o.position[0] < lo || o.position[0] >= hi {
                        continue;
                    }
                    let id = seen.len() as NodeId + 1;
                    seen.push((i, id));
                    // Robot r views an object through the descriptions whose
                    // index ≡ r (mod robots): different robots, different views.
                    let rows = &descriptions[o.class];
                    let mine: Vec<usize> = rows
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| j % n == r || rows.len() < n)
                        .map(|(_, &row)| row)
                        .collect();
                    let row = mine[rng.random_range(0..mine.len())];
                    let noisy = o
                        .position
                        .map(|x| x + gaussian(&mut rng) * config.position_noise);
                    delta.nodes.push(Node {
                        id,
                        position: frame.inverse().apply(noisy),
                        size: o.size,
                        label: o.label.clone(),
                        feature: Feature::Dense(table.embedding(row).to_vec()),
                    });
                }
                for (x, &(i, a)) in seen.iter().enumerate() {
                    for &(j, b) in &seen[x + 1..] {
                        if distance(objects[i].position, objects[j].position) < config.edge_distance
                            && let Ok(e) = Edge::new(a, b)
                        {
                            delta.added_edges.push(e);
                        }
                    }
                }
                RobotView {
                    robot,
                    frame,
                    heading: frame.yaw,
                    seen,
                    delta,
                }
            })
            .collect();
        Self { objects, robots }
    }

    /// The true transform from robot `r`'s frame into robot 0's (the global frame).
    pub fn true_alignment(&self, r: usize) -> Transform {
        self.robots[0]
            .frame
            .inverse()
            .then_after(&self.robots[r].frame)
    }

    /// Objects seen by more than one robot.
    pub fn shared_objects(&self) -> Vec<usize> {
        (0..self.objects.len())
            .filter(|&i| {
                self.robots
                    .iter()
                    .filter(|r| r.seen.iter().any(|&(o, _)| o == i))
                    .count()
                    > 1
            })
            .collect()
    }
}

fn descriptions_by_class(table: &EmbeddingTable) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); table.classes.len()];
    for (i, r) in table.rows.iter().enumerate() {
        if r.kind == RowKind::Description {
            out[r.class].push(i);
        }
    }
    out
}

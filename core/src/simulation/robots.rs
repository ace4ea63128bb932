//! [`SimRobot`]: a robot that explores a chain of rooms in its own frame and
//! sends one delta per room: the objects it detects there (noisy centres and
//! sizes, some missed, some labels confused, features from its own
//! description rows), a few false detections (which it takes back in its
//! next delta half of the time), and edges between nearby objects of the room.

use rand::seq::IndexedRandom;
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use super::house::classes_of;
use super::{House, Layout, SimConfig};
use crate::graph::{Edge, Feature, GraphDelta, Node, NodeId, RobotName};
use crate::merge::Transform;
use crate::table::{EmbeddingTable, RowKind};

/// What one robot node is in truth.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observed {
    /// The robot's node id.
    pub node: NodeId,
    /// The object it detects; `None` for a false detection.
    pub object: Option<usize>,
}

/// One simulated robot.
#[derive(Clone, Debug, PartialEq)]
pub struct SimRobot {
    /// Its name: `robot_a`, `robot_b`, ...
    pub robot: RobotName,
    /// Its frame in the world: `p_world = frame.apply(p_local)`.
    pub frame: Transform,
    /// The rooms it explores, in order.
    pub rooms: Vec<usize>,
    /// Its deltas, seq 1, 2, ... (dense features).
    pub deltas: Vec<GraphDelta>,
    /// Every node it ever sent, with the truth.
    pub observed: Vec<Observed>,
}

/// For each class, the description row kept back as its descriptive query
/// (its first name-free description, when it has one): robots never see it.
pub fn held_out_rows(table: &EmbeddingTable) -> Vec<Option<usize>> {
    let mut out = vec![None; table.classes.len()];
    for (i, r) in table.rows.iter().enumerate() {
        if r.kind == RowKind::Description && r.name_free && out[r.class].is_none() {
            out[r.class] = Some(i);
        }
    }
    out
}

/// Robot `robot`'s view rows per class: the class's descriptions but the
/// held-out one, those with index ≡ robot (mod robots) when there are enough.
pub fn view_rows(table: &EmbeddingTable, robot: usize, robots: usize) -> Vec<Vec<usize>> {
    let held = held_out_rows(table);
    let mut all = vec![Vec::new(); table.classes.len()];
    for (i, r) in table.rows.iter().enumerate() {
        if r.kind == RowKind::Description && held[r.class] != Some(i) {
            all[r.class].push(i);
        }
    }
    all.into_iter()
        .map(|rows| {
            let mine: Vec<usize> = rows
                .iter()
                .enumerate()
                .filter(|(j, _)| j % robots == robot)
                .map(|(_, &row)| row)
                .collect();
            if mine.is_empty() { rows } else { mine }
        })
        .collect()
}

/// The rooms robot `r` explores, in order (odd robots walk the other way,
/// so neighbours meet only when their chains reach each other), each with
/// the number of its first objects the robot skips (the symmetric layout's
/// partial chair row).
pub fn route(config: &SimConfig, house: &House, r: usize) -> Vec<(usize, usize)> {
    match config.layout {
        Layout::Symmetric if r == 0 => (0..house.rooms.len()).map(|i| (i, 0)).collect(),
        Layout::Symmetric => vec![(1, 0), (2, 1)],
        Layout::Twins if r == 0 => vec![(0, 0), (1, 0)],
        Layout::Twins => vec![(2, 0), (1, 0)],
        Layout::House | Layout::Grid => {
            let span = config.rooms_per_robot.max(1);
            let step = span - config.overlap_rooms.min(span - 1);
            let mut rooms: Vec<(usize, usize)> = (r * step..r * step + span)
                .filter(|&i| i < house.rooms.len())
                .map(|i| (i, 0))
                .collect();
            if r % 2 == 1 {
                rooms.reverse();
            }
            rooms
        }
    }
}

/// Every robot's exploration of `house`.
pub(super) fn explore(
    table: &EmbeddingTable,
    config: &SimConfig,
    house: &House,
    rng: &mut impl RngCore,
) -> Vec<SimRobot> {
    let n = match config.layout {
        Layout::Symmetric | Layout::Twins => 2,
        Layout::House | Layout::Grid => config.robots.max(2),
    };
    (0..n)
        .map(|r| {
            // A robot's frame is where its SLAM started: near the centre of
            // its first room, facing anywhere.
            let rooms = route(config, house, r);
            let start = rooms.first().map_or([0.0; 2], |&(i, _)| {
                let room = &house.rooms[i];
                [
                    room.origin[0] + room.size[0] / 2.0,
                    room.origin[1] + room.size[1] / 2.0,
                ]
            });
            let frame = Transform {
                yaw: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
                translation: [
                    start[0] + rng.random_range(-1.0..1.0),
                    start[1] + rng.random_range(-1.0..1.0),
                    0.0,
                ],
            };
            let robot = robot_name(r);
            let mut sim = SimRobot {
                robot,
                frame,
                rooms: Vec::new(),
                deltas: Vec::new(),
                observed: Vec::new(),
            };
            let views = view_rows(table, r, n);
            let mut pending_false: Vec<NodeId> = Vec::new();
            for (room, skip) in rooms {
                sim.rooms.push(room);
                let seq = sim.deltas.len() as u64 + 1;
                let mut delta = GraphDelta::new(sim.robot.clone(), seq);
                if config.heading_known {
                    delta.heading = Some(frame.yaw);
                }
                // Half of last room's false detections are taken back.
                for id in pending_false.drain(..) {
                    if rng.random::<f32>() < 0.5 {
                        delta.removed_nodes.push(id);
                    }
                }
                // A robot that saw part of a room (the partial chair row)
                // claims only the part from its first object on.
                let seen_from = house
                    .objects_in(room)
                    .nth(skip)
                    .filter(|_| skip > 0)
                    .map(|i| house.objects[i].position[0] - 0.45);
                delta.explored =
                    explored_cells(&house.rooms[room], seen_from, &frame, config.drift);
                let mut seen: Vec<(NodeId, [f32; 3])> = Vec::new();
                let detections = detect(table, config, house, room, skip, rng);
                for (object, class, world, size) in detections {
                    let id = sim.observed.len() as NodeId + 1;
                    sim.observed.push(Observed { node: id, object });
                    if object.is_none() {
                        pending_false.push(id);
                    }
                    let Some(&row) = views[class].choose(rng) else {
                        continue;
                    };
                    let label = if rng.random::<f32>() < config.confusion_rate {
                        let others = classes_of(table, &house.rooms[room].category);
                        let c = others.choose(rng).copied().unwrap_or(class);
                        table.classes[c].name.clone()
                    } else {
                        table.classes[class].name.clone()
                    };
                    delta.nodes.push(Node {
                        id,
                        position: drifted(frame.inverse().apply(world), config.drift),
                        size,
                        label,
                        feature: Feature::Dense(table.embedding(row).to_vec()),
                    });
                    seen.push((id, world));
                }
                for (x, &(a, pa)) in seen.iter().enumerate() {
                    for &(b, pb) in &seen[x + 1..] {
                        let d = crate::vector::distance(pa, pb);
                        if d < config.edge_distance
                            && let Ok(e) = Edge::new(a, b)
                        {
                            delta.added_edges.push(e);
                        }
                    }
                }
                sim.deltas.push(delta);
            }
            sim
        })
        .collect()
}

// What a robot detects in `room` (skipping its first `skip` objects): for
// each detection its object (None: false), class, noisy world centre and size.
type Detection = (Option<usize>, usize, [f32; 3], [f32; 3]);

fn detect(
    table: &EmbeddingTable,
    config: &SimConfig,
    house: &House,
    room: usize,
    skip: usize,
    rng: &mut impl RngCore,
) -> Vec<Detection> {
    let mut out = Vec::new();
    let sigma = config.noise;
    for i in house.objects_in(room).skip(skip) {
        if rng.random::<f32>() < config.miss_rate {
            continue;
        }
        let o = &house.objects[i];
        let p = o.position.map(|x| x + gaussian(rng) * sigma);
        let s = o.size.map(|x| (x + gaussian(rng) * sigma).max(0.05));
        out.push((Some(i), o.class, p, s));
    }
    // False detections: the whole part of the rate, and one more with the
    // fractional part's probability.
    let rate = config.false_rate.max(0.0);
    let extra = rate.floor() as usize + usize::from(rng.random::<f32>() < rate.fract());
    let r = &house.rooms[room];
    let pool = classes_of(table, &r.category);
    for _ in 0..extra {
        let Some(&class) = pool.choose(rng) else {
            break;
        };
        let p = [
            r.origin[0] + rng.random_range(0.0..r.size[0]),
            r.origin[1] + rng.random_range(0.0..r.size[1]),
            rng.random_range(0.1..1.8),
        ];
        out.push((None, class, p, [0.3, 0.3, 0.3]));
    }
    out
}

/// Robot `r`'s name: `robot_a` … `robot_z`, then `robot_26`, `robot_27`, …
pub fn robot_name(r: usize) -> RobotName {
    let name = match u8::try_from(r) {
        Ok(k) if k < 26 => format!("robot_{}", (b'a' + k) as char),
        _ => format!("robot_{r}"),
    };
    RobotName::new(name).expect("robot_<letter or number> is a valid name")
}

// The cells (robot frame) a robot observes entirely in `room` (from world x
// `from_x` on, when it saw only part of it): those whose four corners all
// lie inside the room (a cell reaching through a wall would
// claim part of a room the robot never entered). Candidates come from a
// 0.5 m lattice over the room; corners are checked in the world frame.
fn explored_cells(
    room: &super::Room,
    from_x: Option<f32>,
    frame: &Transform,
    drift: f32,
) -> Vec<[i32; 2]> {
    use crate::graph::EXPLORED_CELL_M as C;
    let x0 = from_x.unwrap_or(room.origin[0]).max(room.origin[0]);
    let inside = |p: [f32; 3]| {
        (x0..=room.origin[0] + room.size[0]).contains(&p[0])
            && (room.origin[1]..=room.origin[1] + room.size[1]).contains(&p[1])
    };
    let mut cells = Vec::new();
    let (nx, ny) = (
        (room.size[0] / 0.5).floor() as usize,
        (room.size[1] / 0.5).floor() as usize,
    );
    for i in 0..=nx {
        for j in 0..=ny {
            let world = [
                room.origin[0] + 0.5 * i as f32,
                room.origin[1] + 0.5 * j as f32,
                0.0,
            ];
            let cell = crate::graph::explored_cell(drifted(frame.inverse().apply(world), drift));
            let corners = [[0, 0], [1, 0], [0, 1], [1, 1]].map(|[a, b]| {
                let local = [(cell[0] + a) as f32 * C, (cell[1] + b) as f32 * C, 0.0];
                frame.apply(local)
            });
            if corners.iter().all(|&c| inside(c)) {
                cells.push(cell);
            }
        }
    }
    cells.sort_unstable();
    cells.dedup();
    cells
}

// Odometry drift: a point `d` metres (in xy) from where the robot started is
// seen rotated by `drift·d` radians and scaled by `1 + drift·d`.
fn drifted(p: [f32; 3], drift: f32) -> [f32; 3] {
    if drift == 0.0 {
        return p;
    }
    let d = p[0].hypot(p[1]);
    let (sin, cos) = (drift * d).sin_cos();
    let k = 1.0 + drift * d;
    [
        k * (cos * p[0] - sin * p[1]),
        k * (sin * p[0] + cos * p[1]),
        p[2],
    ]
}

/// A standard normal sample (Box–Muller; rand_distr would be one more
/// dependency for one line).
pub fn gaussian(rng: &mut impl RngCore) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

//! [`House`]: a row of rooms along x, each of a room category of the table
//! (living, bedroom, office, kitchen, bathroom), furnished with that
//! category's classes and the general ones.

use rand::seq::{IndexedRandom, SliceRandom};
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

use super::SimConfig;
use crate::table::{Domain, EmbeddingTable};

/// How the house is laid out.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// Rooms furnished at random.
    #[default]
    House,
    /// Three rooms that defeat naive matching: room 1 is an exact copy of
    /// room 0, and room 2 is a row of identical chairs. Robot 0 explores all
    /// three; robot 1 sees only room 1, then part of the chair row.
    Symmetric,
    /// Twin rooms (room 1 a copy of room 0) and a small neighbour room next
    /// to room 1 only. Robot 0 explores the twins; robot 1 the neighbour,
    /// then room 1: only negative evidence (its neighbour room would land
    /// inside room 0's twin) tells which twin it saw.
    Twins,
    /// A furnished house whose last room of robot 0's route is a classroom:
    /// a grid of identical desks, each with its chair. Shifted by one
    /// column the grid still matches itself.
    Grid,
}

impl Layout {
    /// The name on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::House => "house",
            Self::Symmetric => "symmetric",
            Self::Twins => "twins",
            Self::Grid => "grid",
        }
    }
}

/// One room.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Its category in the table.
    pub category: String,
    /// Its corner of least x and y, world frame.
    pub origin: [f32; 2],
    /// Its extent along x and y.
    pub size: [f32; 2],
}

/// One object of the house.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimObject {
    /// Class index in the table.
    pub class: usize,
    /// Class name.
    pub label: String,
    /// Index of its room.
    pub room: usize,
    /// Centre, world frame.
    pub position: [f32; 3],
    /// Box size.
    pub size: [f32; 3],
}

/// The rooms and their objects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct House {
    /// Rooms, in order along x.
    pub rooms: Vec<Room>,
    /// Objects, room by room.
    pub objects: Vec<SimObject>,
}

// The room categories of the shipped table that furnish a room by themselves
// ("general" classes join every room).
const ROOM_CATEGORIES: [&str; 5] = ["living", "bedroom", "office", "kitchen", "bathroom"];
// Least distance between two objects' centres, and from a wall.
const MIN_SEPARATION: f32 = 0.8;
const WALL_MARGIN: f32 = 0.3;

impl House {
    /// Generates the house `config` asks for.
    pub fn generate(table: &EmbeddingTable, config: &SimConfig, rng: &mut impl RngCore) -> Self {
        match config.layout {
            Layout::House => Self::furnished(table, config, rng),
            Layout::Symmetric => Self::symmetric(table, config, rng),
            Layout::Twins => Self::twins(table, config, rng),
            Layout::Grid => {
                let mut house = Self::furnished(table, config, rng);
                let room = config.rooms_per_robot.max(1) - 1;
                house.classroom(table, config, room.min(house.rooms.len() - 1));
                house
            }
        }
    }

    /// Number of rooms of a house layout for `config`.
    pub fn room_count(config: &SimConfig) -> usize {
        let robots = config.robots.max(1);
        let span = config.rooms_per_robot.max(1);
        let overlap = config.overlap_rooms.min(span - 1);
        robots * (span - overlap) + overlap
    }

    fn furnished(table: &EmbeddingTable, config: &SimConfig, rng: &mut impl RngCore) -> Self {
        let n = Self::room_count(config);
        let mut house = Self {
            rooms: Vec::with_capacity(n),
            objects: Vec::new(),
        };
        for i in 0..n {
            let category = ROOM_CATEGORIES[rng.random_range(0..ROOM_CATEGORIES.len())];
            let room = house.add_room(config, category);
            let mut pool = classes_of(table, category);
            pool.shuffle(rng);
            let [lo, hi] = config.objects_per_room;
            let count = rng.random_range(lo.min(hi)..=hi.max(lo));
            let mut chosen: Vec<usize> = Vec::new();
            for _ in 0..count {
                let class = match chosen.choose(rng) {
                    Some(&c) if rng.random::<f32>() < config.repeat_probability => c,
                    _ => match pool.pop() {
                        Some(c) => c,
                        None => break,
                    },
                };
                chosen.push(class);
                if let Some(p) = house.free_spot(room, rng) {
                    house.place(table, class, room, p, random_size(rng));
                }
            }
            debug_assert_eq!(room, i);
        }
        house
    }

    // A furnished room and its twin, shifted by one room along x.
    fn twin_rooms(table: &EmbeddingTable, config: &SimConfig, rng: &mut impl RngCore) -> Self {
        let mut house = Self {
            rooms: Vec::new(),
            objects: Vec::new(),
        };
        let category = ROOM_CATEGORIES[rng.random_range(0..ROOM_CATEGORIES.len())];
        let first = house.add_room(config, category);
        let mut pool = classes_of(table, category);
        pool.shuffle(rng);
        for class in pool.into_iter().take(config.objects_per_room[1].max(4)) {
            if let Some(p) = house.free_spot(first, rng) {
                house.place(table, class, first, p, random_size(rng));
            }
        }
        let twin = house.add_room(config, category);
        let dx = config.room_size[0];
        let originals: Vec<SimObject> = house.objects.clone();
        for o in originals {
            let p = [o.position[0] + dx, o.position[1], o.position[2]];
            house.place(table, o.class, twin, p, o.size);
        }
        house
    }

    fn twins(table: &EmbeddingTable, config: &SimConfig, rng: &mut impl RngCore) -> Self {
        let mut house = Self::twin_rooms(table, config, rng);
        let twin_category = house.rooms[0].category.clone();
        let others: Vec<&str> = ROOM_CATEGORIES
            .iter()
            .copied()
            .filter(|c| *c != twin_category)
            .collect();
        let category = others[rng.random_range(0..others.len())];
        let room = house.add_room(config, category);
        let mut pool = classes_of(table, category);
        pool.shuffle(rng);
        // Few objects: its inliers alone would not out-vote the wrong twin.
        for class in pool.into_iter().take(3) {
            if let Some(p) = house.free_spot(room, rng) {
                house.place(table, class, room, p, random_size(rng));
            }
        }
        house
    }

    // Room `room` refurnished as a classroom: 2 rows of 4 desks 1.2 m apart,
    // a chair in front of each.
    fn classroom(&mut self, table: &EmbeddingTable, config: &SimConfig, room: usize) {
        self.objects.retain(|o| o.room != room);
        let class = |name: &str| table.classes.iter().position(|c| c.name == name);
        let (Some(desk), Some(chair)) = (class("desk"), class("chair")) else {
            return;
        };
        let origin = self.rooms[room].origin;
        let [w, h] = config.room_size;
        for row in 0..2 {
            for col in 0..4 {
                let x = origin[0] + w / 2.0 + (col as f32 - 1.5) * 1.2;
                let y = origin[1] + h / 2.0 + (row as f32 - 0.5) * 1.6;
                self.place(table, desk, room, [x, y, 0.4], [1.0, 0.5, 0.75]);
                self.place(table, chair, room, [x, y - 0.6, 0.45], [0.45, 0.45, 0.9]);
            }
        }
        self.objects.sort_by_key(|o| o.room);
    }

    fn symmetric(table: &EmbeddingTable, config: &SimConfig, rng: &mut impl RngCore) -> Self {
        let mut house = Self::twin_rooms(table, config, rng);
        // A row of identical chairs along x, nothing else.
        let row = house.add_room(config, "office");
        let chair = table
            .classes
            .iter()
            .position(|c| c.name == "chair")
            .unwrap_or(0);
        let origin = house.rooms[row].origin;
        let y = origin[1] + config.room_size[1] / 2.0;
        for k in 0..5 {
            let x = origin[0] + 0.6 + 0.9 * k as f32;
            house.place(table, chair, row, [x, y, 0.45], [0.5, 0.5, 0.9]);
        }
        house
    }

    fn add_room(&mut self, config: &SimConfig, category: &str) -> usize {
        let i = self.rooms.len();
        self.rooms.push(Room {
            category: category.to_owned(),
            origin: [i as f32 * config.room_size[0], 0.0],
            size: config.room_size,
        });
        i
    }

    // A centre in `room`, clear of the walls and of the room's objects;
    // `None` when rejection sampling gives up (a crowded room).
    fn free_spot(&self, room: usize, rng: &mut impl RngCore) -> Option<[f32; 3]> {
        let r = &self.rooms[room];
        for _ in 0..200 {
            let p = [
                r.origin[0] + rng.random_range(WALL_MARGIN..r.size[0] - WALL_MARGIN),
                r.origin[1] + rng.random_range(WALL_MARGIN..r.size[1] - WALL_MARGIN),
                rng.random_range(0.2..1.5),
            ];
            let clear = self
                .objects
                .iter()
                .filter(|o| o.room == room)
                .all(|o| (o.position[0] - p[0]).hypot(o.position[1] - p[1]) >= MIN_SEPARATION);
            if clear {
                return Some(p);
            }
        }
        None
    }

    fn place(
        &mut self,
        table: &EmbeddingTable,
        class: usize,
        room: usize,
        position: [f32; 3],
        size: [f32; 3],
    ) {
        self.objects.push(SimObject {
            class,
            label: table.classes[class].name.clone(),
            room,
            position,
            size,
        });
    }

    /// Indices of the objects of `room`.
    pub fn objects_in(&self, room: usize) -> impl Iterator<Item = usize> + '_ {
        (0..self.objects.len()).filter(move |&i| self.objects[i].room == room)
    }
}

/// Indoor classes of `category` and the general ones.
pub(super) fn classes_of(table: &EmbeddingTable, category: &str) -> Vec<usize> {
    (0..table.classes.len())
        .filter(|&c| {
            let k = &table.classes[c];
            k.domain == Domain::Indoor && (k.category == category || k.category == "general")
        })
        .collect()
}

fn random_size(rng: &mut impl RngCore) -> [f32; 3] {
    [
        rng.random_range(0.2..1.2),
        rng.random_range(0.2..1.2),
        rng.random_range(0.2..1.2),
    ]
}

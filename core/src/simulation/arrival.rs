//! [`Order`]: in what order, and in what pieces, a team's deltas reach the
//! service. The merge must end in the same alignments whatever the order
//! ([`Order::Batch`] is the reference the others are compared with).

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::Simulation;
use crate::graph::{CoGraph, EXPLORED_CELL_M, Edge, GraphDelta, NodeId};

/// How the team's deltas arrive.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Order {
    /// Every robot's final graph at once, one delta each, in name order:
    /// what the other orders must end equal to.
    Batch,
    /// One delta per room, round robin, robot_a first: robots explore at
    /// the same time.
    #[default]
    Interleaved,
    /// Round robin without the reference robot (robot_a), whose deltas all
    /// come last: the others meet each other first.
    ReferenceLate,
    /// One node per delta (removals in a delta of their own), robots
    /// interleaved at random (seeded) and so joining at random times.
    Streaming,
    /// Round robin, but the last robot joins only after the others have sent
    /// half of their deltas.
    Joining,
}

impl Order {
    /// Every order, batch first.
    pub const ALL: [Self; 5] = [
        Self::Batch,
        Self::Interleaved,
        Self::ReferenceLate,
        Self::Streaming,
        Self::Joining,
    ];

    /// The name on the command line and in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Batch => "batch",
            Self::Interleaved => "interleaved",
            Self::ReferenceLate => "reference-late",
            Self::Streaming => "streaming",
            Self::Joining => "joining",
        }
    }
}

impl Simulation {
    /// Every delta the team sends, as (robot index, delta) in arrival order
    /// under `order`. Each robot's deltas stay in its own order (seq 1, 2, …).
    pub fn arrivals(&self, order: Order) -> Vec<(usize, GraphDelta)> {
        let n = self.robots.len();
        let streams: Vec<Vec<GraphDelta>> = match order {
            Order::Batch => (0..n).map(|r| vec![self.final_delta(r)]).collect(),
            _ => self.robots.iter().map(|r| r.deltas.clone()).collect(),
        };
        let mut cursor = vec![0usize; n];
        let mut out = Vec::new();
        let take = |r: usize, cursor: &mut Vec<usize>, out: &mut Vec<(usize, GraphDelta)>| {
            if let Some(d) = streams[r].get(cursor[r]) {
                out.push((r, d.clone()));
                cursor[r] += 1;
            }
        };
        match order {
            Order::Batch => (0..n).for_each(|r| take(r, &mut cursor, &mut out)),
            Order::Interleaved | Order::ReferenceLate | Order::Joining => {
                let most = streams.iter().map(Vec::len).max().unwrap_or(0);
                let late = match order {
                    Order::ReferenceLate => Some(0),
                    Order::Joining => Some(n - 1),
                    _ => None,
                };
                let half = most.div_ceil(2);
                for k in 0..most {
                    for r in (0..n).filter(|&r| Some(r) != late) {
                        take(r, &mut cursor, &mut out);
                    }
                    // The joining robot starts once the others are half-way.
                    if order == Order::Joining && k + 1 >= half {
                        take(n - 1, &mut cursor, &mut out);
                    }
                }
                if let Some(late) = late {
                    while cursor[late] < streams[late].len() {
                        take(late, &mut cursor, &mut out);
                    }
                }
            }
            Order::Streaming => return self.streaming(self.config.seed ^ 0x5eed),
        }
        out
    }

    /// [`Order::Streaming`] with its own seed for the interleaving: one node
    /// per delta, each next delta from a robot drawn at random among those
    /// with deltas left.
    pub fn streaming(&self, seed: u64) -> Vec<(usize, GraphDelta)> {
        let streams: Vec<Vec<GraphDelta>> = (0..self.robots.len())
            .map(|r| self.node_by_node(r))
            .collect();
        let mut cursor = vec![0usize; streams.len()];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::new();
        loop {
            let left: Vec<usize> = (0..streams.len())
                .filter(|&r| cursor[r] < streams[r].len())
                .collect();
            let Some(&r) = left.get(rng.random_range(0..left.len().max(1))) else {
                break;
            };
            out.push((r, streams[r][cursor[r]].clone()));
            cursor[r] += 1;
        }
        out
    }

    /// Robot `r`'s final graph as one delta (seq 1).
    pub fn final_delta(&self, r: usize) -> GraphDelta {
        let robot = &self.robots[r];
        let mut graph = CoGraph::new(robot.robot.clone());
        let mut heading = None;
        for d in &robot.deltas {
            // The simulator's deltas apply in order by construction.
            if graph.apply(d).is_ok() && d.heading.is_some() {
                heading = d.heading;
            }
        }
        let mut delta = GraphDelta::new(robot.robot.clone(), 1);
        delta.heading = heading;
        delta.nodes = graph.nodes().values().cloned().collect();
        delta.added_edges = graph.edges().iter().copied().collect();
        delta.explored = graph.explored().iter().copied().collect();
        delta
    }

    // Robot `r`'s deltas cut into one node each: a delta's removals first,
    // then each node with the delta's edges it completes and the explored
    // cells around it; the rest of the cells ride on its last piece.
    fn node_by_node(&self, r: usize) -> Vec<GraphDelta> {
        let robot = &self.robots[r];
        let mut out: Vec<GraphDelta> = Vec::new();
        let next = |out: &mut Vec<GraphDelta>, heading| {
            let mut d = GraphDelta::new(robot.robot.clone(), out.len() as u64 + 1);
            d.heading = heading;
            d
        };
        for d in &robot.deltas {
            if !d.removed_nodes.is_empty() || !d.removed_edges.is_empty() {
                let mut piece = next(&mut out, d.heading);
                piece.removed_nodes = d.removed_nodes.clone();
                piece.removed_edges = d.removed_edges.clone();
                out.push(piece);
            }
            let first_piece = out.len();
            let mut sent: Vec<NodeId> = Vec::new();
            let is_new = |id: NodeId| d.nodes.iter().any(|n| n.id == id);
            // The room's cells go out as the robot sees them: with each node
            // the cells around it, the rest with the room's last piece.
            let mut cells: Vec<[i32; 2]> = d.explored.clone();
            for node in &d.nodes {
                let mut piece = next(&mut out, d.heading);
                sent.push(node.id);
                let near = |c: &[i32; 2]| {
                    let centre = [
                        (c[0] as f32 + 0.5) * EXPLORED_CELL_M,
                        (c[1] as f32 + 0.5) * EXPLORED_CELL_M,
                    ];
                    (centre[0] - node.position[0]).hypot(centre[1] - node.position[1]) <= 1.5
                };
                piece.explored = cells.iter().copied().filter(near).collect();
                cells.retain(|c| !near(c));
                piece.nodes.push(node.clone());
                // An edge travels with the later of its new endpoints.
                let done = |e: &Edge| {
                    let ends = [e.low(), e.high()];
                    ends.contains(&node.id) && ends.iter().all(|&x| !is_new(x) || sent.contains(&x))
                };
                piece.added_edges = d.added_edges.iter().filter(|e| done(e)).copied().collect();
                out.push(piece);
            }
            // Edges between old nodes only.
            let old: Vec<Edge> = d
                .added_edges
                .iter()
                .filter(|e| !is_new(e.low()) && !is_new(e.high()))
                .copied()
                .collect();
            if !old.is_empty() {
                let mut piece = next(&mut out, d.heading);
                piece.added_edges = old;
                out.push(piece);
            }
            if !cells.is_empty() {
                if out.len() == first_piece {
                    let piece = next(&mut out, d.heading);
                    out.push(piece);
                }
                if let Some(last) = out.last_mut() {
                    last.explored.extend(cells);
                }
            }
        }
        out
    }
}

//! [`grid_robot`]: a robot with many nodes on a grid 1 m apart (so none
//! fuse), each feature a row of the table: a large map in a few deltas, for
//! tests of what a map's size costs.

use crate::graph::{Feature, GraphDelta, Node, NodeId, RobotName};
use crate::table::EmbeddingTable;

/// `nodes` nodes of `robot` in deltas of at most `per_delta`, from seq 1.
pub fn grid_robot(
    table: &EmbeddingTable,
    robot: &RobotName,
    nodes: usize,
    per_delta: usize,
) -> Vec<GraphDelta> {
    let side = (nodes as f64).sqrt().ceil() as usize;
    let node = |i: usize| {
        // A prime stride, so that neighbours are of different rows.
        let r = (i * 7919) % table.rows.len();
        Node {
            id: i as NodeId,
            position: [(i % side) as f32, (i / side) as f32, 0.5],
            size: [0.4, 0.4, 0.4],
            label: table.classes[table.rows[r].class].name.clone(),
            feature: Feature::Dense(table.embedding(r).to_vec()),
        }
    };
    (0..nodes)
        .step_by(per_delta.max(1))
        .enumerate()
        .map(|(seq, first)| {
            let mut d = GraphDelta::new(robot.clone(), seq as u64 + 1);
            d.nodes = (first..(first + per_delta.max(1)).min(nodes))
                .map(node)
                .collect();
            d
        })
        .collect()
}

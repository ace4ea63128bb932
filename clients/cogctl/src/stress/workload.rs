//! The delta streams the drills send: a simulated team in one house, each
//! robot sending the objects of its rooms in deltas of a fixed size, then
//! re-observations of what it already has (positions a few millimetres
//! from where each was first sent), as a robot's segmenter refines its map. Deltas are coded
//! with the default codec and encoded as protobuf before a drill starts, so
//! the drill measures the service, not the encoder.

use std::collections::{BTreeMap, BTreeSet};

use anyhow::Context;
use cograph_core::codec::{CompressionPolicy, Compressor};
use cograph_core::graph::{Edge, GraphDelta, Node, NodeId, RobotName};
use cograph_core::shipped;
use cograph_core::simulation::{SimConfig, Simulation};
use cograph_core::wire::encode_delta;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One robot's deltas, seq 1, 2, ... in order.
pub struct RobotStream {
    /// The robot.
    pub robot: RobotName,
    /// Its deltas, coded (what the service stores and replays).
    pub deltas: Vec<GraphDelta>,
    /// The same deltas as protobuf bodies.
    pub bodies: Vec<Vec<u8>>,
}

/// A team's streams.
pub struct Workload {
    /// Robot 0 first.
    pub robots: Vec<RobotStream>,
}

/// `robots` robots with `deltas` deltas of `nodes` nodes each, from the
/// simulated house of `seed`.
pub fn workload(robots: usize, deltas: usize, nodes: usize, seed: u64) -> anyhow::Result<Workload> {
    anyhow::ensure!(
        robots >= 1 && nodes >= 1,
        "at least one robot and one node per delta"
    );
    let table = shipped::table();
    // Enough rooms per robot that its first deltas are all new objects.
    let config = SimConfig {
        seed,
        robots,
        rooms_per_robot: 6,
        ..SimConfig::default()
    };
    let sim = Simulation::generate(&table, &config);
    let codec = shipped::ladder(shipped::DEFAULT_LADDER)
        .context("the default ladder is shipped")?
        .context("the default ladder loads")?;
    let compressor = Compressor::new(&codec, CompressionPolicy::default());
    let vocabulary = shipped::vocabulary();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut out = Vec::with_capacity(robots);
    for r in &sim.robots {
        let mut stream = dense_stream(&r.robot, &r.deltas, deltas, nodes, &mut rng);
        let mut bodies = Vec::with_capacity(stream.len());
        for d in &mut stream {
            compressor.compress(d)?;
            bodies.push(encode_delta(d, &vocabulary)?);
        }
        out.push(RobotStream {
            robot: r.robot.clone(),
            deltas: stream,
            bodies,
        });
    }
    Ok(Workload { robots: out })
}

// The simulator's deltas re-cut into `count` deltas of `per` nodes: new
// objects first (with their edges once both ends are sent), then
// re-observations, oldest first, round and round.
fn dense_stream(
    robot: &RobotName,
    sim: &[GraphDelta],
    count: usize,
    per: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<GraphDelta> {
    let heading = sim.first().and_then(|d| d.heading);
    let mut fresh: Vec<Node> = Vec::new();
    let mut seen = BTreeSet::new();
    for d in sim {
        for n in &d.nodes {
            if seen.insert(n.id) {
                fresh.push(n.clone());
            }
        }
    }
    let edges: BTreeSet<Edge> = sim.iter().flat_map(|d| d.added_edges.clone()).collect();
    let mut sent: BTreeMap<NodeId, Node> = BTreeMap::new();
    let mut sent_edges: BTreeSet<Edge> = BTreeSet::new();
    let mut fresh = fresh.into_iter();
    let mut cursor = 0usize;
    let mut out = Vec::with_capacity(count);
    for seq in 1..=count as u64 {
        let mut delta = GraphDelta::new(robot.clone(), seq);
        delta.heading = heading;
        let mut ids = BTreeSet::new();
        while delta.nodes.len() < per {
            let Some(n) = fresh.next() else { break };
            ids.insert(n.id);
            sent.insert(n.id, n.clone());
            delta.nodes.push(n);
        }
        let known: Vec<NodeId> = sent.keys().copied().collect();
        while delta.nodes.len() < per && ids.len() < known.len() {
            let id = known[cursor % known.len()];
            cursor += 1;
            if !ids.insert(id) {
                continue;
            }
            // Around where it was first sent, as a segmenter's estimate of
            // a still object scatters (it does not wander off).
            let mut node = sent.get(&id).expect("known ids are sent").clone();
            for p in &mut node.position {
                *p += rng.random_range(-0.004..0.004);
            }
            delta.nodes.push(node);
        }
        for e in &edges {
            if !sent_edges.contains(e)
                && sent.contains_key(&e.low())
                && sent.contains_key(&e.high())
            {
                sent_edges.insert(*e);
                delta.added_edges.push(*e);
            }
        }
        out.push(delta);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use cograph_core::graph::CoGraph;

    #[test]
    fn streams_are_valid_in_order_and_full_size() {
        let w = workload(2, 30, 8, 3).unwrap();
        assert_eq!(w.robots.len(), 2);
        for r in &w.robots {
            assert_eq!(r.deltas.len(), 30);
            let mut g = CoGraph::new(r.robot.clone());
            for d in &r.deltas {
                assert_eq!(d.nodes.len(), 8);
                g.apply(d).unwrap();
            }
            // Past the new objects, deltas re-observe: the graph stops growing.
            assert!(g.nodes().len() < 30 * 8);
            assert!(!g.edges().is_empty());
        }
    }
}

#[cfg(test)]
mod many_robots {
    use super::*;

    /// `cogctl load --robots 256` (its stated limit): every robot gets a
    /// valid, distinct name past `robot_z`.
    #[test]
    fn the_stated_most_robots_make_a_workload() {
        let w = workload(super::super::load::MAX_ROBOTS, 2, 4, 5).unwrap();
        assert_eq!(w.robots.len(), super::super::load::MAX_ROBOTS);
        let names: std::collections::BTreeSet<_> =
            w.robots.iter().map(|r| r.robot.clone()).collect();
        assert_eq!(names.len(), w.robots.len());
    }
}

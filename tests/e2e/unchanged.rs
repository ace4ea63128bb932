//! A node sent again exactly as the robot's graph holds it is stored once:
//! its row stays open (no row closed, none written), the robot's graph at
//! every version still reads as it was sent, and a replay without the kept
//! nodes builds the map the live service built, global ids included.

use cograph_core::simulation::{SimConfig, Simulation};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, snapshots_off, table};

async fn rows(db: &std::path::Path) -> (i64, i64) {
    let pool = cograph_tests::TestDb::open(db).await;
    let all = pool.number("SELECT count(*) FROM node_versions").await;
    let closed = pool
        .number("SELECT count(*) FROM node_versions WHERE to_version IS NOT NULL")
        .await;
    pool.close().await;
    (all, closed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_sent_again_unchanged_keeps_its_row_and_replays_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let sim = Simulation::generate(&table(), &SimConfig::default());
    let (a, b) = (sim.final_delta(0), sim.final_delta(1));
    let name = a.robot.to_string();
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    c.push_protobuf(&name, coded_protobuf(&a)).await.unwrap();
    c.push_protobuf(b.robot.as_str(), coded_protobuf(&b))
        .await
        .unwrap();
    // The same nodes again, one of them moved, one edge dropped: only
    // those change.
    let mut again = a.clone();
    again.seq = 2;
    again.nodes[0].position[0] += 0.5;
    again.added_edges.clear();
    again.removed_edges = a.added_edges[..1].to_vec();
    let before = rows(&db).await;
    c.push_protobuf(&name, coded_protobuf(&again))
        .await
        .unwrap();
    let after = rows(&db).await;
    assert_eq!(after.0 - before.0, 1, "rows written: the moved node's only");
    assert_eq!(after.1 - before.1, 1, "rows closed: the moved node's only");

    // Each version reads as it was sent.
    let sent = |d: &cograph_core::graph::GraphDelta| {
        let coded = cograph_core::wire::decode_delta(
            &coded_protobuf(d),
            &cograph_core::shipped::vocabulary(),
            &cograph_core::wire::DecodeLimits::default(),
        )
        .unwrap();
        let mut nodes = cograph_core::wire::JsonDelta::from_delta(&coded).nodes;
        nodes.sort_by_key(|n| n.id);
        nodes
    };
    let v1 = c.robot_graph(&name, Some(1)).await.unwrap();
    let v2 = c.robot_graph(&name, Some(2)).await.unwrap();
    assert_eq!(v1.nodes, sent(&a));
    assert_eq!(v2.nodes, sent(&again));
    assert_eq!(v2.edges.len() + 1, v1.edges.len());

    let live = (c.map(true).await.unwrap(), c.robots().await.unwrap());
    server.stop().await;
    // A full replay (snapshots off) reads the second delta without the kept
    // nodes, and counts them by tier all the same.
    let replayed = TestServer::start(&db, snapshots_off()).await;
    let c = &replayed.client;
    assert_eq!(c.map(true).await.unwrap(), live.0);
    let tiers = |l: &cograph_core::wire::api::RobotList| {
        l.robots
            .iter()
            .map(|r| (r.robot.clone(), r.tiers.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(tiers(&c.robots().await.unwrap()), tiers(&live.1));
    replayed.stop().await;
}

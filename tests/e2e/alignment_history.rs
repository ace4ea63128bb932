//! A simulated three-robot team through the real server: robot_c overlaps
//! only robot_b, forms a pending group with it, and joins when robot_b
//! aligns; every decision is in the alignment history (REST and gRPC), which
//! a restart keeps.

use cograph_core::simulation::{SimConfig, Simulation};
use cograph_core::wire::api::AlignmentState;
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, table};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pending_group_joins_and_the_history_survives_a_restart() {
    let t = table();
    let sim = Simulation::generate(
        &t,
        &SimConfig {
            seed: 1,
            robots: 3,
            heading_known: false,
            ..SimConfig::default()
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    let mut grouped = false;
    for (r, k) in sim.upload_order() {
        let robot = &sim.robots[r];
        let receipt = c
            .push_protobuf(robot.robot.as_str(), coded_protobuf(&robot.deltas[k]))
            .await
            .unwrap();
        if receipt.alignment.state == AlignmentState::Pending
            && !receipt.alignment.pending_group.is_empty()
        {
            grouped = true;
        }
    }
    assert!(grouped, "robot_b and robot_c never showed a pending group");
    let robots = c.robots().await.unwrap();
    for r in &robots.robots {
        assert_eq!(r.alignment.state, AlignmentState::Aligned, "{r:?}");
    }
    let history = c.alignments("robot_c").await.unwrap();
    let joined = history
        .alignments
        .iter()
        .find(|a| a.kind == "joined")
        .unwrap_or_else(|| panic!("{history:?}"));
    assert_eq!(joined.via.as_deref(), Some("robot_b"));
    let want = sim.true_alignment(2);
    let last = history.alignments.last().unwrap();
    let err = (0..3)
        .map(|j| (last.translation[j] - want.translation[j]).powi(2))
        .sum::<f32>()
        .sqrt();
    assert!(err <= 0.1, "robot_c {err} m off");
    assert_eq!(
        c.alignments("robot_a").await.unwrap().alignments[0].kind,
        "anchor"
    );
    let missing = c.alignments("robot_z").await.unwrap_err();
    assert_eq!(missing.status(), Some(404));

    let mut grpc = server.grpc().await;
    let g = grpc.alignments("robot_c").await.unwrap();
    assert_eq!(g.alignments.len(), history.alignments.len());
    assert_eq!(g.alignments[0].kind, history.alignments[0].kind);

    let map_before = c.map(false).await.unwrap();
    server.stop().await;
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    assert_eq!(c.alignments("robot_c").await.unwrap(), history);
    assert_eq!(c.robots().await.unwrap(), robots);
    assert_eq!(c.map(false).await.unwrap(), map_before);
    server.stop().await;
}

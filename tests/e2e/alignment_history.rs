//! A simulated three-robot team through the real server: robot_c overlaps
//! only robot_b, forms a pending group with it, and joins when robot_b
//! aligns; every decision is in the alignment history (REST and gRPC), which
//! a restart keeps.

use cograph_core::simulation::{Layout, Order, SimConfig, Simulation};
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
    for (r, delta) in sim.arrivals(Order::Interleaved) {
        let robot = &sim.robots[r];
        let receipt = c
            .push_protobuf(robot.robot.as_str(), coded_protobuf(&delta))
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

    restart_finds_the_same(server, &db, "robot_c").await;
}

// Stops `server`, starts it again on `db`, and checks that `robot`'s
// history, the robot list and the map (global ids included) came back.
async fn restart_finds_the_same(server: TestServer, db: &std::path::Path, robot: &str) {
    let c = &server.client;
    let history = c.alignments(robot).await.unwrap();
    let robots = c.robots().await.unwrap();
    let map = c.map(false).await.unwrap();
    server.stop().await;
    let server = TestServer::start(db, ServiceConfig::default()).await;
    let c = &server.client;
    assert_eq!(c.alignments(robot).await.unwrap(), history);
    assert_eq!(c.robots().await.unwrap(), robots);
    assert_eq!(c.map(false).await.unwrap(), map);
    server.stop().await;
}

/// Twin rooms, robots interleaved: robot_b aligns to the only twin robot_a
/// has mapped, and the alignment is withdrawn when robot_a maps the other.
/// The withdrawal is in the history (REST and gRPC), the robot reports it,
/// the change feed's map no longer holds robot_b's nodes, and a restart
/// replays to the identical map, global ids included.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_withdrawn_alignment_is_in_the_history_and_survives_a_restart() {
    let t = table();
    let sim = Simulation::generate(
        &t,
        &SimConfig {
            seed: 1,
            layout: Layout::Symmetric,
            ..SimConfig::default()
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    let mut saw_withdrawn = false;
    for (r, delta) in sim.arrivals(Order::Interleaved) {
        let robot = &sim.robots[r];
        c.push_protobuf(robot.robot.as_str(), coded_protobuf(&delta))
            .await
            .unwrap();
        let robots = c.robots().await.unwrap();
        let b = robots.robots.iter().find(|x| x.robot == "robot_b");
        if let Some(b) = b
            && b.alignment.state == AlignmentState::Pending
            && b.alignment.last_decision.as_deref() == Some("withdrawn")
        {
            saw_withdrawn = true;
            let map = c.map(false).await.unwrap();
            assert!(
                map.nodes
                    .iter()
                    .all(|n| n.members.iter().all(|m| m.robot != "robot_b")),
                "robot_b's nodes stayed on the map after its withdrawal"
            );
        }
    }
    assert!(saw_withdrawn, "robot_b was never seen withdrawn");
    let history = c.alignments("robot_b").await.unwrap();
    let kinds: Vec<&str> = history.alignments.iter().map(|a| a.kind.as_str()).collect();
    let w = kinds.iter().position(|k| *k == "withdrawn");
    assert!(w.is_some_and(|w| w > 0), "{kinds:?}");
    let mut grpc = server.grpc().await;
    let g = grpc.alignments("robot_b").await.unwrap();
    let g_kinds: Vec<&str> = g.alignments.iter().map(|a| a.kind.as_str()).collect();
    assert_eq!(g_kinds, kinds);

    restart_finds_the_same(server, &db, "robot_b").await;
}

/// Restarts in the middle of a stream decide exactly as a service that
/// never stopped: the robots' explored cells and graphs come back from the
/// database, and the links judged after a restart see the same evidence.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restarts_mid_stream_end_with_the_same_alignments_and_map() {
    let t = table();
    for seed in 1..=4 {
        let sim = Simulation::generate(
            &t,
            &SimConfig {
                seed,
                layout: Layout::Twins,
                ..SimConfig::default()
            },
        );
        let arrivals = sim.arrivals(Order::ReferenceLate);
        let mut config = ServiceConfig::default();
        config.merge.reference_robot = Some(sim.robots[0].robot.clone());
        let mut ends = Vec::new();
        for restart in [false, true] {
            let dir = tempfile::tempdir().unwrap();
            let db = dir.path().join("cograph.db");
            let mut server = TestServer::start(&db, config.clone()).await;
            for (i, (r, delta)) in arrivals.iter().enumerate() {
                if restart && i > 0 {
                    server.stop().await;
                    server = TestServer::start(&db, config.clone()).await;
                }
                let robot = sim.robots[*r].robot.as_str();
                server
                    .client
                    .push_protobuf(robot, coded_protobuf(delta))
                    .await
                    .unwrap();
            }
            let c = &server.client;
            let history = c.alignments("robot_b").await.unwrap();
            let kinds: Vec<String> = history.alignments.into_iter().map(|a| a.kind).collect();
            ends.push((
                c.robots().await.unwrap(),
                c.map(false).await.unwrap(),
                kinds,
            ));
            server.stop().await;
        }
        assert_eq!(
            ends[0].2, ends[1].2,
            "seed {seed}: decisions differ after restarts"
        );
        assert_eq!(ends[0].0, ends[1].0, "seed {seed}");
        assert_eq!(ends[0].1, ends[1].1, "seed {seed}");
    }
}

//! Feature tiers end to end: a delta whose nodes travel at several tiers of
//! the default ladder (and raw) is decoded and counted per robot and tier
//! (`GET /v1/robots`, `/metrics`, `GET /v1/info`), counted the same after a
//! restart from a saved map and from a full replay, and after migration 0009
//! counts the deltas stored before it; a delta made before
//! ladders (one codec) still goes in; a code no tier makes is refused.

use std::collections::BTreeMap;

use cograph_client::ClientError;
use cograph_core::codec::{CodecLadder, CompressionPolicy, CompressionStats, Compressor};
use cograph_core::graph::{Feature, GraphDelta, Node, RobotName};
use cograph_core::shipped;
use cograph_core::table::RowKind;
use cograph_core::wire::encode_delta;
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, table};

// `n` nodes of `robot` whose features are description rows from `first`,
// compressed with `ladder`: the delta's bytes and what went at each tier.
fn coded(robot: &str, ladder: &CodecLadder, first: usize, n: usize) -> (Vec<u8>, CompressionStats) {
    let t = table();
    let rows: Vec<usize> = (0..t.rows.len())
        .filter(|&i| t.rows[i].kind == RowKind::Description)
        .skip(first)
        .step_by(5)
        .take(n)
        .collect();
    let mut d = GraphDelta::new(RobotName::new(robot).unwrap(), 1);
    for (i, &r) in rows.iter().enumerate() {
        d.nodes.push(Node {
            id: i as u32 + 1,
            // Far apart: no two fuse, and every node stays its own.
            position: [2.0 * i as f32, 0.0, 0.5],
            size: [0.4, 0.4, 0.4],
            label: t.classes[t.rows[r].class].name.clone(),
            feature: Feature::Dense(t.embedding(r).to_vec()),
        });
    }
    let stats = Compressor::new(ladder, CompressionPolicy::default())
        .compress(&mut d)
        .unwrap();
    (encode_delta(&d, &shipped::vocabulary()).unwrap(), stats)
}

// What `GET /v1/robots` should say a compression sent: nodes by tier id.
fn expected_tiers(ladder: &CodecLadder, stats: &CompressionStats) -> BTreeMap<String, u64> {
    let mut m: BTreeMap<String, u64> = ladder
        .tiers()
        .iter()
        .zip(&stats.tiers)
        .filter(|(_, n)| **n > 0)
        .map(|(t, n)| (t.tag().id.clone(), *n as u64))
        .collect();
    if stats.raw > 0 {
        m.insert("raw".into(), stats.raw as u64);
    }
    m
}

async fn tiers_of(server: &TestServer) -> BTreeMap<String, BTreeMap<String, u64>> {
    let robots = server.client.robots().await.unwrap().robots;
    robots.into_iter().map(|r| (r.robot, r.tiers)).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nodes_at_every_tier_are_decoded_counted_and_counted_again_after_a_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("tiers.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    let ladder = shipped::ladder(shipped::DEFAULT_LADDER).unwrap().unwrap();
    let (bytes, stats) = coded("robot_a", &ladder, 0, 40);
    assert!(
        stats.tiers.iter().filter(|&&n| n > 0).count() >= 2,
        "a mix of tiers: {stats:?}"
    );
    c.push_protobuf("robot_a", bytes).await.unwrap();
    // An old client: the 3-number code alone, the rest raw.
    let k3: CodecLadder = shipped::codec(shipped::DEFAULT_CODEC)
        .unwrap()
        .unwrap()
        .into();
    let (old, old_stats) = coded("robot_b", &k3, 1, 30);
    assert!(old_stats.raw > 0 && old_stats.coded > 0, "{old_stats:?}");
    c.push_protobuf("robot_b", old).await.unwrap();

    let robots = c.robots().await.unwrap().robots;
    let a = robots.iter().find(|r| r.robot == "robot_a").unwrap();
    assert_eq!(a.nodes, 40, "every tier's nodes went into the graph");
    assert_eq!(a.codec.as_deref(), Some(shipped::DEFAULT_LADDER));
    assert_eq!(a.tiers, expected_tiers(&ladder, &stats));
    let b = robots.iter().find(|r| r.robot == "robot_b").unwrap();
    assert_eq!(b.codec.as_deref(), Some(shipped::DEFAULT_CODEC));
    assert_eq!(b.tiers, expected_tiers(&k3, &old_stats));
    // The same counts on /metrics, by robot and tier.
    let text = c.metrics().await.unwrap();
    for (tier, n) in &a.tiers {
        let line = format!("cograph_nodes_received_total{{robot=\"robot_a\",tier=\"{tier}\"}} {n}");
        assert!(text.lines().any(|l| l == line), "{line} in\n{text}");
    }
    // The ladder and its tiers are listed.
    let info = c.info().await.unwrap();
    let l = info
        .codecs
        .iter()
        .find(|k| k.id == shipped::DEFAULT_LADDER)
        .unwrap();
    assert_eq!(l.tiers.len(), ladder.tiers().len());
    assert_eq!(l.fingerprint, ladder.fingerprint());
    let before = tiers_of(&server).await;
    let map = c.map(true).await.unwrap();
    server.stop().await;

    if cograph_tests::sqlite_only("a database from before migration 0009 is a SQLite file") {
        return;
    }
    // As a database stored before migration 0009 has it: no tier counts.
    let pool = cograph_tests::sqlite(&db).await;
    sqlx::raw_sql(
        "ALTER TABLE deltas DROP COLUMN tier_counts;
         DELETE FROM _sqlx_migrations WHERE version = 9;",
    )
    .execute(&pool)
    .await
    .unwrap();
    pool.close().await;

    // Counted from the node rows by the migration, then read from the map
    // saved at shutdown, then from every delta replayed.
    for every in [ServiceConfig::default().snapshot_every, 0] {
        let config = ServiceConfig {
            snapshot_every: every,
            ..ServiceConfig::default()
        };
        let again = TestServer::start(&db, config).await;
        assert_eq!(tiers_of(&again).await, before, "snapshot_every {every}");
        assert_eq!(again.client.map(true).await.unwrap(), map);
        again.stop().await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_code_of_a_length_no_tier_makes_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("t.db"), ServiceConfig::default()).await;
    let ladder = shipped::ladder(shipped::DEFAULT_LADDER).unwrap().unwrap();
    let mut d = GraphDelta::new(RobotName::new("robot_a").unwrap(), 1);
    d.codec = Some(ladder.tag().clone());
    d.nodes.push(Node {
        id: 1,
        position: [0.0, 0.0, 0.5],
        size: [0.4, 0.4, 0.4],
        label: "sofa".into(),
        feature: Feature::Code(vec![7; 5]),
    });
    let bytes = encode_delta(&d, &shipped::vocabulary()).unwrap();
    match server.client.push_protobuf("robot_a", bytes).await {
        Err(ClientError::Api { status, body, .. }) => {
            assert_eq!(status, 422);
            assert_eq!(body.error.code, "code_length", "{body:?}");
        }
        other => panic!("expected 422, got {other:?}"),
    }
    assert!(server.client.robots().await.unwrap().robots.is_empty());
    server.stop().await;
}

//! Versions of a robot's graph, and the gRPC API with its change stream.

use cograph_core::graph::GraphDelta;
use cograph_core::shipped;
use cograph_core::wire::{JsonDelta, encode_delta};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, scene, table};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_version_of_a_graph_stays_readable() {
    let t = table();
    let s = scene(&t, 31);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("c.db"), ServiceConfig::default()).await;
    let c = &server.client;
    let a = &s.robots[0];
    c.push_json("robot_a", &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    let mut d2 = GraphDelta::new(a.robot.clone(), 2);
    d2.removed_nodes = vec![1];
    let mut moved = a.delta.nodes[1].clone();
    moved.position[0] += 0.25;
    d2.nodes = vec![moved.clone()];
    c.push_json("robot_a", &JsonDelta::from_delta(&d2))
        .await
        .unwrap();

    let v1 = c.robot_graph("robot_a", Some(1)).await.unwrap();
    let v2 = c.robot_graph("robot_a", None).await.unwrap();
    assert_eq!(v1.nodes.len(), a.delta.nodes.len());
    assert_eq!(v2.version, 2);
    assert_eq!(v2.nodes.len(), a.delta.nodes.len() - 1);
    assert!(v2.nodes.iter().all(|n| n.id != 1));
    assert!(v2.edges.iter().all(|e| e[0] != 1 && e[1] != 1));
    let n2 = v2.nodes.iter().find(|n| n.id == moved.id).unwrap();
    assert_eq!(n2.position, moved.position);
    let n1 = v1.nodes.iter().find(|n| n.id == moved.id).unwrap();
    assert_eq!(n1.position, a.delta.nodes[1].position);
    assert_eq!(
        c.robot_graph("robot_a", Some(0)).await.unwrap().nodes.len(),
        0
    );
    assert_eq!(
        c.robot_graph("robot_a", Some(3))
            .await
            .unwrap_err()
            .status(),
        Some(404)
    );
    assert_eq!(
        c.robot_graph("nobody", None).await.unwrap_err().status(),
        Some(404)
    );
    // The global map followed: robot_a's node 1 is gone from it.
    let map = c.map(false).await.unwrap();
    assert!(map.nodes.iter().all(|n| {
        !n.members
            .iter()
            .any(|m| m.robot == "robot_a" && m.node == 1)
    }));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_uploads_lists_queries_and_streams_changes() {
    let t = table();
    let s = scene(&t, 41);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("c.db"), ServiceConfig::default()).await;
    let mut g = server.grpc().await;
    let mut watch = g.watch().await.unwrap();
    let first = watch.message().await.unwrap().unwrap();
    assert!(first.snapshot && first.upserted.is_empty());

    let a = &s.robots[0];
    let r = g.upload(&coded_protobuf(&a.delta)).await.unwrap();
    assert_eq!(r.version, 1);
    assert_eq!(r.global_nodes_created as usize, a.seen.len());
    let change = watch.message().await.unwrap().unwrap();
    assert!(!change.snapshot);
    assert_eq!(change.upserted.len(), a.seen.len());

    let robots = g.robots().await.unwrap();
    assert_eq!(robots.robots.len(), 1);
    assert_eq!(
        robots.robots[0].codec.as_deref(),
        Some(shipped::DEFAULT_LADDER)
    );
    let map = g.map(false).await.unwrap();
    assert_eq!(map.nodes.len(), a.seen.len());
    let names = t.name_rows();
    let o = &s.objects[a.seen[0].0];
    let reply = g
        .query(cograph_proto::v1::QueryRequest {
            embedding: t.embedding(names[o.class].unwrap()).to_vec(),
            text: None,
            k: Some(1),
            robot: None,
            near: None,
            at: None,
            exact: false,
            map: String::new(),
        })
        .await
        .unwrap();
    assert_eq!(reply.results[0].label, o.label);

    // A bad delta is refused with the field in the message.
    let mut bad = GraphDelta::new(a.robot.clone(), 5);
    bad.heading = Some(0.0);
    let bytes = encode_delta(&bad, &shipped::vocabulary()).unwrap();
    let e = g.upload(&bytes).await.unwrap_err();
    match e {
        cograph_client::ClientError::Grpc(status) => {
            assert_eq!(status.code(), tonic_code_failed_precondition());
            assert!(status.message().starts_with("seq:"), "{}", status.message());
        }
        other => panic!("{other}"),
    }
    server.stop().await;
}

fn tonic_code_failed_precondition() -> tonic::Code {
    tonic::Code::FailedPrecondition
}

/// Time travel: the map and a query as they were between two robots' first
/// deltas, over REST and gRPC; a bad time is a 422 that names `at`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_map_and_queries_answer_as_they_were_at_a_past_time() {
    let t = table();
    let s = scene(&t, 12);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("tt.db"), ServiceConfig::default()).await;
    let c = &server.client;
    let (a, b) = (&s.robots[0], &s.robots[1]);
    let before = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    c.push_json(a.robot.as_str(), &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    let between = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    c.push_protobuf(b.robot.as_str(), coded_protobuf(&b.delta))
        .await
        .unwrap();

    let then = c.map_at(&between, false).await.unwrap();
    assert_eq!(then.nodes.len(), a.seen.len());
    assert!(
        then.nodes
            .iter()
            .all(|n| n.members.iter().all(|m| m.robot == "robot_a"))
    );
    let now = humantime::format_rfc3339_millis(std::time::SystemTime::now()).to_string();
    assert_eq!(
        c.map_at(&now, false).await.unwrap(),
        c.map(false).await.unwrap()
    );
    assert!(c.map_at(&before, false).await.unwrap().nodes.is_empty());
    let err = c.map_at("yesterday", false).await.unwrap_err();
    assert_eq!(err.status(), Some(422));
    assert_eq!(err.body().unwrap().error.field.as_deref(), Some("at"));

    // A query then sees only robot_a's nodes.
    let names = t.name_rows();
    let o = &s.objects[s.shared_objects()[0]];
    let q = cograph_core::wire::api::QueryRequest {
        embedding: t.embedding(names[o.class].unwrap()).to_vec(),
        text: None,
        k: 50,
        robot: None,
        near: None,
        at: Some(between.clone()),
        exact: false,
    };
    let past = c.query(&q).await.unwrap();
    assert_eq!(past.results.len(), a.seen.len());
    assert!(
        past.results
            .iter()
            .all(|r| r.members.iter().all(|m| m.robot == "robot_a"))
    );

    let mut g = server.grpc().await;
    let m = g.map_at(&between).await.unwrap();
    assert_eq!(m.nodes.len(), a.seen.len());
    server.stop().await;
}

/// The map's history lists every delta in the order stored, over REST and
/// gRPC alike, and the map at each entry's time is the map that delta left.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_map_history_lists_each_delta_and_the_map_it_left() {
    let t = table();
    let s = scene(&t, 14);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("h.db"), ServiceConfig::default()).await;
    let c = &server.client;
    assert!(c.map_history().await.unwrap().changes.is_empty());
    let mut after = Vec::new();
    for r in &s.robots {
        // Apart in time, so each entry's time is its own.
        tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        c.push_json(r.robot.as_str(), &JsonDelta::from_delta(&r.delta))
            .await
            .unwrap();
        after.push(c.map(false).await.unwrap());
    }
    let history = c.map_history().await.unwrap();
    let who: Vec<(String, u64)> = history
        .changes
        .iter()
        .map(|h| (h.robot.clone(), h.seq))
        .collect();
    let want: Vec<(String, u64)> = s
        .robots
        .iter()
        .map(|r| (r.robot.to_string(), r.delta.seq))
        .collect();
    assert_eq!(who, want);
    for (entry, map) in history.changes.iter().zip(&after) {
        assert_eq!(&c.map_at(&entry.at, false).await.unwrap(), map, "{entry:?}");
    }
    let mut g = server.grpc().await;
    let over_grpc = g.map_history().await.unwrap();
    let same: Vec<(String, String, u64)> = over_grpc
        .changes
        .into_iter()
        .map(|h| (h.at, h.robot, h.seq))
        .collect();
    let rest: Vec<(String, String, u64)> = history
        .changes
        .into_iter()
        .map(|h| (h.at, h.robot, h.seq))
        .collect();
    assert_eq!(same, rest);
    server.stop().await;
}

/// Restart and time travel read the history a chunk at a time: any chunk
/// size gives back the same deltas (nodes and edges a later chunk's delta
/// removed included), and a time bound stops at the deltas received by then.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stored_history_reads_the_same_in_chunks_of_any_size() {
    let t = table();
    let s = scene(&t, 35);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("c.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    let (a, b) = (&s.robots[0], &s.robots[1]);
    c.push_json("robot_a", &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    let first = std::time::SystemTime::now();
    tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    c.push_protobuf("robot_b", coded_protobuf(&b.delta))
        .await
        .unwrap();
    for seq in 2..=4u64 {
        let mut d = GraphDelta::new(a.robot.clone(), seq);
        d.removed_nodes = vec![seq as u32 - 1];
        let mut moved = a.delta.nodes[seq as usize + 2].clone();
        moved.position[1] += 0.1 * seq as f32;
        d.nodes = vec![moved];
        c.push_json("robot_a", &JsonDelta::from_delta(&d))
            .await
            .unwrap();
    }
    server.stop().await;
    let store = cograph_tests::open_store(&db).await;
    let whole = store.load().await.unwrap();
    assert_eq!(whole.len(), 5);
    assert!(whole.iter().any(|d| !d.delta.removed_edges.is_empty()));
    let same = |x: &cograph_server::store::StoredDelta, y: &cograph_server::store::StoredDelta| {
        x.delta == y.delta && x.decisions == y.decisions && x.bytes == y.bytes && x.codec == y.codec
    };
    for limit in 1..=3 {
        let mut history = store.history(limit, None, 0).await.unwrap();
        let mut read = Vec::new();
        while let Some(chunk) = history.next_chunk().await.unwrap() {
            assert!(chunk.len() <= limit);
            read.extend(chunk);
        }
        history.close().await.unwrap();
        assert_eq!(read.len(), whole.len(), "chunks of {limit}");
        assert!(
            read.iter().zip(&whole).all(|(x, y)| same(x, y)),
            "chunks of {limit}"
        );
    }
    let mut history = store.history(10, Some(first), 0).await.unwrap();
    let then = history.next_chunk().await.unwrap().unwrap();
    assert_eq!(then.len(), 1);
    assert!(same(&then[0], &whole[0]));
    assert!(history.next_chunk().await.unwrap().is_none());
    history.close().await.unwrap();
    store.close().await;
}

/// A database written before migration 0008 (version rows keyed by node
/// first) reads the same after it: every version of every robot's graph,
/// and the map a restart rebuilds.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn versions_stored_under_the_old_key_read_the_same_after_the_migration() {
    if cograph_tests::sqlite_only("the old key is a SQLite migration's (0008, 0014)") {
        return;
    }
    let t = table();
    let s = scene(&t, 33);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("c.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    // Two robots, three versions each: a move and a removal among them.
    for r in &s.robots[..2] {
        c.push_protobuf(r.robot.as_str(), coded_protobuf(&r.delta))
            .await
            .unwrap();
        let mut d2 = GraphDelta::new(r.robot.clone(), 2);
        let mut moved = r.delta.nodes[0].clone();
        moved.position[1] += 0.3;
        d2.nodes = vec![moved];
        // Sent raw: the wire's int8 feature, which rows keep since 0014.
        c.push_protobuf(
            r.robot.as_str(),
            encode_delta(&d2, &shipped::vocabulary()).unwrap(),
        )
        .await
        .unwrap();
        let mut d3 = GraphDelta::new(r.robot.clone(), 3);
        d3.removed_nodes = vec![r.delta.nodes[1].id];
        c.push_protobuf(r.robot.as_str(), coded_protobuf(&d3))
            .await
            .unwrap();
    }
    async fn every_version(
        c: &cograph_client::Client,
        robots: &[cograph_core::scenario::RobotView],
    ) -> Vec<cograph_core::wire::api::RobotGraphView> {
        let mut out = Vec::new();
        for r in robots {
            for v in 1..=3 {
                out.push(c.robot_graph(r.robot.as_str(), Some(v)).await.unwrap());
            }
        }
        out
    }
    let before = (
        every_version(c, &s.robots[..2]).await,
        c.map(true).await.unwrap(),
    );
    server.stop().await;

    // Back to the key before 0008, as an older database has it: and so
    // before 0014 too, raw features as little-endian floats.
    let pool = cograph_tests::sqlite(&db).await;
    let raw: Vec<(String, i64, i64, Vec<u8>, f64)> = sqlx::query_as(
        "SELECT robot, node, from_version, feature, raw_scale FROM node_versions
         WHERE raw_scale IS NOT NULL",
    )
    .fetch_all(&pool)
    .await
    .unwrap();
    assert!(!raw.is_empty(), "no raw features to read back");
    for (robot, node, from, bytes, scale) in raw {
        let q = cograph_core::graph::QuantizedFeature::from_wire(
            scale as f32,
            bytes.iter().map(|&b| b as i8).collect(),
        );
        let floats: Vec<u8> = q.values().iter().flat_map(|x| x.to_le_bytes()).collect();
        sqlx::query(
            "UPDATE node_versions SET feature = ?, raw_scale = NULL
             WHERE robot = ? AND node = ? AND from_version = ?",
        )
        .bind(floats)
        .bind(robot)
        .bind(node)
        .bind(from)
        .execute(&pool)
        .await
        .unwrap();
    }
    let key = "SELECT sql FROM sqlite_master WHERE name = 'node_versions'";
    let sql: String = sqlx::query_scalar(key).fetch_one(&pool).await.unwrap();
    assert!(
        sql.contains("PRIMARY KEY (robot, from_version, node)"),
        "{sql}"
    );
    sqlx::raw_sql(
        "CREATE TABLE old (robot TEXT NOT NULL REFERENCES robots(name), node INTEGER NOT NULL,
           from_version INTEGER NOT NULL, to_version INTEGER, x REAL NOT NULL, y REAL NOT NULL,
           z REAL NOT NULL, sx REAL NOT NULL, sy REAL NOT NULL, sz REAL NOT NULL,
           label TEXT NOT NULL, code BLOB, feature BLOB NOT NULL,
           PRIMARY KEY (robot, node, from_version));
         INSERT INTO old SELECT robot, node, from_version, to_version, x, y, z, sx, sy, sz,
           label, code, feature FROM node_versions;
         DROP TABLE node_versions;
         ALTER TABLE old RENAME TO node_versions;
         CREATE INDEX node_versions_by_version ON node_versions (robot, from_version);
         CREATE INDEX node_versions_by_end ON node_versions (robot, to_version) WHERE to_version IS NOT NULL;
         CREATE INDEX node_versions_open ON node_versions (robot, node) WHERE to_version IS NULL;
         DELETE FROM _sqlx_migrations WHERE version IN (8, 14);",
    )
    .execute(&pool)
    .await
    .unwrap();
    pool.close().await;

    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    let after = (
        every_version(c, &s.robots[..2]).await,
        c.map(true).await.unwrap(),
    );
    assert_eq!(after, before);
    assert_eq!(after.0[2].nodes.len(), s.robots[0].delta.nodes.len() - 1);
    // And the robots write on under the new key.
    let r = &s.robots[0];
    let mut d4 = GraphDelta::new(r.robot.clone(), 4);
    d4.nodes = vec![r.delta.nodes[2].clone()];
    c.push_protobuf(r.robot.as_str(), coded_protobuf(&d4))
        .await
        .unwrap();
    assert_eq!(
        c.robot_graph(r.robot.as_str(), None).await.unwrap().version,
        4
    );
    server.stop().await;
    let pool = cograph_tests::sqlite(&db).await;
    let sql: String = sqlx::query_scalar(key).fetch_one(&pool).await.unwrap();
    assert!(
        sql.contains("PRIMARY KEY (robot, from_version, node)"),
        "{sql}"
    );
    pool.close().await;
}

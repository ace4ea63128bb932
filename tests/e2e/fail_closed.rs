//! Transient refusals and failing closed: copies of a delta sent at once
//! get 200 or 503 with Retry-After (never 500), over REST and gRPC; a failed
//! write whose rebuild fails too stops writes (503 `writes_stopped`, and
//! `/healthz` says why) until a restart rebuilds the map from the database.

use cograph_core::graph::GraphDelta;
use cograph_core::scenario::{Scene, SceneConfig};
use cograph_core::wire::JsonDelta;
use cograph_proto::v1::map_service_client::MapServiceClient;
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, table};
use prost::Message;
use reqwest::StatusCode;

/// One attempt, REST or gRPC, with no client-side retry: the status as
/// HTTP would say it, and the Retry-After seconds if any. Both send the same
/// coded protobuf, so copies over either transport are the same delta.
async fn send_once(server: &TestServer, delta: &GraphDelta, grpc: bool) -> (u16, Option<u64>) {
    let bytes = coded_protobuf(delta);
    if grpc {
        let mut c = MapServiceClient::connect(server.grpc_url.clone())
            .await
            .unwrap();
        let msg = cograph_proto::v1::GraphDelta::decode(bytes.as_slice()).unwrap();
        return match c.upload_delta(msg).await {
            Ok(_) => (200, None),
            Err(s) => {
                let retry = s
                    .metadata()
                    .get("retry-after")
                    .and_then(|v| v.to_str().ok()?.parse().ok());
                let status = match s.code() {
                    tonic::Code::Unavailable => 503,
                    tonic::Code::Internal => 500,
                    other => panic!("gRPC {other:?}: {}", s.message()),
                };
                (status, retry)
            }
        };
    }
    let r = reqwest::Client::new()
        .post(format!(
            "{}/v1/robots/{}/deltas",
            server.http_url, delta.robot
        ))
        .header("content-type", "application/x-protobuf")
        .body(bytes)
        .send()
        .await
        .unwrap();
    let retry = r
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok()?.parse().ok());
    (r.status().as_u16(), retry)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_copies_of_a_delta_get_200_or_503_never_500() {
    let t = table();
    let scene = Scene::generate(
        &t,
        &SceneConfig {
            seed: 7,
            robots: 4,
            ..SceneConfig::default()
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("c.db"), ServiceConfig::default()).await;
    let mut unavailable = 0;
    for seq in 1..=3u64 {
        let deltas: Vec<GraphDelta> = scene
            .robots
            .iter()
            .map(|r| {
                let mut d = r.delta.clone();
                d.seq = seq;
                if seq > 1 {
                    // Later versions move one node, so each is a real change.
                    d.nodes.truncate(1);
                    d.nodes[0].position[0] += 0.1 * seq as f32;
                    d.added_edges.clear();
                }
                d
            })
            .collect();
        // 8 copies of each robot's delta at once, half over each transport.
        let sends = deltas.iter().flat_map(|d| {
            let server = &server;
            (0..8).map(move |i| async move { (d, send_once(server, d, i % 2 == 1).await) })
        });
        let answers = futures_util::future::join_all(sends).await;
        for (d, (status, retry)) in &answers {
            match status {
                200 => {}
                503 => {
                    unavailable += 1;
                    assert!(retry.is_some_and(|s| s >= 1), "503 without Retry-After");
                }
                other => panic!("{} seq {}: {other}", d.robot, d.seq),
            }
        }
        // Each robot got at least one 200, or it is sent again as told.
        for d in &deltas {
            if !answers
                .iter()
                .any(|(a, (s, _))| a.robot == d.robot && *s == 200)
            {
                let (status, _) = send_once(&server, d, false).await;
                assert_eq!(status, 200, "{} seq {} again", d.robot, d.seq);
            }
        }
    }
    eprintln!("{unavailable} of 96 copies answered 503");
    // The Rust clients send a copy again on 503 by themselves: 8 copies
    // each (REST and gRPC) all land with the same answer.
    let mut grpc = server.grpc().await;
    let copies = scene.robots.iter().flat_map(|r| {
        let mut d = r.delta.clone();
        d.seq = 4;
        d.nodes.truncate(1);
        d.added_edges.clear();
        let bytes = coded_protobuf(&d);
        let (rest, grpc) = (server.client.clone(), grpc.clone());
        (0..8).map(move |i| {
            let (bytes, rest) = (bytes.clone(), rest.clone());
            let robot = d.robot.to_string();
            let mut grpc = grpc.clone();
            async move {
                if i % 2 == 0 {
                    rest.push_protobuf(&robot, bytes).await.map(|r| r.version)
                } else {
                    grpc.upload(&bytes).await.map(|r| r.version)
                }
            }
        })
    });
    for answer in futures_util::future::join_all(copies).await {
        assert_eq!(answer.unwrap(), 4);
    }
    let robots = grpc.robots().await.unwrap();
    assert_eq!(robots.robots.len(), 4);
    assert!(robots.robots.iter().all(|r| r.version == 4), "{robots:?}");
    server.stop().await;
}

/// Renames the `deltas` table, from outside the service, so that both a
/// write and the rebuild after it fail; `back` renames it back.
async fn sabotage(db: &std::path::Path, back: bool) {
    let pool = cograph_tests::TestDb::open(db).await;
    let sql = if back {
        "ALTER TABLE deltas_away RENAME TO deltas"
    } else {
        "ALTER TABLE deltas RENAME TO deltas_away"
    };
    pool.exec(sql).await;
    pool.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_write_whose_rebuild_fails_stops_writes_until_restart() {
    let t = table();
    let scene = cograph_tests::scene(&t, 31);
    let a = &scene.robots[0];
    let b = &scene.robots[1];
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("f.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let http = reqwest::Client::new();
    let health = |url: String| {
        let http = http.clone();
        async move {
            let r = http.get(format!("{url}/healthz")).send().await.unwrap();
            (r.status(), r.text().await.unwrap())
        }
    };
    assert_eq!(send_once(&server, &a.delta, false).await.0, 200);
    assert_eq!(health(server.http_url.clone()).await.0, StatusCode::OK);

    sabotage(&db, false).await;
    // The write fails (a server failure), and so does the rebuild after it.
    assert_eq!(send_once(&server, &b.delta, false).await.0, 500);
    // From now on writes are refused as unavailable, over both transports,
    // and the health check says why.
    for grpc in [false, true] {
        let (status, retry) = send_once(&server, &b.delta, grpc).await;
        assert_eq!(status, 503, "grpc {grpc}");
        assert!(retry.is_some());
    }
    let r = http
        .post(format!("{}/v1/robots/robot_b/deltas", server.http_url))
        .json(&JsonDelta::from_delta(&b.delta))
        .send()
        .await
        .unwrap();
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "writes_stopped", "{body}");
    let (status, why) = health(server.http_url.clone()).await;
    assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE);
    assert!(
        why.contains("writes stopped") && why.contains("Restart"),
        "{why}"
    );
    server.stop().await;

    // A restart rebuilds the map from what is stored: robot_a only.
    sabotage(&db, true).await;
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    assert_eq!(health(server.http_url.clone()).await.0, StatusCode::OK);
    let robots = server.client.robots().await.unwrap();
    assert_eq!(robots.robots.len(), 1, "{robots:?}");
    assert_eq!(send_once(&server, &b.delta, false).await.0, 200);
    server.stop().await;
}

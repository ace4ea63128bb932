//! Many maps per deployment: each map is a namespace of its own under
//! `/v1/maps/{map}/…` (gRPC: the `map` field, an upload's `cograph-map`
//! metadata), with its own robots, team map and thresholds, kept over a
//! restart; the routes without a map are the map `default`; tokens can be
//! limited to maps.

use cograph_client::{Client, GrpcClient};
use cograph_core::wire::JsonDelta;
use cograph_core::wire::api::{AlignmentState, MapRequest, Role, TokenRequest};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, scene, table};
use reqwest::StatusCode;

// Thresholds under which no second robot ever aligns: too many inliers asked.
fn never_align(server: &ServiceConfig) -> cograph_core::merge::MergeConfig {
    cograph_core::merge::MergeConfig {
        n_inlier: 100_000,
        n_inlier_free_yaw: 100_000,
        ..server.merge.clone()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn maps_are_namespaces_with_their_own_robots_map_and_thresholds() {
    let t = table();
    let s = scene(&t, 21);
    let (a, b) = (&s.robots[0], &s.robots[1]);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("m.db");
    let config = ServiceConfig::default();
    let server = TestServer::start(&db, config.clone()).await;
    let url = server.http_url.clone();
    let http = reqwest::Client::new();
    let root = &server.client;

    // Made, made again the same (fine), made again otherwise (409).
    let made = root
        .create_map("site-a", &MapRequest::default())
        .await
        .unwrap();
    assert_eq!(made.thresholds, config.merge);
    let again = root
        .create_map("site-a", &MapRequest::default())
        .await
        .unwrap();
    assert_eq!(again, made);
    let strict = MapRequest {
        thresholds: Some(never_align(&config)),
    };
    root.create_map("site-b", &strict).await.unwrap();
    let e = root
        .create_map("site-b", &MapRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(409), "{e}");
    let e = root
        .create_map("default", &MapRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(409), "{e}");
    for bad in ["Site", "-a", "a.b"] {
        let e = root
            .create_map(bad, &MapRequest::default())
            .await
            .unwrap_err();
        assert_eq!(e.status(), Some(422), "{bad}: {e}");
    }
    let mut negative = config.merge.clone();
    negative.d_merge = -1.0;
    let e = root
        .create_map(
            "site-c",
            &MapRequest {
                thresholds: Some(negative),
            },
        )
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(422), "{e}");
    let names: Vec<String> = root
        .maps()
        .await
        .unwrap()
        .maps
        .into_iter()
        .map(|m| m.name.to_string())
        .collect();
    assert_eq!(names, ["default", "site-a", "site-b"]);

    // The default map gets robot A only; site-a both robots (REST); site-b
    // both robots, B through gRPC with the map in its metadata.
    let in_a = Client::new(url.clone()).in_map("site-a");
    let in_b = Client::new(url.clone()).in_map("site-b");
    root.push_json(a.robot.as_str(), &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    for c in [&in_a, &in_b] {
        c.push_json(a.robot.as_str(), &JsonDelta::from_delta(&a.delta))
            .await
            .unwrap();
    }
    let rb = in_a
        .push_protobuf(b.robot.as_str(), coded_protobuf(&b.delta))
        .await
        .unwrap();
    assert_eq!(rb.alignment.state, AlignmentState::Aligned, "{rb:?}");
    let mut grpc_b = GrpcClient::connect(server.grpc_url.clone())
        .await
        .unwrap()
        .in_map("site-b");
    let reply = grpc_b.upload(&coded_protobuf(&b.delta)).await.unwrap();
    assert_eq!(
        reply.alignment.unwrap().state,
        cograph_proto::v1::alignment::State::Pending as i32,
        "site-b's own thresholds hold there"
    );

    assert_eq!(root.robots().await.unwrap().robots.len(), 1);
    assert_eq!(in_a.robots().await.unwrap().robots.len(), 2);
    assert_eq!(grpc_b.robots().await.unwrap().robots.len(), 2);
    let default_map = root.map(false).await.unwrap();
    let a_map = in_a.map(false).await.unwrap();
    assert_eq!(default_map.nodes.len(), a.seen.len());
    assert_eq!(
        a_map.nodes.len(),
        s.objects.len(),
        "both robots fused in site-a"
    );
    // `/v1/maps/default/…` is `/v1/…`.
    let via_default = Client::new(url.clone()).in_map("default");
    assert_eq!(via_default.map(false).await.unwrap(), default_map);
    let info_b = in_b.info().await.unwrap();
    assert_eq!(info_b.thresholds, never_align(&config));
    // A map not made, a name no map can have.
    let r = http
        .get(format!("{url}/v1/maps/nowhere/robots"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NOT_FOUND);
    let body = r.text().await.unwrap();
    assert!(body.contains("PUT /v1/maps/nowhere"), "{body}");
    let r = http
        .get(format!("{url}/v1/maps/Nope/map"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let mut grpc_none = GrpcClient::connect(server.grpc_url.clone())
        .await
        .unwrap()
        .in_map("nowhere");
    let e = grpc_none.robots().await.unwrap_err();
    assert!(e.to_string().contains("nowhere"), "{e}");

    // Each map's change feed starts from its own map.
    let mut watch = grpc_b.watch().await.unwrap();
    let first = watch.message().await.unwrap().unwrap();
    let b_map = in_b.map(false).await.unwrap();
    assert!(first.snapshot);
    assert_eq!(first.upserted.len(), b_map.nodes.len());
    drop(watch);

    // A restart opens every map again as it was.
    let before = (
        default_map,
        a_map,
        b_map,
        in_a.robots().await.unwrap(),
        in_b.robots().await.unwrap(),
    );
    server.stop().await;
    let server = TestServer::start(&db, config.clone()).await;
    let url = server.http_url.clone();
    let in_a = Client::new(url.clone()).in_map("site-a");
    let in_b = Client::new(url.clone()).in_map("site-b");
    let after = (
        server.client.map(false).await.unwrap(),
        in_a.map(false).await.unwrap(),
        in_b.map(false).await.unwrap(),
        in_a.robots().await.unwrap(),
        in_b.robots().await.unwrap(),
    );
    assert_eq!(after, before);
    assert_eq!(
        in_b.info().await.unwrap().thresholds,
        never_align(&config),
        "a map keeps its thresholds"
    );
    server.stop().await;
}

fn token(role: Role, robot: Option<&str>, maps: &[&str]) -> TokenRequest {
    TokenRequest {
        role,
        robot: robot.map(Into::into),
        label: "maps".into(),
        maps: maps
            .iter()
            .map(|m| cograph_core::wire::MapName::new(*m).unwrap())
            .collect(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_limited_to_maps_acts_only_there() {
    let t = table();
    let s = scene(&t, 22);
    let a = &s.robots[0];
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let config = ServiceConfig {
        auth: true,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&db, config).await;
    let store = cograph_tests::open_store(&db).await;
    let admin = cograph_server::auth::create_token(&store, token(Role::Admin, None, &[]))
        .await
        .unwrap()
        .token;
    // A map must exist before a token names it.
    let e = cograph_server::auth::create_token(&store, token(Role::Admin, None, &["site-a"]))
        .await
        .unwrap_err();
    assert_eq!(e.code(), "unknown_map", "{e}");
    store.close().await;
    let url = &server.http_url;
    let root = Client::with_token(url.clone(), Some(&admin)).unwrap();
    for m in ["site-a", "site-b"] {
        root.create_map(m, &MapRequest::default()).await.unwrap();
    }
    let limited = root
        .create_token(&token(Role::Admin, None, &["site-a"]))
        .await
        .unwrap();
    assert_eq!(limited.info.maps.len(), 1);
    let robot = root
        .create_token(&token(Role::Robot, Some(a.robot.as_str()), &["site-a"]))
        .await
        .unwrap()
        .token;
    let limited = limited.token;
    let delta = JsonDelta::from_delta(&a.delta);

    let as_limited = |map: &str| {
        Client::with_token(url.clone(), Some(&limited))
            .unwrap()
            .in_map(map)
    };
    as_limited("site-a").robots().await.unwrap();
    as_limited("site-a")
        .backup(&mut tokio::io::sink())
        .await
        .ok();
    for m in ["site-b", "default"] {
        let e = as_limited(m).robots().await.unwrap_err();
        assert_eq!(e.status(), Some(403), "{m}: {e}");
        assert!(e.to_string().contains("site-a"), "{e}");
    }
    // It may read the list of maps, but not manage tokens or make maps.
    assert_eq!(as_limited("site-a").maps().await.unwrap().maps.len(), 3);
    let e = as_limited("site-a").tokens().await.unwrap_err();
    assert_eq!(e.status(), Some(403), "{e}");
    let e = as_limited("site-a")
        .create_map("site-c", &MapRequest::default())
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(403), "{e}");

    // A robot token limited to site-a uploads there and nowhere else.
    let as_robot = |map: &str| {
        Client::with_token(url.clone(), Some(&robot))
            .unwrap()
            .in_map(map)
    };
    as_robot("site-a")
        .push_json(a.robot.as_str(), &delta)
        .await
        .unwrap();
    let e = as_robot("site-b")
        .push_json(a.robot.as_str(), &delta)
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(403), "{e}");
    let mut grpc = GrpcClient::connect_with_token(server.grpc_url.clone(), Some(&robot))
        .await
        .unwrap()
        .in_map("site-b");
    let e = grpc.upload(&coded_protobuf(&a.delta)).await.unwrap_err();
    assert!(e.to_string().contains("site-a"), "{e}");
    assert!(
        root.in_map("site-b")
            .robots()
            .await
            .unwrap()
            .robots
            .is_empty()
    );
    server.stop().await;
}

//! Access and limits: with auth on, 401 without a good token, 403 for the
//! wrong role or robot, over REST and gRPC; tokens made and revoked through
//! the API; deltas over a robot's rate answered 429 with Retry-After; an
//! upload cut off by the request timeout still lands whole.

use cograph_client::{Client, GrpcClient};
use cograph_core::wire::JsonDelta;
use cograph_core::wire::api::{Role, TokenRequest};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, coded_protobuf, scene, table};
use reqwest::StatusCode;

fn token_request(role: Role, robot: Option<&str>) -> TokenRequest {
    TokenRequest {
        role,
        robot: robot.map(Into::into),
        label: "e2e".into(),
        maps: Vec::new(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_guard_every_route_by_role_and_robot() {
    let t = table();
    let s = scene(&t, 31);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("a.db");
    let config = ServiceConfig {
        auth: true,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&db, config).await;
    // The first admin token goes straight into the database, as
    // `cogctl token create --db` does, while the server runs.
    let store = cograph_tests::open_store(&db).await;
    let admin = cograph_server::auth::create_token(&store, token_request(Role::Admin, None))
        .await
        .unwrap()
        .token;
    store.close().await;

    let url = &server.http_url;
    let http = reqwest::Client::new();
    // Health and the API document are open; data is not.
    assert_eq!(
        http.get(format!("{url}/healthz"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    assert_eq!(
        http.get(format!("{url}/openapi.json"))
            .send()
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    let r = http.get(format!("{url}/v1/robots")).send().await.unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(r.headers()["www-authenticate"], "Bearer");
    let r = http
        .get(format!("{url}/v1/map"))
        .bearer_auth("cg_00000000_nope")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED);
    // A token in the URL counts only on the event feed (an EventSource
    // cannot set headers); everywhere else it would end up in logs.
    for route in ["/v1/robots", "/v1/map", "/v1/tokens"] {
        let r = http
            .get(format!("{url}{route}?access_token={admin}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "{route}");
    }
    let r = http
        .post(format!("{url}/v1/tokens?access_token={admin}"))
        .json(&token_request(Role::Admin, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::UNAUTHORIZED, "minting a token");
    let r = http
        .get(format!("{url}/v1/events?access_token={admin}"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "the event feed");
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/event-stream")
    );
    drop(r);

    let admin_client = Client::with_token(url.clone(), Some(&admin)).unwrap();
    let robot_a = admin_client
        .create_token(&token_request(Role::Robot, Some("robot_a")))
        .await
        .unwrap();
    let operator = admin_client
        .create_token(&token_request(Role::Operator, None))
        .await
        .unwrap();
    // A robot token must name its robot.
    let err = admin_client
        .create_token(&token_request(Role::Robot, None))
        .await
        .unwrap_err();
    assert_eq!(err.body().unwrap().error.code, "missing_robot");

    let as_a = Client::with_token(url.clone(), Some(&robot_a.token)).unwrap();
    let as_operator = Client::with_token(url.clone(), Some(&operator.token)).unwrap();
    let [a, b] = [&s.robots[0], &s.robots[1]];
    as_a.push_json("robot_a", &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    // Not its robot, not its role.
    let err = as_a
        .push_json("robot_b", &JsonDelta::from_delta(&b.delta))
        .await
        .unwrap_err();
    assert!(
        matches!(err, cograph_client::ClientError::Api { status: 403, .. }),
        "{err}"
    );
    let err = as_operator
        .push_json("robot_b", &JsonDelta::from_delta(&b.delta))
        .await
        .unwrap_err();
    assert!(
        matches!(err, cograph_client::ClientError::Api { status: 403, .. }),
        "{err}"
    );
    assert!(matches!(
        as_a.tokens().await.unwrap_err(),
        cograph_client::ClientError::Api { status: 403, .. }
    ));
    // Both read.
    assert_eq!(as_a.robots().await.unwrap().robots.len(), 1);
    assert_eq!(
        as_operator.map(false).await.unwrap().nodes.len(),
        a.delta.nodes.len()
    );
    let listed = admin_client.tokens().await.unwrap().tokens;
    assert_eq!(listed.len(), 3);
    assert!(
        listed
            .iter()
            .all(|t| !t.id.is_empty() && t.revoked_at.is_none())
    );

    // gRPC: the same rules through metadata.
    let mut anonymous = server.grpc().await;
    let status = match anonymous.robots().await.unwrap_err() {
        cograph_client::ClientError::Grpc(s) => s,
        other => panic!("{other}"),
    };
    assert_eq!(status.code(), tonic::Code::Unauthenticated);
    let mut grpc_a = GrpcClient::connect_with_token(server.grpc_url.clone(), Some(&robot_a.token))
        .await
        .unwrap();
    assert_eq!(grpc_a.robots().await.unwrap().robots.len(), 1);
    let status = match grpc_a.upload(&coded_protobuf(&b.delta)).await.unwrap_err() {
        cograph_client::ClientError::Grpc(s) => s,
        other => panic!("{other}"),
    };
    assert_eq!(status.code(), tonic::Code::PermissionDenied);

    // Revoked: refused from the next request on.
    admin_client.revoke_token(&robot_a.info.id).await.unwrap();
    let err = as_a.robots().await.unwrap_err();
    assert!(
        matches!(err, cograph_client::ClientError::Api { status: 401, .. }),
        "{err}"
    );
    assert!(admin_client.revoke_token(&robot_a.info.id).await.is_err());
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_over_its_rate_gets_429_with_retry_after() {
    let t = table();
    let s = scene(&t, 32);
    let dir = tempfile::tempdir().unwrap();
    let config = ServiceConfig {
        max_deltas_per_second: 2,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&dir.path().join("r.db"), config).await;
    let a = &s.robots[0];
    let http = reqwest::Client::new();
    let url = format!("{}/v1/robots/robot_a/deltas", server.http_url);
    let mut statuses = Vec::new();
    let mut retry_after = None;
    // Retries of seq 1 are answered from the store, so each costs budget
    // without changing anything: the third in a burst of two is refused.
    for _ in 0..3 {
        let r = http
            .post(&url)
            .json(&JsonDelta::from_delta(&a.delta))
            .send()
            .await
            .unwrap();
        statuses.push(r.status());
        if r.status() == StatusCode::TOO_MANY_REQUESTS {
            retry_after = r.headers().get("retry-after").cloned();
            let body: serde_json::Value = r.json().await.unwrap();
            assert_eq!(body["error"]["code"], "rate_limited");
        }
    }
    assert_eq!(statuses[..2], [StatusCode::OK, StatusCode::OK]);
    assert_eq!(statuses[2], StatusCode::TOO_MANY_REQUESTS);
    let wait: u64 = retry_after.unwrap().to_str().unwrap().parse().unwrap();
    assert!((1..=2).contains(&wait));
    // Other robots have their own budget; the robot's refills.
    let b = &s.robots[1];
    let ok = server
        .client
        .push_json("robot_b", &JsonDelta::from_delta(&b.delta))
        .await;
    assert!(ok.is_ok());
    tokio::time::sleep(std::time::Duration::from_millis(600)).await;
    let again = http
        .post(&url)
        .json(&JsonDelta::from_delta(&a.delta))
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), StatusCode::OK);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_cut_off_by_the_timeout_still_lands_whole() {
    let t = table();
    let s = scene(&t, 33);
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    let config = ServiceConfig {
        // Shorter than a durable commit: every upload times out.
        request_timeout_ms: 1,
        ..ServiceConfig::default()
    };
    let a = &s.robots[0];
    // The timer also runs while the body is still arriving, so on a busy
    // machine an upload can time out before it was taken in at all (then
    // nothing is stored, also whole). Try again until one was taken in.
    for _ in 0..10 {
        let server = TestServer::start(&db, config.clone()).await;
        let r = reqwest::Client::new()
            .post(format!("{}/v1/robots/robot_a/deltas", server.http_url))
            .json(&JsonDelta::from_delta(&a.delta))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::REQUEST_TIMEOUT);
        let body: serde_json::Value = r.json().await.unwrap();
        assert_eq!(body["error"]["code"], "timeout");
        // The request stopped waiting; the delta did not stop half-way.
        server.stop().await;
        let store = cograph_tests::open_store(&db).await;
        let stored = store.load().await.unwrap();
        store.close().await;
        if let [only] = &stored[..] {
            assert_eq!(only.delta.nodes.len(), a.delta.nodes.len());
            return;
        }
        assert!(stored.is_empty(), "{} deltas stored", stored.len());
    }
    panic!("no upload of ten was taken in before its timeout");
}

/// Reads an SSE response until it ends: the text it sent, or None if it
/// was still open after `limit`.
async fn read_to_end(mut r: reqwest::Response, limit: std::time::Duration) -> Option<String> {
    let mut text = String::new();
    let read = async {
        while let Some(chunk) = r.chunk().await.unwrap() {
            text.push_str(&String::from_utf8_lossy(&chunk));
        }
    };
    tokio::time::timeout(limit, read).await.ok()?;
    Some(text)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_anonymous_token_minting_and_revoked_feeds_end() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.db");
    // Auth off: nobody is an admin, so the token routes are refused; a token
    // minted now would be let in once auth is turned on.
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let http = reqwest::Client::new();
    let r = http
        .post(format!("{}/v1/tokens", server.http_url))
        .json(&token_request(Role::Admin, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    let body: serde_json::Value = r.json().await.unwrap();
    assert!(
        body["error"]["message"].as_str().unwrap().contains("--db"),
        "{body}"
    );
    let r = http
        .get(format!("{}/v1/tokens", server.http_url))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::FORBIDDEN);
    server.stop().await;

    // On the host, straight in the database: the first admin token.
    let store = cograph_tests::open_store(&db).await;
    assert!(store.list_tokens().await.unwrap().is_empty());
    let admin = cograph_server::auth::create_token(&store, token_request(Role::Admin, None))
        .await
        .unwrap()
        .token;
    store.close().await;
    let config = ServiceConfig {
        auth: true,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&db, config).await;
    let url = server.http_url.clone();
    let admin_client = Client::with_token(url.clone(), Some(&admin)).unwrap();
    let operator = token_request(Role::Operator, None);
    let mut made = Vec::new();
    for _ in 0..3 {
        made.push(admin_client.create_token(&operator).await.unwrap());
    }
    let [web, grpc_op, outside] = <[_; 3]>::try_from(made).unwrap();
    let limit = std::time::Duration::from_secs(5);

    // Revoked through the service: the SSE feed and the gRPC stream end.
    let mut sse = http
        .get(format!("{url}/v1/events?access_token={}", web.token))
        .send()
        .await
        .unwrap();
    assert_eq!(sse.status(), StatusCode::OK);
    let first = sse.chunk().await.unwrap().unwrap();
    assert!(String::from_utf8_lossy(&first).contains("event: change"));
    let mut grpc = GrpcClient::connect_with_token(server.grpc_url.clone(), Some(&grpc_op.token))
        .await
        .unwrap();
    let mut watch = grpc.watch().await.unwrap();
    assert!(watch.message().await.unwrap().unwrap().snapshot);
    admin_client.revoke_token(&web.info.id).await.unwrap();
    admin_client.revoke_token(&grpc_op.info.id).await.unwrap();
    let rest = read_to_end(sse, limit)
        .await
        .expect("the SSE feed ends within 5 s of the revocation");
    assert!(rest.contains("event: revoked"), "{rest}");
    let ended = tokio::time::timeout(limit, watch.message())
        .await
        .expect("WatchMap ends within 5 s of the revocation");
    assert_eq!(ended.unwrap_err().code(), tonic::Code::Unauthenticated);

    // Revoked in the database from outside (the service is not told): the
    // feed still ends within 5 s.
    let sse = http
        .get(format!("{url}/v1/events"))
        .bearer_auth(&outside.token)
        .send()
        .await
        .unwrap();
    assert_eq!(sse.status(), StatusCode::OK);
    let store = cograph_tests::open_store(&db).await;
    assert!(store.revoke_token(&outside.info.id).await.unwrap());
    store.close().await;
    assert!(read_to_end(sse, limit).await.is_some(), "still streaming");
    // A live token's feed goes on.
    let sse = http
        .get(format!("{url}/v1/events"))
        .bearer_auth(&admin)
        .send()
        .await
        .unwrap();
    assert!(
        read_to_end(sse, std::time::Duration::from_secs(3))
            .await
            .is_none()
    );
    server.stop().await;
}

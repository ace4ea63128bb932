//! Every rejection case answers with its status and a JSON error naming the
//! field, and leaves the stored state unchanged.

use cograph_core::graph::{GraphDelta, RobotName};
use cograph_core::shipped;
use cograph_core::wire::{JsonDelta, encode_delta};
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, scene, table};
use prost::Message;
use serde_json::{Value, json};

fn body(v: &Value) -> Vec<u8> {
    serde_json::to_vec(v).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_bad_delta_is_refused_whole_and_changes_nothing() {
    let t = table();
    let s = scene(&t, 21);
    let dir = tempfile::tempdir().unwrap();
    let config = ServiceConfig {
        body_limit: 200_000,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&dir.path().join("c.db"), config).await;
    let c = &server.client;
    let a = &s.robots[0];
    let first = JsonDelta::from_delta(&a.delta);
    let ok = c.push_json("robot_a", &first).await.unwrap();
    assert_eq!(ok.version, 1);

    // A valid second delta to bend: one new node and an edge to it.
    let feature: Vec<f32> = t.embedding(5).to_vec();
    let good = json!({
        "seq": 2,
        "nodes": [{"id": 900, "position": [1.0, 2.0, 0.5], "size": [0.4, 0.4, 0.4],
                   "label": "lamp", "feature": feature}],
        "edges": [[900, 1]],
    });
    let with = |f: &dyn Fn(&mut Value)| {
        let mut v = good.clone();
        f(&mut v);
        v
    };
    let long_label = "x".repeat(129);
    let cases: Vec<(&str, Value, u16, &str)> = vec![
        ("seq gap", with(&|v| v["seq"] = json!(3)), 409, "seq"),
        (
            "unknown codec",
            with(&|v| {
                v["codec"] = json!("no-such-codec");
                v["nodes"][0].as_object_mut().unwrap().remove("feature");
                v["nodes"][0]["code"] = json!([0.1, 0.2, 0.3]);
            }),
            422,
            "codec",
        ),
        (
            "wrong dimension",
            with(&|v| v["nodes"][0]["feature"] = json!([1.0, 2.0])),
            422,
            "nodes[900].feature",
        ),
        (
            "edge to unknown node",
            with(&|v| v["edges"] = json!([[900, 7777]])),
            422,
            "edges",
        ),
        (
            "removal of unknown node",
            with(&|v| v["removed_nodes"] = json!([4242])),
            422,
            "removed_nodes",
        ),
        (
            "repeated node id",
            with(&|v| {
                let n = v["nodes"][0].clone();
                v["nodes"].as_array_mut().unwrap().push(n);
            }),
            422,
            "nodes",
        ),
        (
            "self loop",
            with(&|v| v["edges"] = json!([[900, 900]])),
            422,
            "edges",
        ),
        (
            "zero norm",
            with(&|v| v["nodes"][0]["feature"] = json!(vec![0.0f32; 384])),
            422,
            "nodes[900].feature",
        ),
        (
            "negative size",
            with(&|v| v["nodes"][0]["size"] = json!([0.4, -0.1, 0.4])),
            422,
            "nodes[900].size",
        ),
        (
            "long label",
            with(&|v| v["nodes"][0]["label"] = json!(long_label)),
            422,
            "nodes[900].label",
        ),
        (
            "too large",
            with(&|v| v["pad"] = json!("y".repeat(300_000))),
            413,
            "body",
        ),
        ("not JSON", json!("not a delta"), 400, "body"),
    ];
    let state = || async { (c.robots().await.unwrap(), c.map(true).await.unwrap()) };
    let before = state().await;
    for (name, v, status, field) in &cases {
        let e = c
            .push_bytes("robot_a", "application/json", body(v))
            .await
            .expect_err(name);
        assert_eq!(e.status(), Some(*status), "{name}: {e}");
        let b = e
            .body()
            .unwrap_or_else(|| panic!("{name}: no JSON error body"));
        assert_eq!(b.error.field.as_deref(), Some(*field), "{name}: {e}");
        assert_eq!(state().await, before, "{name} changed the state");
    }

    // NaN cannot be written in JSON; in protobuf it can (the heading).
    let mut nan = GraphDelta::new(RobotName::new("robot_a").unwrap(), 2);
    nan.heading = Some(0.5);
    let bytes = encode_delta(&nan, &shipped::vocabulary()).unwrap();
    let mut pb = cograph_proto::v1::GraphDelta::decode(&bytes[..]).unwrap();
    pb.heading = Some(f32::NAN);
    let e = c
        .push_protobuf("robot_a", pb.encode_to_vec())
        .await
        .unwrap_err();
    assert_eq!(
        (e.status(), e.body().unwrap().error.field.as_deref()),
        (Some(422), Some("heading"))
    );
    // JSON numbers out of f32's range are refused as malformed.
    let inf = r#"{"seq": 2, "heading": 1e999}"#.as_bytes().to_vec();
    let e = c
        .push_bytes("robot_a", "application/json", inf)
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(400));

    // A bad robot name, and a body whose robot disagrees with the URL.
    let e = c
        .push_bytes("bad.name", "application/json", body(&good))
        .await
        .unwrap_err();
    assert_eq!(
        (e.status(), e.body().unwrap().error.field.as_deref()),
        (Some(422), Some("robot"))
    );
    let e = c
        .push_bytes(
            "robot_b",
            "application/json",
            body(&with(&|v| v["robot"] = json!("robot_a"))),
        )
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(422));
    let e = c
        .push_bytes("robot_a", "text/plain", body(&good))
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(415));
    assert_eq!(state().await, before);

    // A retry of the last delta gets the same answer; other content under it is 409.
    let again = c.push_json("robot_a", &first).await.unwrap();
    assert_eq!(again, ok);
    let mut other = first.clone();
    other.nodes[0].position[0] += 1.0;
    let e = c.push_json("robot_a", &other).await.unwrap_err();
    assert_eq!(
        (e.status(), e.body().unwrap().error.field.as_deref()),
        (Some(409), Some("seq"))
    );
    assert_eq!(state().await, before);

    // And the good delta still goes in after all that.
    let r = c
        .push_bytes("robot_a", "application/json", body(&good))
        .await
        .unwrap();
    assert_eq!(r.version, 2);
    assert_eq!(r.global_nodes_created, 1);
    // Queries check their input too.
    let e = c
        .query(&cograph_core::wire::api::QueryRequest {
            embedding: vec![1.0; 3],
            text: None,
            k: 5,
            robot: None,
            near: None,
            at: None,
            exact: false,
        })
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(422));
    server.stop().await;
}

/// `/metrics` counts what happened: accepted deltas and bytes per robot,
/// refusals by reason, alignment decisions by kind, queries, latencies, and
/// the map's size.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_count_deltas_refusals_alignments_and_queries() {
    let t = table();
    let s = scene(&t, 13);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("m.db"), ServiceConfig::default()).await;
    let c = &server.client;
    for r in &s.robots {
        c.push_json(r.robot.as_str(), &JsonDelta::from_delta(&r.delta))
            .await
            .unwrap();
    }
    // A gap in seq: refused.
    let mut gap = s.robots[0].delta.clone();
    gap.seq = 5;
    let err = c
        .push_json("robot_a", &JsonDelta::from_delta(&gap))
        .await
        .unwrap_err();
    let reason = err.body().unwrap().error.code.clone();
    // The code the README documents for a gap (never the old `bad_seq`).
    assert_eq!((err.status(), reason.as_str()), (Some(409), "seq_gap"));
    c.query(&cograph_core::wire::api::QueryRequest {
        embedding: t.embedding(0).to_vec(),
        text: None,
        k: 3,
        robot: None,
        near: None,
        at: None,
        exact: false,
    })
    .await
    .unwrap();
    let text = c.metrics().await.unwrap();
    let has = |line: &str| text.lines().any(|l| l == line);
    assert!(
        has("cograph_deltas_accepted_total{robot=\"robot_a\"} 1"),
        "{text}"
    );
    assert!(
        has("cograph_deltas_accepted_total{robot=\"robot_b\"} 1"),
        "{text}"
    );
    assert!(
        has(&format!(
            "cograph_deltas_rejected_total{{reason=\"{reason}\"}} 1"
        )),
        "{text}"
    );
    assert!(
        has("cograph_alignment_decisions_total{kind=\"anchor\"} 1"),
        "{text}"
    );
    assert!(
        has("cograph_alignment_decisions_total{kind=\"recognized\"} 1"),
        "{text}"
    );
    assert!(
        has("cograph_queries_total{kind=\"embedding\",outcome=\"ok\"} 1"),
        "{text}"
    );
    assert!(has("cograph_ingest_seconds_count 2"), "{text}");
    // Both deltas stored, in one transaction or two.
    assert!(has("cograph_commit_deltas_sum 2.0"), "{text}");
    assert!(
        has("cograph_commit_deltas_count 1") || has("cograph_commit_deltas_count 2"),
        "{text}"
    );
    assert!(has("cograph_robots{state=\"aligned\"} 2"), "{text}");
    let nodes = c.map(false).await.unwrap().nodes.len();
    assert!(has(&format!("cograph_global_nodes {nodes}")), "{text}");
    let bytes_a = text
        .lines()
        .find(|l| l.starts_with("cograph_bytes_received_total{robot=\"robot_a\"}"))
        .and_then(|l| l.rsplit(' ').next())
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap();
    assert!(bytes_a > 1000);
    server.stop().await;
}

/// A route asked with a method it does not take answers 405 with the JSON
/// error body of every other error and an `Allow` header; the Spark-DSG map
/// comes with its own media type.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_method_is_a_json_405_and_spark_dsg_has_its_media_type() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("m.db"), ServiceConfig::default()).await;
    let base = server.client.base().to_owned();
    let http = reqwest::Client::new();
    let r = http.delete(format!("{base}/v1/map")).send().await.unwrap();
    assert_eq!(r.status(), 405);
    let allow = r
        .headers()
        .get("allow")
        .map(|v| v.to_str().unwrap().to_owned());
    assert!(
        allow.as_deref().is_some_and(|a| a.contains("GET")),
        "{allow:?}"
    );
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["error"]["code"], "method_not_allowed", "{v}");
    assert!(v["error"]["message"].as_str().unwrap().contains("DELETE"));
    let r = http
        .get(format!("{base}/v1/map?format=spark-dsg"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(
        r.headers()["content-type"],
        cograph_server::rest::SPARK_DSG_MEDIA_TYPE
    );
    let doc: Value = r.json().await.unwrap();
    assert!(doc.is_object());
    let r = http.get(format!("{base}/v1/map")).send().await.unwrap();
    assert_eq!(r.headers()["content-type"], "application/json");
    server.stop().await;
}

// The JSON error body a gRPC status carries in its details.
fn details(s: &tonic::Status) -> Value {
    serde_json::from_slice(s.details()).unwrap_or(Value::Null)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_refuses_undecodable_and_oversized_messages_as_rest_does() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServiceConfig {
        body_limit: 64 << 10,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&dir.path().join("g.db"), config).await;
    let http = reqwest::Client::new();
    let rest = |bytes: Vec<u8>| {
        http.post(format!("{}/v1/robots/robot_a/deltas", server.http_url))
            .header("content-type", "application/x-protobuf")
            .body(bytes)
            .send()
    };
    // Not protobuf at all: a field tag with wire type 7.
    let garbage = vec![0x0f, 0xff, 0xff, 0xff];
    let s = cograph_tests::grpc_raw_upload(&server.grpc_url, garbage.clone())
        .await
        .unwrap_err();
    assert_eq!(s.code(), tonic::Code::InvalidArgument, "{s:?}");
    let r = rest(garbage).await.unwrap();
    assert_eq!(r.status(), 400);
    let rest_body: Value = r.json().await.unwrap();
    assert_eq!(details(&s)["error"]["code"], "malformed");
    assert_eq!(details(&s)["error"]["code"], rest_body["error"]["code"]);
    assert_eq!(details(&s)["error"]["field"], rest_body["error"]["field"]);
    // Over the limit: 100 KiB of a string field.
    let mut big = vec![0x0a, 0x80, 0xa0, 0x06];
    big.resize(4 + 100 * 1024, b'a');
    let s = cograph_tests::grpc_raw_upload(&server.grpc_url, big.clone())
        .await
        .unwrap_err();
    assert_eq!(s.code(), tonic::Code::ResourceExhausted, "{s:?}");
    assert_eq!(details(&s)["error"]["code"], "too_large");
    let r = rest(big).await.unwrap();
    assert_eq!(r.status(), 413);
    // Nothing was stored by either.
    assert!(server.client.robots().await.unwrap().robots.is_empty());
    server.stop().await;
}

/// The service refuses a delta exactly as the core accept path does (the
/// fuzz targets and property tests call that path): for corrupted copies of
/// a good delta, JSON and protobuf, whenever `accept_delta` refuses, the
/// service's answer is that error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_refuses_what_the_accept_path_refuses_and_says_the_same() {
    use cograph_core::wire::{DeltaBody, accept_delta};
    use cograph_server::error::ServiceError;
    let t = table();
    let s = scene(&t, 40);
    let dir = tempfile::tempdir().unwrap();
    let service = cograph_server::open(&dir.path().join("p.db"), ServiceConfig::default())
        .await
        .unwrap();
    let good = cograph_tests::coded_protobuf(&s.robots[0].delta);
    let json = body(&serde_json::to_value(JsonDelta::from_delta(&s.robots[0].delta)).unwrap());
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut refused = 0;
    for i in 0..300 {
        let mut bytes = if i % 2 == 0 {
            good.clone()
        } else {
            json.clone()
        };
        for _ in 0..1 + next() % 4 {
            let at = (next() as usize) % bytes.len();
            bytes[at] ^= 1 << (next() % 8);
        }
        let body = if i % 2 == 0 {
            DeltaBody::Protobuf(&bytes)
        } else {
            DeltaBody::Json(&bytes)
        };
        let Err(expected) = accept_delta(body, None, service.accept_rules()) else {
            continue;
        };
        refused += 1;
        let expected = ServiceError::from(expected);
        let got = service.upload(None, body).await.unwrap_err();
        assert_eq!(got, expected, "copy {i}");
    }
    assert!(refused > 100, "{refused} of 300 corrupted copies refused");
    assert!(service.robots().await.robots.is_empty());
    service.close().await;
}

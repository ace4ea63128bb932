//! The OpenAPI document at `/openapi.json` describes the routes that are
//! served, and `/docs` serves its Swagger UI from the binary. (That every
//! route is registered through the document is checked where the routes
//! are, in `server/src/rest.rs`.)

use cograph_server::ServiceConfig;
use cograph_tests::TestServer;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_documented_route_is_served_and_the_docs_page_loads() {
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("o.db"), ServiceConfig::default()).await;
    // A route that hangs fails the test instead of stalling the suite.
    let http = reqwest::Client::builder()
        .timeout(std::time::Duration::from_secs(30))
        .build()
        .unwrap();
    let base = &server.http_url;
    let doc: serde_json::Value = http
        .get(format!("{base}/openapi.json"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3."));
    let paths = doc["paths"].as_object().unwrap();
    for expected in [
        "/v1/robots/{robot}/deltas",
        "/v1/map",
        "/v1/query",
        "/v1/events",
        "/metrics",
        "/",
    ] {
        assert!(paths.contains_key(expected), "{expected} missing");
    }
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    for s in [
        "JsonDelta",
        "UploadReceipt",
        "QueryRequest",
        "MapView",
        "ErrorBody",
    ] {
        assert!(schemas.contains_key(s), "schema {s} missing");
    }
    // Each documented route answers something other than "no such route".
    for (path, methods) in paths {
        let url = format!(
            "{base}{}",
            path.replace("{robot}", "robot_a")
                .replace("{file}", "map.js")
                .replace("{map}", "default")
        );
        for method in methods.as_object().unwrap().keys() {
            let request = match method.as_str() {
                // A stream (of the default map or a named one); the browser test reads it.
                "get" if path.ends_with("/events") => continue,
                "get" => http.get(&url),
                "post" => http.post(&url).json(&serde_json::json!({})),
                "put" => http.put(&url).json(&serde_json::json!({})),
                "delete" => http.delete(&url),
                other => panic!("{other} {path}: not a method the API uses"),
            };
            let r = request.send().await.unwrap();
            let body = r.text().await.unwrap();
            assert!(
                !body.contains("route not found"),
                "{method} {path} is documented but not served"
            );
        }
    }
    let docs = http.get(format!("{base}/docs/")).send().await.unwrap();
    assert!(docs.status().is_success());
    let html = docs.text().await.unwrap();
    assert!(html.contains("swagger-ui-bundle.js"));
    let bundle = http
        .get(format!("{base}/docs/swagger-ui-bundle.js"))
        .send()
        .await
        .unwrap();
    assert!(bundle.status().is_success(), "Swagger UI is built in");
    server.stop().await;
}

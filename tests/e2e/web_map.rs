//! The web map in a real headless browser (Debian's chromium, driven by
//! playwright-core from `tests/web/`): the page goes live, a node appears
//! after a delta is uploaded, a text search highlights it, and a screenshot
//! is written to `target/screenshots/web-map.png`. `scripts/test` installs
//! the browser and the driver.

use std::collections::BTreeSet;

use cograph_core::wire::JsonDelta;
use cograph_tests::{TestServer, repo_root, run_external, scene, table, text_model_config};
use tokio::process::Command;

const SETUP: &str = "scripts/test installs chromium and tests/web's node modules";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_page_shows_a_new_robot_live_and_highlights_a_search_hit() {
    let root = repo_root();
    assert!(
        root.join("tests/web/node_modules/playwright-core").is_dir(),
        "playwright-core is not installed; {SETUP}"
    );
    let t = table();
    let s = scene(&t, 5);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("w.db"), text_model_config().await).await;
    let [a, b] = [&s.robots[0], &s.robots[1]];
    server
        .client
        .push_json(a.robot.as_str(), &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    // Words for an object only robot_b saw: its hit must be a node the
    // page got from the change feed after the page loaded.
    let seen_by_a: BTreeSet<&str> = a.delta.nodes.iter().map(|n| n.label.as_str()).collect();
    let label = b
        .delta
        .nodes
        .iter()
        .map(|n| n.label.as_str())
        .find(|l| !seen_by_a.contains(l))
        .expect("robot_b sees an object robot_a does not");
    let delta = dir.path().join("robot_b.json");
    std::fs::write(
        &delta,
        serde_json::to_vec(&JsonDelta::from_delta(&b.delta)).unwrap(),
    )
    .unwrap();
    let screenshot = root.join("target/screenshots/web-map.png");
    let _ = std::fs::remove_file(&screenshot);

    let mut node = Command::new("node");
    node.arg(root.join("tests/web/map.test.mjs"))
        .current_dir(root.join("tests/web"))
        .env("COGRAPH_URL", &server.http_url)
        .env("COGRAPH_DELTA", &delta)
        .env("COGRAPH_ROBOT", b.robot.as_str())
        .env("COGRAPH_SEARCH", label)
        .env("COGRAPH_SCREENSHOT", &screenshot);
    let report = run_external(node, SETUP).await;
    let report: serde_json::Value =
        serde_json::from_str(report.trim()).expect("the driver's report");
    assert!(report["nodes_of_robot"].as_u64().unwrap() > 0);
    assert!(
        report["hits"]
            .as_array()
            .unwrap()
            .iter()
            .any(|h| h["label"] == label),
        "{report}"
    );
    let png = std::fs::read(&screenshot).expect("screenshot written");
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
    server.stop().await;
}

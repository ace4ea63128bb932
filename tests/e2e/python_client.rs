//! The Python client (`clients/python`, installed by `pip install
//! ./clients/python[test]`, which `scripts/test` runs) against this real
//! server: its pytest suite must pass in full, none skipped.

use cograph_core::wire::JsonDelta;
use cograph_tests::{TestServer, repo_root, run_external, scene, table, text_model_config};
use tokio::process::Command;

const SETUP: &str = "scripts/test installs the client with `pip install ./clients/python[test]`";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_clients_tests_pass_against_the_server() {
    let t = table();
    let s = scene(&t, 8);
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(&dir.path().join("p.db"), text_model_config().await).await;
    let a = &s.robots[0];
    server
        .client
        .push_json(a.robot.as_str(), &JsonDelta::from_delta(&a.delta))
        .await
        .unwrap();
    let root = repo_root();
    let on_pg = cograph_tests::store::postgres().is_some();
    let mut pytest = Command::new("python3");
    pytest
        .args(["-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider"])
        .arg(root.join("clients/python/tests"))
        .current_dir(dir.path())
        .env("COGRAPH_URL", &server.http_url)
        .env("COGRAPH_TEST_LABEL", &a.delta.nodes[0].label)
        .env(
            "COGRAPH_TEST_STORE",
            if on_pg { "postgres" } else { "sqlite" },
        );
    let out = run_external(pytest, SETUP).await;
    let summary = out.lines().last().unwrap_or_default();
    // On PostgreSQL the backup test skips (a backup is a SQLite file's), and
    // nothing else does.
    let expected = if on_pg {
        "11 passed, 1 skipped"
    } else {
        "12 passed"
    };
    assert!(
        summary.contains(expected) && (on_pg || !summary.contains("skipped")),
        "{out}"
    );
    server.stop().await;
}

//! What the PostgreSQL store refuses, and how it says so: a SQLite file's
//! jobs (a backup, a size cap, history compaction) are refused with what
//! to use instead, never half done. These run when the suite runs on
//! PostgreSQL (`scripts/with-postgres`); the SQLite run has those jobs'
//! own tests (`backup.rs`, `full_disk.rs`, `retention.rs`).

use cograph_server::ServiceConfig;
use cograph_server::config::RetentionConfig;
use cograph_tests::store::{location, postgres};
use cograph_tests::{TestServer, coded_protobuf, scene, table};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_is_refused_with_what_backs_postgres_up() {
    if postgres().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let s = scene(&table(), 5);
    server
        .client
        .push_protobuf(
            s.robots[0].delta.robot.as_str(),
            coded_protobuf(&s.robots[0].delta),
        )
        .await
        .unwrap();
    let r = reqwest::get(format!("{}/v1/backup", server.http_url))
        .await
        .unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::NOT_IMPLEMENTED);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "not_implemented");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("pg_dump"),
        "{body}"
    );
    // Nothing else changed: the delta is there.
    assert_eq!(server.client.robots().await.unwrap().robots.len(), 1);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_size_cap_and_history_retention_are_refused_at_start() {
    if postgres().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = location(&dir.path().join("cograph.db")).await;
    let capped = ServiceConfig {
        max_db_mb: 64,
        ..ServiceConfig::default()
    };
    let e = cograph_server::open(db.clone(), capped)
        .await
        .err()
        .unwrap();
    assert!(e.to_string().contains("max_db_mb"), "{e}");
    let kept = ServiceConfig {
        retention: RetentionConfig {
            keep_secs: 60,
            ..RetentionConfig::default()
        },
        ..ServiceConfig::default()
    };
    let e = cograph_server::open(db.clone(), kept).await.err().unwrap();
    assert!(e.to_string().contains("retention"), "{e}");
    // Without them it opens.
    let service = cograph_server::open(db, ServiceConfig::default())
        .await
        .unwrap();
    assert!(service.robots().await.robots.is_empty());
}

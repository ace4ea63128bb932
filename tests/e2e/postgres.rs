//! What the PostgreSQL store refuses, and how it says so: a SQLite file's
//! jobs (a backup, a size cap, history compaction) are refused with what
//! to use instead, never half done. These run when the suite runs on
//! PostgreSQL (`scripts/with-postgres`); the SQLite run has those jobs'
//! own tests (`backup.rs`, `full_disk.rs`, `retention.rs`).

use cograph_server::ServiceConfig;
use cograph_server::config::RetentionConfig;
use cograph_tests::store::{location, postgres};
use cograph_tests::{TestDb, TestServer, coded_protobuf, scene, table};
use futures_util::StreamExt;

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

// Waits until `cond` holds (checked every 50 ms), for at most 15 s.
async fn until<F, Fut>(what: &str, mut cond: F)
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let started = std::time::Instant::now();
    while !cond().await {
        assert!(started.elapsed().as_secs() < 15, "waited 15 s for {what}");
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

// The code of a refused upload.
// Sends `delta` to `server` once (the clients send a 503 again, for as
// long as Retry-After says): the code it was refused with.
async fn refused_once(server: &TestServer, delta: &cograph_core::graph::GraphDelta) -> String {
    let r = reqwest::Client::new()
        .post(format!(
            "{}/v1/robots/{}/deltas",
            server.http_url, delta.robot
        ))
        .header("content-type", "application/x-protobuf")
        .body(coded_protobuf(delta))
        .send()
        .await
        .unwrap();
    assert!(!r.status().is_success(), "{delta:?} was taken");
    let body: cograph_core::wire::api::ErrorBody = r.json().await.unwrap();
    body.error.code
}

fn refusal(e: cograph_client::ClientError) -> String {
    match e {
        cograph_client::ClientError::Api { body, .. } => body.error.code,
        other => panic!("not an API error: {other}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_writer_at_a_time_a_standby_follows_and_takes_over_and_a_fenced_writer_stores_nothing()
{
    if postgres().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let config = |lease_ms| ServiceConfig {
        lease_ms,
        ..ServiceConfig::default()
    };
    let s = scene(&table(), 7);
    let (ra, rb) = (&s.robots[0], &s.robots[1]);
    // The first renews (and notices a takeover) every 8 s, the second tries
    // the lease every 200 ms.
    let a = TestServer::start(&db, config(24_000)).await;
    let b = TestServer::start(&db, config(600)).await;
    // The standby's change feed: the map as it stands, then its changes.
    let mut feed = b.client.events().await.unwrap();
    let first = feed.next().await.unwrap().unwrap();
    assert!(first.snapshot && first.upserted.is_empty());
    // The first holds the lease; the second refuses deltas, naming why.
    a.client
        .push_protobuf(ra.delta.robot.as_str(), coded_protobuf(&ra.delta))
        .await
        .unwrap();
    let e = b
        .client
        .push_protobuf(rb.delta.robot.as_str(), coded_protobuf(&rb.delta))
        .await
        .unwrap_err();
    assert_eq!(refusal(e), "not_writer");
    // The standby follows the writer through the database.
    let map = a.client.map(true).await.unwrap();
    until("the standby to follow", || async {
        b.client.map(true).await.unwrap() == map
    })
    .await;
    // And its watchers got the change as the writer's did.
    let change = tokio::time::timeout(std::time::Duration::from_secs(10), feed.next())
        .await
        .expect("the standby announced the change")
        .unwrap()
        .unwrap();
    assert!(!change.snapshot);
    let ids: Vec<_> = map.nodes.iter().map(|n| n.id).collect();
    assert_eq!(
        change.upserted.iter().map(|n| n.id).collect::<Vec<_>>(),
        ids
    );
    drop(feed);

    // The writer loses its lease (as when it is paused past the lease and
    // another instance takes it: the generation moves on, and the lease is
    // free again): the standby takes over, and the old writer stores
    // nothing more.
    let rows = TestDb::open(&db).await;
    rows.exec(
        "UPDATE writer_lease SET generation = generation + 1, \
         expires_at = now() - interval '1 second'",
    )
    .await;
    until("the standby to take over", || async {
        b.client
            .push_protobuf(rb.delta.robot.as_str(), coded_protobuf(&rb.delta))
            .await
            .is_ok()
    })
    .await;
    // Until it notices (it renews every 8 s), the old writer's map is not
    // the writer's: a delta out of sequence there is not refused for good
    // (409) but sent to the writer (503 `not_writer`).
    let mut gap = ra.delta.clone();
    gap.seq = 3;
    gap.nodes.truncate(1);
    assert_eq!(refused_once(&a, &gap).await, "not_writer");
    let mut later = ra.delta.clone();
    later.seq = 2;
    later.nodes.truncate(1);
    assert_eq!(refused_once(&a, &later).await, "not_writer");
    assert_eq!(
        rows.number(format!(
            "SELECT count(*) FROM deltas WHERE robot = '{}'",
            later.robot
        ))
        .await,
        1,
        "the fenced writer stored a delta"
    );
    // The old writer, a standby now, follows the new one.
    let map = b.client.map(true).await.unwrap();
    assert!(!map.nodes.is_empty());
    until("the old writer to follow", || async {
        a.client.map(true).await.unwrap() == map
    })
    .await;

    // A clean stop gives the lease up: the other takes deltas again.
    b.stop().await;
    until("the lease to come back", || async {
        a.client
            .push_protobuf(later.robot.as_str(), coded_protobuf(&later))
            .await
            .is_ok()
    })
    .await;
    assert_eq!(
        rows.number("SELECT count(*) FROM deltas").await,
        3,
        "each delta stored once"
    );
    rows.close().await;
    a.stop().await;
}

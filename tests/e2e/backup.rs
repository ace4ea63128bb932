//! Backups while serving: a copy taken while 16 robots upload at 10 Hz
//! fails none of their uploads, and restores (checked) as a database whose
//! map is the live map as of the copy's newest delta. A restore refuses a
//! copy that is damaged, one whose saved map its deltas do not replay to,
//! a live database, and a target that exists, and leaves nothing behind.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use cograph_core::graph::GraphDelta;
use cograph_core::simulation::{SimConfig, Simulation};
use cograph_server::ServiceConfig;
use cograph_server::service::backup::{RestoreError, restore};
use cograph_tests::{TestServer, coded_protobuf, exec, sqlite, table};

// Rows that say what the database holds up to ingest order `last`: each
// delta (robot, seq, content) and each alignment decision.
async fn history_rows(db: &std::path::Path, last: u64) -> Vec<(String, i64, Vec<u8>)> {
    let pool = sqlite(db).await;
    let mut rows: Vec<(String, i64, Vec<u8>)> = sqlx::query_as(
        "SELECT robot, seq, content_hash FROM deltas WHERE ingest_order <= ? ORDER BY ingest_order",
    )
    .bind(last as i64)
    .fetch_all(&pool)
    .await
    .unwrap();
    let decisions: Vec<(String, i64, f64)> = sqlx::query_as(
        "SELECT robot, robot_version, yaw FROM alignments WHERE ingest_order <= ? \
         ORDER BY ingest_order, robot",
    )
    .bind(last as i64)
    .fetch_all(&pool)
    .await
    .unwrap();
    rows.extend(
        decisions
            .into_iter()
            .map(|(r, v, yaw)| (r, v, yaw.to_le_bytes().to_vec())),
    );
    pool.close().await;
    rows
}

// A robot's deltas cut into one delta per node (seq 1, 2, ...), each with
// the edges whose ends are both sent by then: a stream of a few seconds at 10 Hz.
fn node_by_node(deltas: &[GraphDelta]) -> Vec<GraphDelta> {
    let mut out: Vec<GraphDelta> = Vec::new();
    let mut sent = std::collections::BTreeSet::new();
    let mut edges: Vec<_> = deltas.iter().flat_map(|d| d.added_edges.clone()).collect();
    for d in deltas {
        for n in &d.nodes {
            sent.insert(n.id);
            let (ready, later) = edges
                .into_iter()
                .partition(|e: &cograph_core::graph::Edge| {
                    sent.contains(&e.low()) && sent.contains(&e.high())
                });
            edges = later;
            out.push(GraphDelta {
                seq: out.len() as u64 + 1,
                nodes: vec![n.clone()],
                removed_nodes: Vec::new(),
                added_edges: ready,
                removed_edges: Vec::new(),
                explored: Vec::new(),
                ..d.clone()
            });
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_under_load_fails_no_upload_and_restores_the_map_as_of_its_newest_delta() {
    if cograph_tests::sqlite_only(
        "a backup copies a SQLite file (PostgreSQL's is pg_dump's; its 501 is checked in access_postgres)",
    ) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("live.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let sim = Simulation::generate(
        &table(),
        &SimConfig {
            seed: 7,
            robots: 16,
            ..SimConfig::default()
        },
    );
    // 16 robots at 10 Hz, each its own deltas in order, until told to stop.
    let stop = Arc::new(AtomicBool::new(false));
    let mut robots = Vec::new();
    for r in &sim.robots {
        let (client, stop) = (server.client.clone(), stop.clone());
        let name = r.robot.to_string();
        let bodies: Vec<Vec<u8>> = node_by_node(&r.deltas).iter().map(coded_protobuf).collect();
        robots.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            let mut sent = 0;
            for body in bodies {
                if stop.load(Ordering::SeqCst) {
                    break;
                }
                tick.tick().await;
                client.push_protobuf(&name, body).await?;
                sent += 1;
            }
            Ok::<usize, cograph_client::ClientError>(sent)
        }));
    }
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let copy = dir.path().join("backup.db");
    let mut file = tokio::fs::File::create(&copy).await.unwrap();
    let info = server.client.backup(&mut file).await.expect("backup taken");
    drop(file);
    tokio::time::sleep(Duration::from_millis(1000)).await;
    stop.store(true, Ordering::SeqCst);
    let mut sent = 0;
    for r in robots {
        sent += r.await.unwrap().expect("no upload failed");
    }
    let metrics = server.client.metrics().await.unwrap();
    assert!(
        !metrics
            .lines()
            .any(|l| l.starts_with("cograph_deltas_rejected_total{")),
        "a delta was refused (even for a while):\n{metrics}"
    );
    let last = info.last_order.expect("the copy holds deltas");
    let total = server.client.robots().await.unwrap();
    let stored: u64 = total.robots.iter().map(|r| r.version).sum();
    assert_eq!(stored, sent as u64);
    assert!(
        info.deltas >= 16 && info.deltas < stored,
        "taken mid-stream: {} of {stored} deltas",
        info.deltas
    );
    assert_eq!(info.bytes, std::fs::metadata(&copy).unwrap().len());

    // The live map as of the copy's newest delta: the look back at its time,
    // when no later delta was received in the same millisecond.
    let at = info.last_received_at.clone().unwrap();
    let pool = sqlite(&db).await;
    let next: Option<(String,)> =
        sqlx::query_as("SELECT received_at FROM deltas WHERE ingest_order = ?")
            .bind(last as i64 + 1)
            .fetch_optional(&pool)
            .await
            .unwrap();
    pool.close().await;
    let live_then = match next {
        Some((t,)) if t == at => {
            eprintln!("the next delta was received in the same millisecond: history compared only");
            None
        }
        _ => Some(server.client.map_at(&at, false).await.unwrap()),
    };
    server.stop().await;

    let restored = dir.path().join("restored.db");
    let report = restore(&copy, &restored, &ServiceConfig::default())
        .await
        .expect("the copy checks and restores");
    assert_eq!(report.facts.deltas, info.deltas);
    // Its history is the live one's up to its newest delta, decisions too.
    assert_eq!(
        history_rows(&restored, last).await,
        history_rows(&db, last).await
    );
    let again = TestServer::start(&restored, ServiceConfig::default()).await;
    let map = again.client.map(false).await.unwrap();
    assert_eq!(map.nodes.len(), report.nodes);
    if let Some(want) = live_then {
        assert_eq!(map, want, "the restored map is the live one as of {at}");
    }
    again.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restore_refuses_damaged_copies_live_databases_and_existing_targets() {
    if cograph_tests::sqlite_only("a restore checks a SQLite file") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("live.db");
    let sim = cograph_tests::twin_room_team();
    let config = ServiceConfig {
        snapshot_every: 8,
        snapshot_min_ms: 0,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&db, config.clone()).await;
    for (r, d) in sim.arrivals(cograph_core::simulation::Order::Streaming) {
        server
            .client
            .push_protobuf(sim.robots[r].robot.as_str(), coded_protobuf(&d))
            .await
            .unwrap();
    }
    let copy = dir.path().join("backup.db");
    let mut file = tokio::fs::File::create(&copy).await.unwrap();
    server.client.backup(&mut file).await.unwrap();
    drop(file);
    // The live database, its WAL beside it.
    let target = dir.path().join("restored.db");
    let live = restore(&db, &target, &config).await.unwrap_err();
    assert!(matches!(live, RestoreError::Live(_)), "{live}");
    server.stop().await;

    // A target that exists is never overwritten.
    std::fs::write(&target, b"precious").unwrap();
    let exists = restore(&copy, &target, &config).await.unwrap_err();
    assert!(matches!(exists, RestoreError::Exists(_)), "{exists}");
    assert_eq!(std::fs::read(&target).unwrap(), b"precious");
    std::fs::remove_file(&target).unwrap();

    // Cut short: not a database any more.
    let bytes = std::fs::read(&copy).unwrap();
    let cut = dir.path().join("cut.db");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let damaged = restore(&cut, &target, &config).await.unwrap_err();
    assert!(
        matches!(
            damaged,
            RestoreError::Damaged { .. } | RestoreError::Store(_)
        ),
        "{damaged}"
    );

    // A stored node moved after the map was saved: the saved map is not
    // what the deltas replay to.
    let moved = dir.path().join("moved.db");
    std::fs::copy(&copy, &moved).unwrap();
    let pool = sqlite(&moved).await;
    exec(
        &pool,
        "UPDATE node_versions SET x = x + 5.0 WHERE rowid = (SELECT min(rowid) FROM node_versions)"
            .into(),
    )
    .await;
    pool.close().await;
    let mismatch = restore(&moved, &target, &config).await.unwrap_err();
    assert!(
        matches!(mismatch, RestoreError::Mismatch { .. }),
        "{mismatch}"
    );

    // Nothing of the refused restores is left; the good copy restores.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("restored"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    restore(&copy, &target, &config).await.expect("restores");
}

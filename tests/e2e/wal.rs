//! The WAL is checkpointed beside the commits, not by them: under steady
//! writes it still stays small (a passive checkpoint alone never reaches
//! the WAL's end, so it would only grow), and a clean stop empties it.

use cograph_core::simulation::{SimConfig, Simulation};
use cograph_core::wire::JsonDelta;
use cograph_tests::{TestServer, snapshots_off, table};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_wal_stays_small_under_steady_writes() {
    if cograph_tests::sqlite_only("the WAL checked is SQLite's") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, snapshots_off()).await;
    let sim = Simulation::generate(&table(), &SimConfig::default());
    let mut delta = sim.final_delta(0);
    let robot = delta.robot.to_string();
    let wal = dir.path().join("cograph.db-wal");
    let (mut written, mut largest) = (0u64, 0u64);
    for seq in 1..=900u64 {
        // Every node moved, so each delta writes all its raw rows again.
        delta.seq = seq;
        for n in &mut delta.nodes {
            n.position[2] += 0.01;
        }
        // The feature blobs alone that go through the WAL.
        written += (delta.nodes.len() * 384 * 4) as u64;
        server
            .client
            .push_json(&robot, &JsonDelta::from_delta(&delta))
            .await
            .unwrap();
        largest = largest.max(std::fs::metadata(&wal).map_or(0, |m| m.len()));
    }
    server.stop().await;
    // A clean stop leaves nothing in the WAL for the next start to recover.
    let left = std::fs::metadata(&wal).map_or(0, |m| m.len());
    assert_eq!(left, 0, "the WAL held {left} bytes after the stop");
    assert!(written > 32 << 20, "{written} bytes of features written");
    assert!(largest < 16 << 20, "the WAL reached {largest} bytes");
}

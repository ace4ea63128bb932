//! A full disk. For real: the database on a tmpfs of a few MiB that the
//! test mounts (it needs root or CAP_SYS_ADMIN; where it cannot mount one it
//! says so and checks nothing there), nearly filled by a file beside it.
//! And everywhere: a database at its size cap (`max_db_mb`, SQLite's
//! `max_page_count`), which fails a write the same way (SQLITE_FULL).
//! Deltas go in until a batch fails to store; that delta and the next are
//! refused with 503 `disk_full` and a Retry-After, `/healthz` and
//! `/metrics` say why, and the map holds every delta answered 2xx and no
//! other. Once the file is removed the service takes deltas again by
//! itself, the refused one first (under the cap: once restarted with a
//! larger one); a restart then finds the same map, and the same map as of
//! the full disk.

use std::path::{Path, PathBuf};
use std::time::Duration;

use cograph_core::graph::GraphDelta;
use cograph_core::shipped;
use cograph_core::simulation::{SimConfig, Simulation};
use cograph_core::wire::api::MapView;
use cograph_core::wire::encode_delta;
use cograph_server::ServiceConfig;
use cograph_tests::{TestServer, now_rfc3339, table};

/// The tmpfs's size.
const DISK_MIB: usize = 24;
/// What the file beside the database leaves free.
const LEFT_MIB: usize = 3;
/// The size cap of the test without a tmpfs.
const CAP_MIB: u64 = 4;

// A tmpfs mounted at a folder, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, mib: usize) -> Option<Self> {
        std::fs::create_dir_all(at).ok()?;
        let status = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mib}m"), "tmpfs"])
            .arg(at)
            .stderr(std::process::Stdio::null())
            .status()
            .ok()?;
        status.success().then(|| Self(at.to_owned()))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount")
            .arg("-l")
            .arg(&self.0)
            .status();
    }
}

// Robot 0's objects as raw deltas of their own: delta k holds every object
// four times again under new ids, 30 m further along x each time (so
// nothing fuses), with full features (the wire's 388 bytes a node, kept as
// they came): a few dozen fill a few MiB.
fn raw_deltas(count: usize) -> (String, Vec<Vec<u8>>) {
    let sim = Simulation::generate(&table(), &SimConfig::default());
    let robot = &sim.robots[0];
    let nodes: Vec<_> = robot.deltas.iter().flat_map(|d| d.nodes.clone()).collect();
    let bodies = (0..count)
        .map(|k| {
            let delta = GraphDelta {
                seq: k as u64 + 1,
                nodes: (0..4)
                    .flat_map(|copy| {
                        nodes.iter().enumerate().map(move |(i, n)| {
                            let mut n = n.clone();
                            let at = 4 * k + copy;
                            n.id = (at * 1000 + i) as u32;
                            n.position[0] += 30.0 * at as f32;
                            n
                        })
                    })
                    .collect(),
                removed_nodes: Vec::new(),
                added_edges: Vec::new(),
                removed_edges: Vec::new(),
                explored: Vec::new(),
                ..robot.deltas[0].clone()
            };
            encode_delta(&delta, &shipped::vocabulary()).expect("encodes")
        })
        .collect();
    (robot.robot.to_string(), bodies)
}

// POSTs `body` as `robot`'s delta: the status, its Retry-After and error code.
async fn post(url: &str, robot: &str, body: &[u8]) -> (u16, Option<String>, Option<String>) {
    let r = reqwest::Client::new()
        .post(format!("{url}/v1/robots/{robot}/deltas"))
        .header("content-type", "application/x-protobuf")
        .body(body.to_vec())
        .send()
        .await
        .expect("an answer");
    let status = r.status().as_u16();
    let retry = r
        .headers()
        .get("retry-after")
        .map(|v| v.to_str().unwrap_or_default().to_owned());
    let text = r.text().await.unwrap_or_default();
    let code = serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v["error"]["code"].as_str().map(str::to_owned));
    (status, retry, code)
}

// Posts `bodies` until one is refused for a full disk, and checks the
// refusal: the deltas answered 2xx, the map then, and a time just after.
async fn fill(server: &TestServer, robot: &str, bodies: &[Vec<u8>]) -> (usize, MapView, String) {
    let url = &server.http_url;
    let mut acked = 0;
    let refused = loop {
        assert!(acked < bodies.len(), "the disk never filled");
        let (status, retry, code) = post(url, robot, &bodies[acked]).await;
        match status {
            200 => acked += 1,
            503 => break (retry, code),
            other => panic!("delta {}: {other} {code:?}", acked + 1),
        }
    };
    assert!(acked > 0, "the disk was full before any delta");
    eprintln!("full_disk: full after {acked} deltas");
    assert_eq!(refused.1.as_deref(), Some("disk_full"));
    assert!(refused.0.is_some(), "no Retry-After");
    // The next is refused up front, and health and metrics say why.
    let (status, _, code) = post(url, robot, &bodies[acked]).await;
    assert_eq!((status, code.as_deref()), (503, Some("disk_full")));
    let health = reqwest::get(format!("{url}/healthz")).await.unwrap();
    assert_eq!(health.status().as_u16(), 503);
    assert!(health.text().await.unwrap().contains("disk"));
    let metrics = server.client.metrics().await.unwrap();
    assert!(metrics.contains("cograph_disk_full 1"), "{metrics}");

    // The map is every delta answered, no more: as the database has it
    // (the look back at this moment after a restart, in `recover`).
    let robots = server.client.robots().await.unwrap();
    assert_eq!(robots.robots[0].version, acked as u64);
    let when_full = server.client.map(false).await.unwrap();
    tokio::time::sleep(Duration::from_millis(5)).await;
    (acked, when_full, now_rfc3339())
}

// With space back: the refused delta and the next two go in; a restart
// (with `config`) finds the same map, and the same map at `full_at`.
async fn recover(
    server: TestServer,
    db: &Path,
    config: ServiceConfig,
    robot: &str,
    bodies: &[Vec<u8>],
    (acked, when_full, full_at): (usize, MapView, String),
) {
    let metrics = server.client.metrics().await.unwrap();
    assert!(metrics.contains("cograph_disk_full 0"), "{metrics}");
    for body in &bodies[acked..acked + 3] {
        let (status, _, code) = post(&server.http_url, robot, body).await;
        assert_eq!(status, 200, "{code:?}");
    }
    let live = server.client.map(true).await.unwrap();
    server.stop().await;

    // The database holds what the map held, then and now.
    let again = TestServer::start(db, config).await;
    assert_eq!(again.client.map(true).await.unwrap(), live);
    assert_eq!(
        again.client.map_at(&full_at, false).await.unwrap(),
        when_full
    );
    again.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_refuses_deltas_loses_none_and_recovers_when_space_returns() {
    if cograph_tests::sqlite_only("the disk filled is the SQLite file's") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let Some(disk) = Tmpfs::mount(&dir.path().join("disk"), DISK_MIB) else {
        eprintln!(
            "full_disk: cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN): \
             the full-disk test checked nothing (the size-cap test runs)"
        );
        return;
    };
    let filler = disk.0.join("filler");
    std::fs::write(&filler, vec![1u8; (DISK_MIB - LEFT_MIB) << 20]).unwrap();
    let db = disk.0.join("cograph.db");
    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let (robot, bodies) = raw_deltas(200);
    let full = fill(&server, &robot, &bodies).await;

    // Space returns: the service finds it by itself.
    std::fs::remove_file(&filler).unwrap();
    let mut healthy = false;
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        if server.client.healthy().await {
            healthy = true;
            break;
        }
    }
    assert!(healthy, "still refusing after 10 s with space back");
    recover(server, &db, ServiceConfig::default(), &robot, &bodies, full).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_at_its_size_cap_refuses_deltas_loses_none_and_takes_a_larger_cap() {
    if cograph_tests::sqlite_only("max_db_mb caps a SQLite file") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let capped = ServiceConfig {
        max_db_mb: CAP_MIB,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&db, capped.clone()).await;
    let (robot, bodies) = raw_deltas(200);
    let full = fill(&server, &robot, &bodies).await;
    // It stays refused: the probe finds room on the disk but not under
    // the cap, and says which.
    tokio::time::sleep(2 * cograph_server::service::PROBE_EVERY).await;
    let health = reqwest::get(format!("{}/healthz", server.http_url))
        .await
        .unwrap();
    assert_eq!(health.status().as_u16(), 503);
    assert!(health.text().await.unwrap().contains("max_db_mb"));
    server.stop().await;

    // Restarted with twice the cap, it takes the refused delta.
    let larger = ServiceConfig {
        max_db_mb: 2 * CAP_MIB,
        ..capped
    };
    let server = TestServer::start(&db, larger.clone()).await;
    assert!(server.client.healthy().await);
    recover(server, &db, larger, &robot, &bodies, full).await;
}

//! History retention: with a second kept whole and one version per robot
//! per second before that, compaction (every second, beside ingest) leaves
//! the map, the robots and their alignment histories as they were, keeps
//! each robot's kept versions exactly, refuses the others and any look
//! back before its base with 422 `compacted`, removes rows, and a restart
//! and a restore's check still hold; a compaction that stopped right after
//! writing its base is finished by the next.

use std::time::Duration;

use cograph_core::graph::GraphDelta;
use cograph_core::simulation::Order;
use cograph_server::ServiceConfig;
use cograph_server::config::RetentionConfig;
use cograph_server::store::Store;
use cograph_tests::{TestServer, coded_protobuf, sqlite, twin_room_team};

fn config() -> ServiceConfig {
    ServiceConfig {
        snapshot_every: 4,
        snapshot_min_ms: 0,
        retention: RetentionConfig {
            keep_secs: 1,
            period_secs: 1,
            every_secs: 1,
        },
        ..ServiceConfig::default()
    }
}

async fn count(db: &std::path::Path, table: &str) -> i64 {
    let pool = sqlite(db).await;
    let (n,): (i64,) = sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT count(*) FROM {table}")))
        .fetch_one(&pool)
        .await
        .unwrap();
    pool.close().await;
    n
}

// Each delta followed by its nodes seen again a centimetre off (so that
// their earlier versions end), seq numbered again per robot.
fn reobserved(arrivals: Vec<(usize, GraphDelta)>) -> Vec<(usize, GraphDelta)> {
    let mut seq = std::collections::BTreeMap::new();
    let mut out = Vec::new();
    for (r, d) in arrivals {
        let mut again = GraphDelta {
            nodes: d.nodes.clone(),
            removed_nodes: Vec::new(),
            added_edges: Vec::new(),
            removed_edges: Vec::new(),
            explored: Vec::new(),
            ..d.clone()
        };
        again.nodes.iter_mut().for_each(|n| n.position[0] += 0.01);
        for mut delta in [d, again] {
            let next = seq.entry(r).or_insert(0u64);
            *next += 1;
            delta.seq = *next;
            out.push((r, delta));
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn compaction_keeps_the_map_and_the_kept_versions_and_refuses_the_rest() {
    if cograph_tests::sqlite_only("history retention compacts a SQLite file") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, config()).await;
    let c = &server.client;
    let sim = twin_room_team();
    let mut first = None;
    // Each version as it is made (compaction may take it a second later).
    let mut versions = Vec::new();
    // Over about six seconds: several periods, compacted as they pass.
    for (r, d) in reobserved(sim.arrivals(Order::Streaming)) {
        let robot = sim.robots[r].robot.as_str();
        let receipt = c.push_protobuf(robot, coded_protobuf(&d)).await.unwrap();
        first.get_or_insert_with(cograph_tests::now_rfc3339);
        let graph = c.robot_graph(robot, None).await.unwrap();
        versions.push((robot.to_owned(), receipt.version, graph));
        tokio::time::sleep(Duration::from_millis(60)).await;
    }
    let first = first.unwrap();
    let map = c.map(true).await.unwrap();
    let robots = c.robots().await.unwrap();
    let mut alignments = Vec::new();
    for r in &robots.robots {
        alignments.push(c.alignments(&r.robot).await.unwrap());
    }
    let stored = count(&db, "deltas").await;
    let rows = count(&db, "node_versions").await;

    // Compacted up to the last saved map once it is a second old.
    let mut refused = None;
    for _ in 0..40 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        match c.map_at(&first, false).await {
            Err(e) if e.status() == Some(422) => {
                refused = Some(e);
                break;
            }
            Ok(_) => {}
            Err(e) => panic!("{e}"),
        }
    }
    let refused = refused.expect("no compaction within 10 s");
    assert_eq!(refused.code().as_deref(), Some("compacted"), "{refused}");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert!(count(&db, "deltas").await < stored, "no delta row removed");
    let left = count(&db, "node_versions").await;
    assert!(left < rows, "no node version row removed ({rows})");

    assert_eq!(c.map(true).await.unwrap(), map);
    assert_eq!(c.robots().await.unwrap(), robots);
    let now = cograph_tests::now_rfc3339();
    assert_eq!(
        c.map_at(&now, false).await.unwrap(),
        c.map(false).await.unwrap()
    );
    let (mut kept, mut gone) = (0, 0);
    for (robot, v, graph) in &versions {
        let latest = robots
            .robots
            .iter()
            .any(|r| &r.robot == robot && r.version == *v);
        match c.robot_graph(robot, Some(*v)).await {
            Ok(g) => {
                assert_eq!(&g, graph, "{robot} version {v}");
                kept += usize::from(!latest);
            }
            Err(e) => {
                assert!(!latest, "{robot}'s latest version refused: {e}");
                assert_eq!(e.code().as_deref(), Some("compacted"), "{e}");
                gone += 1;
            }
        }
    }
    assert!(
        kept > 0 && gone > 0,
        "{kept} older versions kept, {gone} refused"
    );
    for (r, h) in robots.robots.iter().zip(&alignments) {
        assert_eq!(&c.alignments(&r.robot).await.unwrap(), h);
    }
    let copy = dir.path().join("backup.db");
    let mut file = tokio::fs::File::create(&copy).await.unwrap();
    c.backup(&mut file).await.unwrap();
    drop(file);
    server.stop().await;

    // A restart starts from the base, and a backup checks and restores.
    let again = TestServer::start(&db, config()).await;
    assert_eq!(again.client.map(true).await.unwrap(), map);
    assert_eq!(again.client.robots().await.unwrap(), robots);
    again.stop().await;
    let restored = dir.path().join("restored.db");
    cograph_server::service::backup::restore(&copy, &restored, &config())
        .await
        .expect("a compacted copy checks and restores");
}

// The counts of the rows compaction deletes from.
async fn rows(db: &std::path::Path) -> Vec<(&'static str, i64)> {
    let mut out = Vec::new();
    for table in [
        "deltas",
        "node_versions",
        "edge_versions",
        "snapshots",
        "snapshot_parts",
        "map_changes",
        "map_views",
    ] {
        out.push((table, count(db, table).await));
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_compaction_that_stopped_after_writing_its_base_is_finished_by_the_next() {
    if cograph_tests::sqlite_only("history retention compacts a SQLite file") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    // A history with every version kept, saved maps along it.
    let keep_all = ServiceConfig {
        snapshot_every: 4,
        snapshot_min_ms: 0,
        ..ServiceConfig::default()
    };
    let server = TestServer::start(&db, keep_all).await;
    let sim = twin_room_team();
    for (r, d) in reobserved(sim.arrivals(Order::Streaming)) {
        let robot = sim.robots[r].robot.as_str();
        server
            .client
            .push_protobuf(robot, coded_protobuf(&d))
            .await
            .unwrap();
    }
    server.stop().await;
    tokio::time::sleep(Duration::from_millis(5)).await;
    let cutoff = cograph_tests::now_rfc3339();
    let (whole, stopped) = (dir.path().join("whole.db"), dir.path().join("stopped.db"));
    std::fs::copy(&db, &whole).unwrap();
    std::fs::copy(&db, &stopped).unwrap();
    let before = rows(&db).await;

    // One copy compacted in one go, up to the newest saved map.
    let store = Store::open(&whole).await.unwrap();
    let (basis,): (String,) =
        sqlx::query_as("SELECT basis FROM snapshots ORDER BY ingest_order DESC LIMIT 1")
            .fetch_one(&sqlite(&whole).await)
            .await
            .unwrap();
    let done = store.compact(&cutoff, &basis, 1).await.unwrap().unwrap();
    let base = store.history_base().await.unwrap().unwrap();
    assert_eq!(base.sweeping_from, None);
    store.close().await;
    let compacted = rows(&whole).await;
    assert!(
        compacted[0].1 < before[0].1 && compacted[1].1 < before[1].1,
        "nothing compacted: {compacted:?} of {before:?}"
    );

    // The other as a compaction leaves it that stopped right after writing
    // its base (the statement it runs first): no row deleted yet.
    let pool = sqlite(&stopped).await;
    sqlx::query(
        "INSERT INTO history_base (id, ingest_order, digest, received_by, sweeping_from)
         VALUES (1, ?, ?, ?, 0)",
    )
    .bind(base.order)
    .bind(&base.digest[..])
    .bind(&base.received_by)
    .execute(&pool)
    .await
    .unwrap();
    pool.close().await;
    assert_eq!(rows(&stopped).await, before);
    let store = Store::open(&stopped).await.unwrap();
    let resumed = store.compact(&cutoff, &basis, 1).await.unwrap();
    assert_eq!(resumed.map(|c| c.base), Some(done.base));
    assert_eq!(store.history_base().await.unwrap(), Some(base));
    assert_eq!(store.compact(&cutoff, &basis, 1).await.unwrap(), None);
    store.close().await;
    assert_eq!(rows(&stopped).await, compacted);
}

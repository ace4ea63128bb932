//! Saved maps (snapshots): a restart and a look at the past (`?at=`) load
//! the latest saved map before them and replay only the deltas after it,
//! and answer what a replay of every delta answers, global ids included; a
//! saved map that fails its checks is passed over.

use cograph_core::graph::RobotName;
use cograph_core::shipped;
use cograph_core::simulation::{Order, grid_robot};
use cograph_server::ServiceConfig;
use cograph_server::store::StoreError;
use cograph_tests::{TestDb, TestServer, coded_protobuf, push_timed, twin_room_team};

// Saves every `every` deltas however fast they come, `keep` kept, none for
// being idle (so the snapshots are where the tests expect them, however
// slow or fast the machine).
fn config(every: usize, keep: usize) -> ServiceConfig {
    ServiceConfig {
        snapshot_every: every,
        snapshot_keep: keep,
        snapshot_idle_ms: 0,
        snapshot_min_ms: 0,
        ..ServiceConfig::default()
    }
}

// The stored snapshots' orders, newest first, polled until `done` holds of
// them (at most 60 s).
async fn snapshots_until(db: &std::path::Path, done: impl Fn(&[i64]) -> bool) -> Vec<i64> {
    let pool = TestDb::open(db).await;
    let started = std::time::Instant::now();
    loop {
        let orders = pool
            .numbers("SELECT ingest_order FROM snapshots ORDER BY ingest_order DESC")
            .await;
        if done(&orders) || started.elapsed() > std::time::Duration::from_secs(60) {
            pool.close().await;
            return orders;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

// Streams the twin-room team into `server`; the time after each delta.
async fn stream_team(server: &TestServer) -> Vec<String> {
    let sim = twin_room_team();
    push_timed(server, &sim, &sim.arrivals(Order::Streaming)).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn restart_and_time_travel_from_saved_maps_equal_a_full_replay() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, config(4, 3)).await;
    let times = stream_team(&server).await;
    let c = &server.client;
    let live = (c.map(true).await.unwrap(), c.robots().await.unwrap());
    let names: Vec<String> = live.1.robots.iter().map(|r| r.robot.clone()).collect();
    let mut live_history = Vec::new();
    for r in &names {
        live_history.push(c.alignments(r).await.unwrap());
    }
    server.stop().await;

    // Saved every 4 deltas and at shutdown, the newest 3 kept.
    let store = cograph_tests::open_store(&db).await;
    let saved = store.snapshots(None).await.unwrap();
    store.close().await;
    let orders: Vec<i64> = saved.iter().map(|s| s.order).collect();
    let n = times.len() as i64;
    assert!(n >= 12, "{n} deltas");
    assert_eq!(orders, vec![n, n / 4 * 4, n / 4 * 4 - 4], "{n} deltas");

    // The reference: snapshots off, every delta replayed.
    let full = TestServer::start(&db, config(0, 3)).await;
    let fc = &full.client;
    let full_map = fc.map(true).await.unwrap();
    let mut full_at = Vec::new();
    for t in &times {
        full_at.push(fc.map_at(t, true).await.unwrap());
    }
    full.stop().await;
    assert_eq!(full_map, live.0);

    // From the saved maps: the newest at a restart, the one before each
    // time for `?at=` (a full replay before the oldest kept).
    let loaded = TestServer::start(&db, config(4, 3)).await;
    let lc = &loaded.client;
    assert_eq!(lc.map(true).await.unwrap(), live.0);
    // Saved at the last delta: the pending robots' failed searches too.
    assert_eq!(lc.robots().await.unwrap(), live.1);
    for (r, h) in names.iter().zip(&live_history) {
        assert_eq!(&lc.alignments(r).await.unwrap(), h, "{r}");
    }
    for (i, (t, want)) in times.iter().zip(&full_at).enumerate() {
        assert_eq!(
            &lc.map_at(t, true).await.unwrap(),
            want,
            "after delta {}",
            i + 1
        );
    }
    loaded.stop().await;

    // Killed instead of stopped: no map saved at the end; the one saved
    // with delta n/4*4 is loaded and the deltas after it replayed.
    let pool = TestDb::open(&db).await;
    for table in ["snapshot_pieces", "snapshot_parts", "snapshots"] {
        pool.exec(format!("DELETE FROM {table} WHERE ingest_order = {n}"))
            .await;
    }
    let restarted = TestServer::start(&db, config(4, 3)).await;
    assert_eq!(restarted.client.map(true).await.unwrap(), live.0);
    restarted.stop().await;

    // The robots' facts saved with a snapshot, or (for one saved before
    // they were) totalled over the deltas: the same list either way.
    for robots in ["robots", "NULL"] {
        pool.exec(format!("UPDATE snapshots SET robots = {robots}"))
            .await;
        let restarted = TestServer::start(&db, config(4, 3)).await;
        // Not the alignments: a replay cannot know the pending robots'
        // failed searches after the snapshot's delta.
        let facts = |l: &cograph_core::wire::api::RobotList| {
            l.robots
                .iter()
                .map(|r| {
                    (
                        r.robot.clone(),
                        r.version,
                        r.bytes_received,
                        r.codec.clone(),
                        r.tiers.clone(),
                    )
                })
                .collect::<Vec<_>>()
        };
        let got = restarted.client.robots().await.unwrap();
        assert_eq!(facts(&got), facts(&live.1), "robots from {robots}");
        restarted.stop().await;
    }
    pool.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_saved_map_that_fails_its_checks_is_passed_over() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, config(1, 100)).await;
    stream_team(&server).await;
    let live = server.client.map(true).await.unwrap();
    server.stop().await;

    let store = cograph_tests::open_store(&db).await;
    let saved = store.snapshots(None).await.unwrap();
    assert!(saved.len() >= 12, "{} saved", saved.len());
    let (newest, second, third) = (saved[0].order, saved[1].order, saved[2].order);
    let pool = TestDb::open(&db).await;
    // Damaged bytes: the checksum tells. A map saved over other deltas than
    // the ones stored: the digest tells. (The two dialects spell bytes
    // apart.)
    let (zero, zeros) = if pool.is_postgres() {
        ("'\\x00'::bytea", "decode(repeat('00', 32), 'hex')")
    } else {
        ("X'00'", "zeroblob(32)")
    };
    pool.exec(format!(
        "UPDATE snapshot_parts SET bytes = {zero} || substr(bytes, 2) \
         WHERE ingest_order = {newest} AND part = 0;
         UPDATE snapshots SET digest = {zeros} WHERE ingest_order = {second};
         UPDATE snapshots SET basis = 'another' WHERE ingest_order = {third};"
    ))
    .await;
    pool.close().await;
    let refused = |r: Result<(Vec<u8>, [u8; 32]), StoreError>, why: &str| match r {
        Err(StoreError::Corrupt(m)) => assert!(m.contains(why), "{m}"),
        other => panic!("read back: {:?}", other.map(|(b, _)| b.len())),
    };
    refused(store.read_snapshot(newest).await, "checksum");
    refused(store.read_snapshot(second).await, "deltas");
    assert!(store.read_snapshot(saved[3].order).await.is_ok());
    store.close().await;

    // The restart passes over all three, loads the fourth newest, and
    // replays the three deltas after it.
    let restarted = TestServer::start(&db, config(1, 100)).await;
    assert_eq!(restarted.client.map(true).await.unwrap(), live);
    restarted.stop().await;

    // Its shutdown saved the map again in place of the damaged newest one.
    let store = cograph_tests::open_store(&db).await;
    assert!(store.read_snapshot(newest).await.is_ok());
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_robot_unchanged_since_a_save_is_stored_once_and_loads_the_same() {
    // Robot by robot: while one streams, the robots before it send nothing,
    // so each save after the first stores their pieces by naming the parts
    // stored before (snapshots of them deleted meanwhile, parts kept).
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, config(2, 2)).await;
    let sim = twin_room_team();
    let mut arrivals = sim.arrivals(Order::Streaming);
    arrivals.sort_by_key(|(robot, _)| *robot);
    let times = push_timed(&server, &sim, &arrivals).await;
    let live = server.client.map(true).await.unwrap();
    server.stop().await;

    let pool = TestDb::open(&db).await;
    let named_again = pool
        .number(
            "SELECT COUNT(*) FROM snapshot_pieces WHERE robot IS NOT NULL \
             AND origin <> ingest_order",
        )
        .await;
    assert!(named_again > 0, "no robot's piece was named again");
    let from_gone = pool
        .number(
            "SELECT COUNT(*) FROM snapshot_pieces p WHERE NOT EXISTS \
             (SELECT 1 FROM snapshots s WHERE s.ingest_order = p.origin)",
        )
        .await;
    assert!(
        from_gone > 0,
        "no piece outlived the snapshot that stored it"
    );
    // Only the newest two are kept, and every part left is named.
    assert_eq!(pool.number("SELECT COUNT(*) FROM snapshots").await, 2);
    let unnamed = pool
        .number(
            "SELECT COUNT(*) FROM snapshot_parts p WHERE NOT EXISTS \
             (SELECT 1 FROM snapshot_pieces s WHERE s.origin = p.ingest_order \
              AND p.part BETWEEN s.first_part AND s.last_part)",
        )
        .await;
    assert_eq!(unnamed, 0, "parts no piece names");
    // Killed after its last save: the newest is loaded, not a fresh one.
    let n = times.len() as i64;
    pool.exec(format!(
        "DELETE FROM snapshot_pieces WHERE ingest_order = {n}; \
         DELETE FROM snapshots WHERE ingest_order = {n};"
    ))
    .await;
    pool.close().await;

    let full = TestServer::start(&db, config(0, 2)).await;
    let want = full
        .client
        .map_at(&times[times.len() - 3], true)
        .await
        .unwrap();
    full.stop().await;
    let loaded = TestServer::start(&db, config(2, 2)).await;
    assert_eq!(loaded.client.map(true).await.unwrap(), live);
    assert_eq!(
        loaded
            .client
            .map_at(&times[times.len() - 3], true)
            .await
            .unwrap(),
        want
    );
    loaded.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_chunk_of_the_global_map_unchanged_since_a_save_is_stored_once() {
    // A grid robot of two chunks of ids first, then the team robot by
    // robot: the grid's first chunk changes no more, so each save after
    // names the parts stored before for it, and the map loads the same.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, config(2, 2)).await;
    let grid = RobotName::new("grid").unwrap();
    for d in grid_robot(&shipped::table(), &grid, 5000, 500) {
        server
            .client
            .push_protobuf(grid.as_str(), coded_protobuf(&d))
            .await
            .expect("grid delta accepted");
    }
    let sim = twin_room_team();
    let mut arrivals = sim.arrivals(Order::Streaming);
    arrivals.sort_by_key(|(robot, _)| *robot);
    push_timed(&server, &sim, &arrivals).await;
    let live = server.client.map(true).await.unwrap();
    assert!(live.nodes.len() >= 5000, "{} nodes", live.nodes.len());
    server.stop().await;

    let pool = TestDb::open(&db).await;
    // Pieces 0 and 1 are the top and the global map's head; the chunks
    // follow, robots last.
    let named_again = pool
        .number(
            "SELECT COUNT(*) FROM snapshot_pieces WHERE robot IS NULL AND piece > 1 \
             AND origin <> ingest_order",
        )
        .await;
    assert!(named_again > 0, "no chunk's piece was named again");
    pool.close().await;

    // Loaded from the newest save, and replayed whole: the same map.
    let loaded = TestServer::start(&db, config(2, 2)).await;
    assert_eq!(loaded.client.map(true).await.unwrap(), live);
    loaded.stop().await;
    let full = TestServer::start(&db, config(0, 2)).await;
    assert_eq!(full.client.map(true).await.unwrap(), live);
    full.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn saves_wait_for_snapshot_min_ms_after_the_last() {
    // Every 2 deltas, but a minute apart: of the team's deltas, sent in
    // seconds, only the second is saved with (and the map at shutdown).
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let spaced = ServiceConfig {
        snapshot_min_ms: 60_000,
        ..config(2, 0)
    };
    let server = TestServer::start(&db, spaced).await;
    let n = stream_team(&server).await.len() as i64;
    assert!(n >= 6, "{n} deltas");
    // Stored with their deltas: all there once the last is answered.
    assert_eq!(snapshots_until(&db, |_| true).await, vec![2]);
    server.stop().await;
    assert_eq!(snapshots_until(&db, |_| true).await, vec![n, 2]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_writer_idle_after_deltas_saves_the_map_once() {
    // Far fewer deltas than `snapshot_every`: only being idle saves.
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(
        &db,
        ServiceConfig {
            snapshot_every: 1000,
            snapshot_keep: 4,
            snapshot_idle_ms: 100,
            ..ServiceConfig::default()
        },
    )
    .await;
    let sim = twin_room_team();
    let arrivals = sim.arrivals(Order::Streaming);
    let n = arrivals.len() as i64;
    push_timed(&server, &sim, &arrivals[..arrivals.len() - 1]).await;
    let first = snapshots_until(&db, |o| o.first() == Some(&(n - 1))).await;
    assert_eq!(first, vec![n - 1], "saved once idle, after the last delta");
    // Idle on: nothing new, so no save more.
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    assert_eq!(snapshots_until(&db, |_| true).await, vec![n - 1]);
    push_timed(&server, &sim, &arrivals[arrivals.len() - 1..]).await;
    let second = snapshots_until(&db, |o| o.first() == Some(&n)).await;
    assert_eq!(second, vec![n, n - 1]);
    let live = server.client.map(true).await.unwrap();
    server.stop().await;
    // The shutdown had nothing more to save, and a start loads the map.
    assert_eq!(snapshots_until(&db, |_| true).await, vec![n, n - 1]);
    let loaded = TestServer::start(&db, config(1000, 4)).await;
    assert_eq!(loaded.client.map(true).await.unwrap(), live);
    loaded.stop().await;
}

//! The timeline: `GET /v1/map?at=` without features is read from each
//! delta's stored change to the global map and the views stored now and
//! then, and answers exactly what a rebuild of the team map answers (with
//! features, which always rebuilds), global ids included; where the
//! timeline cannot tell (changes missing, a clock that went back) the
//! answer is rebuilt.

use cograph_core::simulation::Order;
use cograph_core::wire::api::MapView;
use cograph_server::ServiceConfig;
use cograph_tests::{TestDb, TestServer, now_rfc3339, push_timed, twin_room_team};

// What a rebuild answers (features asked for), features left out.
async fn rebuilt(server: &TestServer, at: &str) -> MapView {
    let mut map = server.client.map_at(at, true).await.unwrap();
    for n in &mut map.nodes {
        assert!(n.feature.take().is_some(), "a rebuilt node with a feature");
    }
    map
}

fn time(at: &str) -> std::time::SystemTime {
    humantime::parse_rfc3339_weak(at).unwrap()
}

async fn count(pool: &TestDb, table: &str) -> i64 {
    pool.number(format!("SELECT COUNT(*) FROM {table}")).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_look_back_from_the_timeline_equals_a_rebuild() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    let sim = twin_room_team();
    let arrivals = sim.arrivals(Order::Streaming);
    let n = arrivals.len();
    assert!(n >= 12, "{n} deltas");
    // Three runs of the server over one history: each start stores a view
    // with its first delta, so looks back fold views and changes alike.
    let mut times = vec![now_rfc3339()];
    tokio::time::sleep(std::time::Duration::from_millis(3)).await;
    for part in arrivals.chunks(n.div_ceil(3)) {
        let server = TestServer::start(&db, ServiceConfig::default()).await;
        times.extend(push_timed(&server, &sim, part).await);
        server.stop().await;
    }

    let server = TestServer::start(&db, ServiceConfig::default()).await;
    let c = &server.client;
    let mut answers = Vec::new();
    for (i, t) in times.iter().enumerate() {
        let want = rebuilt(&server, t).await;
        assert_eq!(c.map_at(t, false).await.unwrap(), want, "after delta {i}");
        answers.push(want);
    }
    let rebuilt_then = answers[n - 2].clone();
    assert!(c.map_at(&times[0], false).await.unwrap().nodes.is_empty());
    assert_eq!(
        c.map_at(times.last().unwrap(), false).await.unwrap(),
        c.map(false).await.unwrap()
    );
    server.stop().await;

    let pool = TestDb::open(&db).await;
    assert_eq!(count(&pool, "map_changes").await, n as i64);
    assert_eq!(count(&pool, "map_views").await, 3);
    // Every answer above came from the timeline.
    let store = cograph_tests::open_store(&db).await;
    for t in &times {
        assert!(store.timeline(time(t)).await.unwrap().is_some(), "at {t}");
    }

    // Changes missing (as for deltas stored before the timeline): the
    // timeline says it cannot tell there, and the answer is rebuilt.
    let second = pool
        .number("SELECT MIN(ingest_order) FROM map_views WHERE ingest_order > 1")
        .await;
    pool.exec(format!(
        "DELETE FROM map_changes WHERE ingest_order < {second}"
    ))
    .await;
    let early = &times[second as usize - 1];
    assert!(store.timeline(time(early)).await.unwrap().is_none());
    let late = times.last().unwrap();
    assert!(store.timeline(time(late)).await.unwrap().is_some());
    // The clock went back: the last delta was stamped before the one
    // before it. A look back in between takes the deltas stored before the
    // first one received later (not the last one out of its order), from
    // the timeline as in a rebuild.
    let before_last = &times[n - 2];
    let want_before_last = rebuilt_then.clone();
    // A stored time, in the store's own form (RFC 3339: no quote in it).
    pool.exec(format!(
        "UPDATE deltas SET received_at = '{}' WHERE ingest_order = (SELECT MAX(ingest_order) FROM deltas)",
        times[n - 3]
    ))
    .await;
    assert!(store.timeline(time(before_last)).await.unwrap().is_some());
    store.close().await;
    pool.close().await;

    let server = TestServer::start(&db, ServiceConfig::default()).await;
    for t in [early, before_last] {
        let want = rebuilt(&server, t).await;
        assert_eq!(
            server.client.map_at(t, false).await.unwrap(),
            want,
            "at {t}"
        );
    }
    assert_eq!(rebuilt(&server, before_last).await, want_before_last);
    server.stop().await;
}

//! Upgrades: every fixture in `tests/fixtures/` (a database written by an
//! earlier release, `examples/make_upgrade_fixture.rs`) opens with today's
//! migrations and answers as it did before: the same map, look back,
//! robots, alignments, graphs and tokens, each token still working for its
//! role; and it takes the next delta as a database written today would.

use std::path::Path;

use cograph_client::Client;
use cograph_core::simulation::Order;
use cograph_core::wire::api::{Role, TokenRequest};
use cograph_tests::upgrade::{Expected, FIXTURE_DB, FIXTURE_EXPECTED, fixture_config};
use cograph_tests::{TestServer, coded_protobuf, repo_root, sqlite, twin_room_team};

// The migrations a database has applied, in order.
async fn applied(db: &Path) -> Vec<i64> {
    let pool = sqlite(db).await;
    let rows: Vec<(i64,)> =
        sqlx::query_as("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
            .fetch_all(&pool)
            .await
            .expect("the migrations table reads");
    pool.close().await;
    rows.into_iter().map(|(v,)| v).collect()
}

// The migrations today's release ships, by the numbers their files start with.
fn shipped_migrations() -> Vec<i64> {
    let mut v: Vec<i64> = std::fs::read_dir(repo_root().join("migrations/sqlite"))
        .expect("migrations folder")
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.strip_suffix(".sql")?.split('_').next()?.parse().ok()
        })
        .collect();
    v.sort_unstable();
    v
}

fn fixtures() -> Vec<std::path::PathBuf> {
    let mut dirs: Vec<_> = std::fs::read_dir(repo_root().join("tests/fixtures"))
        .expect("fixtures folder")
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.join(FIXTURE_DB).is_file())
        .collect();
    dirs.sort();
    dirs
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_fixture_migrates_and_answers_as_before() {
    if cograph_tests::sqlite_only("the fixtures are SQLite files of earlier releases") {
        return;
    }
    let found = fixtures();
    assert!(!found.is_empty(), "no fixture under tests/fixtures");
    for fixture in found {
        upgrade_answers_as_before(&fixture).await;
    }
}

async fn upgrade_answers_as_before(fixture: &Path) {
    let name = fixture.display().to_string();
    let want: Expected = serde_json::from_str(
        &std::fs::read_to_string(fixture.join(FIXTURE_EXPECTED)).expect("expected.json"),
    )
    .expect("expected.json parses");
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("cograph.db");
    std::fs::copy(fixture.join(FIXTURE_DB), &db).expect("fixture copied");
    let before = applied(&db).await;
    let shipped = shipped_migrations();
    assert!(
        shipped.starts_with(&before),
        "{name}: applied {before:?}, which today's {shipped:?} do not begin with: \
         a shipped migration was renumbered or removed (they are forward-only)"
    );

    let server = TestServer::start(&db, fixture_config()).await;
    let url = &server.http_url;
    let as_role = |i: usize| Client::with_token(url.clone(), Some(&want.secrets[i])).unwrap();
    let (admin, operator, robot) = (as_role(0), as_role(1), as_role(2));
    assert_eq!(admin.map(true).await.unwrap(), want.map, "{name}: map");
    assert_eq!(
        operator.map_at(&want.mid, false).await.unwrap(),
        want.map_mid,
        "{name}: map at {}",
        want.mid
    );
    assert_eq!(operator.robots().await.unwrap(), want.robots, "{name}");
    for ((r, history), graph) in want
        .robots
        .robots
        .iter()
        .zip(&want.alignments)
        .zip(&want.graphs)
    {
        assert_eq!(
            &operator.alignments(&r.robot).await.unwrap(),
            history,
            "{name}: {}",
            r.robot
        );
        assert_eq!(
            &operator.robot_graph(&r.robot, None).await.unwrap(),
            graph,
            "{name}: {}",
            r.robot
        );
    }
    assert_eq!(admin.tokens().await.unwrap(), want.tokens, "{name}: tokens");

    // Each token still does what its role may, and no more.
    let request = TokenRequest {
        role: Role::Operator,
        robot: None,
        label: "after the upgrade".into(),
        maps: Vec::new(),
    };
    let refused = operator.create_token(&request).await.unwrap_err();
    assert_eq!(refused.status(), Some(403), "{name}: {refused}");
    admin
        .create_token(&request)
        .await
        .expect("admin makes a token");
    let sim = twin_room_team();
    let arrivals = sim.arrivals(Order::Streaming);
    let (r, held) = &arrivals[want.held_back];
    let other = sim.robots[1].robot.as_str();
    let refused = robot
        .push_protobuf(other, coded_protobuf(held))
        .await
        .unwrap_err();
    assert_eq!(refused.status(), Some(403), "{name}: {refused}");
    robot
        .push_protobuf(sim.robots[*r].robot.as_str(), coded_protobuf(held))
        .await
        .expect("the robot's token uploads its next delta");
    let upgraded = admin.map(true).await.unwrap();
    server.stop().await;
    assert_eq!(
        applied(&db).await,
        shipped,
        "{name}: migrated to today's schema"
    );

    // The same deltas in the same order (the held one last) into a
    // database made today give the same map.
    let fresh_db = dir.path().join("fresh.db");
    let fresh = TestServer::start(&fresh_db, cograph_server::ServiceConfig::default()).await;
    let order = (0..arrivals.len())
        .filter(|&i| i != want.held_back)
        .chain([want.held_back]);
    for (r, delta) in order.map(|i| &arrivals[i]) {
        fresh
            .client
            .push_protobuf(sim.robots[*r].robot.as_str(), coded_protobuf(delta))
            .await
            .expect("delta accepted");
    }
    assert_eq!(
        fresh.client.map(true).await.unwrap(),
        upgraded,
        "{name}: next delta"
    );
    fresh.stop().await;
}

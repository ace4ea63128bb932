//! Writes an upgrade fixture: a small database written by this release (a
//! two-robot team streamed with auth on, saved maps, tokens of each role,
//! alignment decisions, the timeline) and `expected.json`, what a later
//! release must find in it once it has migrated it (`tests/e2e/upgrade.rs`).
//!
//! A fixture is made once, by the release whose schema it holds, and then
//! committed and never made again: `cargo run -p cograph-tests --example
//! make_upgrade_fixture -- tests/fixtures/schema-NNNN` (NNNN: the newest
//! migration).

use std::path::PathBuf;

use cograph_client::Client;
use cograph_core::simulation::Order;
use cograph_core::wire::api::{Role, TokenRequest};
use cograph_server::store::Store;
use cograph_tests::upgrade::{Expected, FIXTURE_DB, FIXTURE_EXPECTED, fixture_config};
use cograph_tests::{TestServer, coded_protobuf, now_rfc3339, sqlite, twin_room_team};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out: PathBuf = std::env::args()
        .nth(1)
        .ok_or("usage: make_upgrade_fixture OUT_DIR")?
        .into();
    if out.join(FIXTURE_DB).exists() {
        return Err(format!("{} already holds a fixture", out.display()).into());
    }
    std::fs::create_dir_all(&out)?;
    let dir = tempfile::tempdir()?;
    let db = dir.path().join("cograph.db");
    let server = TestServer::start(&db, fixture_config()).await;

    let sim = twin_room_team();
    let first = sim.robots[0].robot.to_string();
    // Tokens straight into the database, as `cogctl token create --db` does.
    let store = Store::open(&db).await?;
    let mut tokens = Vec::new();
    for (role, robot) in [
        (Role::Admin, None),
        (Role::Operator, None),
        (Role::Robot, Some(first.as_str())),
    ] {
        let req = TokenRequest {
            role,
            robot: robot.map(Into::into),
            label: "upgrade fixture".into(),
            maps: Vec::new(),
        };
        tokens.push(cograph_server::auth::create_token(&store, req).await?.token);
    }
    store.close().await;
    let admin = Client::with_token(server.http_url.clone(), Some(&tokens[0]))?;

    // Every delta but the first robot's last, which the test sends after
    // the upgrade.
    let mut arrivals = sim.arrivals(Order::Streaming);
    let held = arrivals
        .iter()
        .rposition(|(r, _)| *r == 0)
        .ok_or("the first robot sends nothing")?;
    arrivals.remove(held);
    let mut times = Vec::new();
    for (r, delta) in &arrivals {
        admin
            .push_protobuf(sim.robots[*r].robot.as_str(), coded_protobuf(delta))
            .await?;
        times.push(now_rfc3339());
        tokio::time::sleep(std::time::Duration::from_millis(3)).await;
    }
    let mid = times[times.len() / 2].clone();
    let robots = admin.robots().await?;
    let mut alignments = Vec::new();
    let mut graphs = Vec::new();
    for r in &robots.robots {
        alignments.push(admin.alignments(&r.robot).await?);
        graphs.push(admin.robot_graph(&r.robot, None).await?);
    }
    let expected = Expected {
        map: admin.map(true).await?,
        map_mid: admin.map_at(&mid, false).await?,
        mid,
        robots,
        alignments,
        graphs,
        tokens: admin.tokens().await?,
        secrets: tokens,
        held_back: held,
    };
    server.stop().await;

    // One file, no WAL beside it, no free pages.
    let pool = sqlite(&db).await;
    let target = out.join(FIXTURE_DB);
    sqlx::query("VACUUM INTO ?")
        .bind(target.display().to_string())
        .execute(&pool)
        .await?;
    pool.close().await;
    std::fs::write(
        out.join(FIXTURE_EXPECTED),
        serde_json::to_string(&expected)? + "\n",
    )?;
    println!(
        "wrote {} ({} deltas, {} bytes) and {}",
        target.display(),
        arrivals.len(),
        std::fs::metadata(&target)?.len(),
        FIXTURE_EXPECTED
    );
    Ok(())
}

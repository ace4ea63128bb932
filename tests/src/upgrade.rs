//! Upgrade fixtures (`tests/fixtures/schema-NNNN/`): a database written by
//! an earlier release, and what it answered before it was closed.
//! `examples/make_upgrade_fixture.rs` makes one; `e2e/upgrade.rs` opens each
//! with today's migrations and checks the answers are the same.

use cograph_core::wire::api::{AlignmentHistory, MapView, RobotGraphView, RobotList, TokenList};
use cograph_server::ServiceConfig;
use serde::{Deserialize, Serialize};

/// The database's file name in a fixture's folder.
pub const FIXTURE_DB: &str = "cograph.db";

/// The answers' file name in a fixture's folder.
pub const FIXTURE_EXPECTED: &str = "expected.json";

/// How the fixture's server ran: auth on, a map saved every 16 deltas.
pub fn fixture_config() -> ServiceConfig {
    ServiceConfig {
        auth: true,
        snapshot_every: 16,
        snapshot_min_ms: 0,
        ..ServiceConfig::default()
    }
}

/// What the release that wrote a fixture answered, just before it closed.
#[derive(Debug, Serialize, Deserialize)]
pub struct Expected {
    /// `GET /v1/map?features=true`.
    pub map: MapView,
    /// `GET /v1/map?at={mid}`, without features.
    pub map_mid: MapView,
    /// A time half-way through the history.
    pub mid: String,
    /// `GET /v1/robots`.
    pub robots: RobotList,
    /// `GET /v1/robots/{robot}/alignments`, in the order of `robots`.
    pub alignments: Vec<AlignmentHistory>,
    /// `GET /v1/robots/{robot}/graph`, in the order of `robots`.
    pub graphs: Vec<RobotGraphView>,
    /// `GET /v1/tokens`.
    pub tokens: TokenList,
    /// The tokens' secrets: admin, operator, the first robot's.
    pub secrets: Vec<String>,
    /// The index, in the twin-room team's streaming arrivals, of the first
    /// robot's last delta, which the fixture does not hold.
    pub held_back: usize,
}

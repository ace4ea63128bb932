//! [`ServiceConfig`]: limits and thresholds, from a TOML file (`--config`)
//! with documented defaults for everything left out.

use std::path::Path;

use cograph_core::merge::MergeConfig;
use serde::{Deserialize, Serialize};

/// Everything the service can be told besides its addresses and database.
///
/// ```toml
/// body_limit = 8388608
/// matching_codec = "minilm-indoor-k3"
/// [merge]
/// tau_sim = 0.55
/// reference_robot = "robot_a"
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// Largest request body accepted, bytes (413 above it). 8 MiB holds a
    /// raw delta of about 5,000 nodes as JSON.
    pub body_limit: usize,
    /// Most nodes in one delta.
    pub max_nodes_per_delta: usize,
    /// Most results a query may ask for.
    pub max_k: usize,
    /// Codec whose decoded space merging compares features in.
    pub matching_codec: String,
    /// Merge thresholds.
    pub merge: MergeConfig,
    /// `full` (default): a delta answered 2xx survives a power cut; `normal`:
    /// it survives the process being killed, and a power cut may lose the
    /// last ones (see `store::Durability`).
    pub durability: crate::store::Durability,
    /// The most the database file may hold, MiB; 0 (the default): as much
    /// as the disk does. At the cap, deltas are refused as on a full disk
    /// (503 `disk_full`) until pages are freed (by `[retention]`) or the
    /// service is restarted with a larger cap.
    pub max_db_mb: u64,
    /// Check tokens (`Authorization: Bearer`) on every request but health,
    /// the web page and the API document. The binary turns it on with
    /// `--auth`, and refuses a non-loopback address without it unless
    /// told `--insecure`.
    pub auth: bool,
    /// Deltas per second one robot may send (a burst of as many is allowed);
    /// faster ones answer 429 with Retry-After. 0: no limit.
    pub max_deltas_per_second: u32,
    /// A REST or gRPC request that takes longer is answered 408 /
    /// DEADLINE_EXCEEDED (an upload in progress still completes). Change
    /// feeds are exempt once they have started.
    pub request_timeout_ms: u64,
    /// Open connections per API (REST, gRPC) at most; further ones wait in
    /// the listen queue.
    pub max_connections: usize,
    /// Folder of the text model (all-MiniLM-L6-v2: config.json,
    /// tokenizer.json, model.safetensors) for text queries; `cogctl model
    /// fetch` makes one. Without it the service runs and text queries
    /// answer 422.
    pub text_model: Option<std::path::PathBuf>,
    /// Save the team map in the database every this many deltas (and at
    /// shutdown), so that a restart or a look at the past (`?at=`) loads
    /// the latest saved map before it and replays only the deltas after.
    /// A saved map takes about 3.3 KB per node. 0: never save one, and
    /// always replay every delta.
    pub snapshot_every: usize,
    /// Save the team map also once no delta came for this long, ms, if it
    /// changed since its last save (with `snapshot_every` > 0): so that
    /// the costly save after a bulk load falls in the quiet after it, not
    /// in the traffic that follows, and a restart then replays nothing. 0:
    /// only every `snapshot_every` deltas and at shutdown.
    pub snapshot_idle_ms: u64,
    /// Save the team map every `snapshot_every` deltas, but no sooner than
    /// this long after the writer last saved it, ms. The writer makes a save while the map's lock is held,
    /// and its parts go with the commits of the batches after it, so under
    /// heavy traffic a save every `snapshot_every` deltas is a stall every
    /// second or two (see the README's Snapshots). A restart after a crash
    /// then replays up to this long's deltas (or `snapshot_every`,
    /// whichever is more); a clean shutdown saves the map either way. 0:
    /// every `snapshot_every` deltas, however fast they come.
    pub snapshot_min_ms: u64,
    /// Saved maps kept, the newest; older ones are deleted. 0: every one is
    /// kept (a look back with features or a query then loads a saved map
    /// near any time, at the cost of the database's size; without features
    /// it reads the timeline either way). With `[retention]`, the newest of
    /// each eighth of `keep_secs` and the compacted history's base are kept
    /// too.
    pub snapshot_keep: usize,
    /// The ANN index that answers queries on large maps (`[ann]`).
    pub ann: AnnConfig,
    /// How much history is kept (`[retention]`); off by default: every
    /// version of every node, forever.
    pub retention: RetentionConfig,
    /// On PostgreSQL, how long the writer's lease lasts unrenewed, ms: an
    /// instance that shares the database takes over this long after the
    /// writer stops renewing it (it renews every third of it).
    pub lease_ms: u64,
    /// The REST address this instance serves on, as other instances name it
    /// to a robot they refuse (`cograph-server --advertise`; default: the
    /// `--http` address).
    pub advertise: Option<String>,
}

/// History retention (off by default). With `keep_secs` set, every version
/// received in the last `keep_secs` is kept; the history before the newest
/// saved map older than that is compacted into it: before it, each robot
/// keeps the last version of each `period_secs` (and any version that
/// carried an alignment decision), and a look back (`?at=`) is refused with
/// 422 `compacted`. Compaction runs every `every_secs` beside ingest. It
/// needs saved maps (`snapshot_every` > 0): the base is the newest saved
/// map older than `keep_secs`, and one of each eighth of `keep_secs` is
/// kept for it, so the history kept whole is `keep_secs` and at most an
/// eighth more (and `snapshot_every` deltas or `snapshot_min_ms`, whichever
/// is longer).
///
/// ```toml
/// [retention]
/// keep_secs = 604800     # a week of every version
/// period_secs = 3600     # then one version per robot per hour
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetentionConfig {
    /// Seconds of history kept whole; 0 (the default): all of it.
    pub keep_secs: u64,
    /// Before that, one version per robot per this many seconds.
    pub period_secs: u64,
    /// How often compaction runs, seconds.
    pub every_secs: u64,
}

impl Default for RetentionConfig {
    fn default() -> Self {
        Self {
            keep_secs: 0,
            period_secs: 3600,
            every_secs: 60,
        }
    }
}

/// The ANN index (off by default): an inverted-file index (IVF: the rows in
/// lists by their nearest k-means centroid) over the global nodes that
/// follows the map in the background and proposes candidates, which the
/// exact scan ranks. A query uses it when the map holds at least
/// `min_nodes` nodes, the query has no `robot`, `near` or `at`, and it did
/// not ask for `exact`; every other query scans every row.
///
/// ```toml
/// [ann]
/// min_nodes = 50000
/// probe = 8
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnnConfig {
    /// Nodes from which the index is built and used; 0 (the default): never.
    /// It proposes candidates, so a query may miss a neighbour the exact
    /// scan finds (README, *At scale*, has the recall measured): off unless
    /// asked for.
    pub min_nodes: usize,
    /// Lists (centroids), at most 65,536; 0 (the default): about the square
    /// root of the nodes. Either way at most a list per 64 nodes, and
    /// trained again when twice or half as many are due.
    pub lists: usize,
    /// Lists a query scans, the nearest to it (more: better recall, slower).
    pub probe: usize,
    /// How often the index catches up with the map, ms: a node added since
    /// is not proposed until then (it is found by an `exact` query).
    pub follow_ms: u64,
}

impl Default for AnnConfig {
    fn default() -> Self {
        let p = cograph_core::merge::AnnParams::default();
        Self {
            min_nodes: 0,
            lists: p.lists,
            probe: p.probe,
            follow_ms: 250,
        }
    }
}

impl AnnConfig {
    /// The index's parameters, or why they cannot be used; None when the
    /// index is off.
    pub fn params(&self) -> Result<Option<cograph_core::merge::AnnParams>, String> {
        if self.min_nodes == 0 {
            return Ok(None);
        }
        let p = cograph_core::merge::AnnParams {
            lists: self.lists,
            probe: self.probe,
        };
        p.check().map_err(|e| format!("[ann] {e}"))?;
        if self.follow_ms == 0 {
            return Err("[ann] follow_ms must be positive".into());
        }
        Ok(Some(p))
    }
}

impl Default for ServiceConfig {
    fn default() -> Self {
        Self {
            body_limit: 8 << 20,
            max_nodes_per_delta: 20_000,
            max_k: 1000,
            matching_codec: cograph_core::shipped::DEFAULT_CODEC.into(),
            merge: MergeConfig::default(),
            durability: crate::store::Durability::Full,
            max_db_mb: 0,
            auth: false,
            max_deltas_per_second: 50,
            request_timeout_ms: 30_000,
            max_connections: 1024,
            text_model: None,
            snapshot_every: 1000,
            snapshot_idle_ms: 1000,
            snapshot_min_ms: 10_000,
            snapshot_keep: 4,
            ann: AnnConfig::default(),
            retention: RetentionConfig::default(),
            lease_ms: 3000,
            advertise: None,
        }
    }
}

impl ServiceConfig {
    /// Reads a TOML file; unknown keys are an error, so a typo is not ignored.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: path.display().to_string(),
            error: e.to_string(),
        })?;
        toml::from_str(&text).map_err(|e| ConfigError::Parse {
            path: path.display().to_string(),
            error: e.to_string(),
        })
    }
}

/// Why a config file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("reading {path}: {error}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        error: String,
    },
    /// The file is not a valid config.
    #[error("{path}: {error}")]
    Parse {
        /// The file.
        path: String,
        /// Why.
        error: String,
    },
}

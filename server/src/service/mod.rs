//! [`MapService`]: the transport-neutral service. REST and gRPC call these
//! methods and only translate bodies and errors.
//!
//! - [`backup`]: a copy of the database taken while serving; a copy checked
//!   and restored.
//! - [`codecs`]: the codecs the service decodes.
//! - [`disk`]: a full disk: deltas refused until space returns.
//! - [`ingest`]: one delta, from bytes to a stored version.
//! - [`lease`]: several instances on one PostgreSQL database: the writer's
//!   lease, standbys that follow it and take over.
//! - [`maps`]: many maps per deployment: each map's own service over its
//!   own database, opened from the default map's list.
//! - [`views`]: the team map rendered as the API's JSON model.
//! - [`ann`]: the ANN index's follower, and when a query uses it.
//! - [`changes`]: the change feed behind gRPC `WatchMap` and `GET /v1/events`.
//! - [`replay`]: the map rebuilt from the database (restart, time travel
//!   with features or a query, a failed write), a chunk of stored deltas at
//!   a time.
//! - [`retention`]: the history compacted now and then, and a look back
//!   before it refused.
//! - [`snapshot`]: when the writer saves the map.
//! - [`timeline`]: the map at a past time read from each delta's change
//!   and the views stored now and then, without a rebuild.

mod ann;
pub mod backup;
mod changes;
pub mod codecs;
mod disk;
mod ingest;
pub(crate) use ingest::MAX_COMMIT;
mod lease;
mod maps;
mod replay;
mod retention;
mod snapshot;
mod timeline;
pub mod views;

use std::collections::BTreeMap;
use std::sync::Arc;

use cograph_core::codec::TierCounts;
use cograph_core::graph::RobotName;
use cograph_core::merge::{PieceKey, TeamMap};
use cograph_core::wire::api::{
    AlignmentHistory, CodecInfo, MapChange, MapHistory, MapHistoryEntry, MapView, QueryRequest,
    QueryResponse, RobotGraphView, RobotList, ServiceInfo, TierInfo,
};
use cograph_core::wire::{AcceptRules, CodecFacts, DecodeLimits, MapName};
use tokio::sync::{RwLock, broadcast};

use crate::metrics::ServiceMetrics;
use crate::text::TextEncoder;

pub use changes::TOKEN_RECHECK;
pub use codecs::CodecRegistry;
pub use cograph_core::wire::DeltaBody;
pub use disk::{PROBE_EVERY, disk_full_error};

use crate::config::ServiceConfig;
use crate::error::ServiceError;
use crate::store::Store;

/// A delta applied but not yet stored: its content hash and its answer (JSON).
type InFlight = ([u8; 32], String);

/// Per-robot facts the team map does not keep (saved with each snapshot).
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
struct RobotMeta {
    bytes_received: u64,
    codec: Option<String>,
    // Nodes received at each tier, by tier id (`raw` for raw nodes).
    tiers: BTreeMap<String, u64>,
}

impl RobotMeta {
    // Records a delta of `bytes` under ladder `codec` (None: raw only), its
    // nodes `counts` by code length: live and replayed alike.
    fn record(
        &mut self,
        codecs: &CodecRegistry,
        bytes: u64,
        codec: Option<&str>,
        counts: &TierCounts,
    ) {
        self.bytes_received += bytes;
        self.count(codecs, codec, counts);
        if let Some(c) = codec {
            self.codec = Some(c.to_owned());
        }
    }

    // Counts a delta's nodes: `counts` by code length, under ladder `codec`.
    fn count(&mut self, codecs: &CodecRegistry, codec: Option<&str>, counts: &TierCounts) {
        for (&len, &n) in counts {
            *self.tiers.entry(codecs.tier_name(codec, len)).or_default() += n;
        }
    }
}

// Every robot of `s`, as `GET /v1/robots` lists them.
fn robot_list(s: &State) -> RobotList {
    RobotList {
        robots: s
            .team
            .robots()
            .keys()
            .filter_map(|name| {
                let meta = s.meta.get(name).cloned().unwrap_or_default();
                views::robot_summary(&s.team, name, meta.bytes_received, meta.codec, meta.tiers)
            })
            .collect(),
    }
}

/// What the lock guards: the team map and what goes with it.
struct State {
    team: TeamMap,
    meta: BTreeMap<RobotName, RobotMeta>,
    // Sequence number of the latest change sent to watchers.
    change_seq: u64,
    // Deltas applied since the map was last saved (or loaded from a saved
    // map): the writer saves it again after `snapshot_every`.
    since_snapshot: usize,
    // When the writer last saved the map (None: not since the map was
    // built): the next save waits for `snapshot_min_ms` after it.
    saved_at: Option<std::time::Instant>,
    // The digest of the deltas the map holds (`store::digest_step` over
    // their content hashes, in order), saved with it.
    digest: [u8; 32],
    // Records (nodes and edges) the changes stored since the last view of
    // the map hold (`timeline`); usize::MAX after a start or a rebuild, so
    // that the next delta stores a view.
    since_view: usize,
    // The ingest order of the last stored delta the map holds (a standby
    // follows the writer's deltas after it); 0 before the first.
    order: i64,
    // Each piece's edit stamp (a robot's, a chunk of the global map's) as
    // the newest stored save of this map holds it: a save leaves out a
    // piece that still has it (`snapshot`). Empty for a map just built,
    // which saves every piece the first time.
    saved_edits: BTreeMap<PieceKey, u64>,
}

struct Inner {
    // This map's name (`default` for the map of the routes without one).
    name: MapName,
    // What the deployment's maps share: the tokens and the list of maps
    // (the default map's database), the text model.
    deployment: Arc<maps::Deployment>,
    // The other maps, on the default map's service; None on theirs.
    maps: Option<maps::Maps>,
    config: ServiceConfig,
    // The deployment's codecs (loaded once for every map).
    codecs: Arc<CodecRegistry>,
    // What every delta is checked against on the way in (limits, label
    // vocabulary, codecs, dimension): the accept path's rules.
    rules: AcceptRules,
    store: Store,
    // The team map and what is known of each robot. Only the writer
    // changes the map: it holds the write lock while it applies one delta
    // (a batch's deltas one lock at a time), not while the batch is stored
    // (the committer stores it meanwhile and takes the lock briefly to
    // record and answer); readers share it, and a query holds it only to
    // plan and to read its hits, not while it scans.
    state: RwLock<State>,
    changes: broadcast::Sender<MapChange>,
    // Set when the server shuts down, so that change streams end and a
    // graceful shutdown does not wait on them forever.
    closing: tokio::sync::watch::Sender<bool>,
    // Deltas to the writer (ingest::write_loop), the one that changes the
    // map; None once closing began, so no new delta is taken.
    jobs: std::sync::Mutex<Option<tokio::sync::mpsc::Sender<ingest::Job>>>,
    // Deltas applied to the map and not yet stored, by (robot, seq): their
    // hash and answer, so a retry meanwhile is recognised.
    pending: std::sync::Mutex<BTreeMap<(RobotName, u64), InFlight>>,
    // Bumped when a failed write made the map be rebuilt: batches applied
    // before that are not stored.
    generation: std::sync::atomic::AtomicU64,
    // The writer, awaited on close: every delta it took is stored (or
    // refused) before the database closes.
    writer: std::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
    // Why writes stopped, once the map and the database may differ (a
    // failed write whose rebuild failed too); None while writes are taken.
    stopped: std::sync::Mutex<Option<String>>,
    // The uploads in flight (each its own task, see `upload`): close waits
    // for them before the writer's queue closes.
    uploads: tokio_util::task::TaskTracker,
    // Deltas per second per robot; None when unlimited.
    rate: Option<governor::DefaultKeyedRateLimiter<RobotName>>,
    metrics: ServiceMetrics,
    // The IVF index that proposes query candidates on a large map (`[ann]`;
    // None when off); it follows the map in a task of its own.
    ann: Option<Arc<cograph_core::merge::AnnIndex>>,
    // Why the disk is full, while deltas are refused for it (`disk`).
    disk: std::sync::Mutex<Option<String>>,
    // Held while a backup is taken: one copy at a time.
    backup: tokio::sync::Mutex<()>,
    // This instance's part in the writer's lease (PostgreSQL); None on
    // SQLite, whose one server always writes.
    lease: Option<lease::Lease>,
}

/// The map service; cheap to clone (one shared state).
#[derive(Clone)]
pub struct MapService {
    inner: Arc<Inner>,
}

/// Why the service could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// A shipped codec does not load.
    #[error("codec: {0}")]
    Codec(#[from] cograph_core::codec::CodecError),
    /// The configured matching codec is not known.
    #[error("matching_codec: {0:?} is not a known codec ({1})")]
    UnknownMatchingCodec(String, String),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    /// A stored delta does not replay (the database does not match this build).
    #[error("rebuilding the map from the database: {0}")]
    Replay(String),
    /// The configured text model does not load.
    #[error("text_model: {0}")]
    TextModel(#[from] crate::text::TextError),
    /// A setting cannot be used.
    #[error("config: {0}")]
    Config(String),
}

impl MapService {
    /// The deployment over `store`: the default map's service, with its
    /// map rebuilt from it, and every other listed map opened beside it.
    pub async fn open(config: ServiceConfig, store: Store) -> Result<Self, StartError> {
        let text = match &config.text_model {
            Some(dir) => {
                let encoder = TextEncoder::load(dir)?;
                tracing::info!(model = %dir.display(), "text queries enabled");
                Some(Arc::new(encoder))
            }
            None => None,
        };
        let deployment = Arc::new(maps::Deployment {
            codecs: Arc::new(CodecRegistry::shipped()?),
            home: store.clone(),
            tokens: tokio::sync::watch::Sender::new(0),
            text,
        });
        let service = Self::start(
            MapName::default_map(),
            config,
            store,
            deployment,
            Some(maps::Maps::new()),
        )
        .await?;
        if let Err(e) = service.open_listed_maps().await {
            service.close().await;
            return Err(e);
        }
        Ok(service)
    }

    // Map `name`'s service over its own `store`, with its map rebuilt from
    // it; `maps` holds the other maps on the default map's.
    async fn start(
        name: MapName,
        config: ServiceConfig,
        store: Store,
        deployment: Arc<maps::Deployment>,
        maps: Option<maps::Maps>,
    ) -> Result<Self, StartError> {
        let codecs = deployment.codecs.clone();
        if codecs.learned(&config.matching_codec).is_none() {
            return Err(StartError::UnknownMatchingCodec(
                config.matching_codec.clone(),
                codecs.ids().join(", "),
            ));
        }
        let ann = config
            .ann
            .params()
            .map_err(StartError::Config)?
            .map(|p| Arc::new(cograph_core::merge::AnnIndex::new(p)));
        retention::check(&config, &store).map_err(StartError::Config)?;
        let lease = lease::take_at_start(&store, &config).await?;
        let state = replay::rebuild(&config, &codecs, &store, None).await?;
        let rules = AcceptRules {
            body_limit: config.body_limit,
            limits: DecodeLimits {
                max_nodes: config.max_nodes_per_delta,
                ..DecodeLimits::default()
            },
            vocabulary: cograph_core::shipped::vocabulary(),
            codecs: codecs.iter().map(CodecFacts::from).collect(),
            dim: codecs
                .learned(&config.matching_codec)
                .map_or(0, |c| c.dim()),
        };
        let (changes, _) = broadcast::channel(1024);
        let (jobs, queue) = tokio::sync::mpsc::channel(1024);
        let rate = std::num::NonZeroU32::new(config.max_deltas_per_second)
            .map(|n| governor::RateLimiter::keyed(governor::Quota::per_second(n)));
        let service = Self {
            inner: Arc::new(Inner {
                name,
                deployment,
                maps,
                config,
                codecs,
                rules,
                store,
                state: RwLock::new(state),
                changes,
                closing: tokio::sync::watch::Sender::new(false),
                rate,
                jobs: std::sync::Mutex::new(Some(jobs)),
                writer: std::sync::Mutex::new(None),
                pending: std::sync::Mutex::new(BTreeMap::new()),
                generation: std::sync::atomic::AtomicU64::new(0),
                stopped: std::sync::Mutex::new(None),
                uploads: tokio_util::task::TaskTracker::new(),
                metrics: ServiceMetrics::default(),
                ann,
                disk: std::sync::Mutex::new(None),
                backup: tokio::sync::Mutex::new(()),
                lease,
            }),
        };
        let span = tracing::info_span!("writer", map = %service.map_name());
        let writer = ingest::on_own_thread(
            "cograph-writer",
            tracing::Instrument::instrument(service.clone().write_loop(queue), span),
        );
        if let Ok(mut w) = service.inner.writer.lock() {
            *w = Some(writer);
        }
        service.start_ann();
        service.start_retention();
        service.start_lease();
        Ok(service)
    }

    /// This map's database.
    pub(crate) fn store(&self) -> &Store {
        &self.inner.store
    }

    /// The deployment's own database (the default map's): tokens, the
    /// list of maps.
    pub(crate) fn home(&self) -> &Store {
        &self.inner.deployment.home
    }

    /// Takes one delta of `robot` from its rate budget, or says when the next fits.
    pub(crate) fn spend_rate(&self, robot: &RobotName) -> Result<(), ServiceError> {
        let Some(limiter) = &self.inner.rate else {
            return Ok(());
        };
        limiter.check_key(robot).map_err(|not_until| {
            use governor::clock::Clock;
            let wait = not_until.wait_time_from(governor::clock::DefaultClock::default().now());
            ServiceError::RateLimited {
                robot: robot.to_string(),
                per_second: self.inner.config.max_deltas_per_second,
                retry_after_ms: wait.as_millis().max(1) as u64,
            }
        })
    }

    /// Why the service takes no more writes, if it stopped taking them.
    pub fn writes_stopped(&self) -> Option<String> {
        self.inner.stopped.lock().ok().and_then(|s| s.clone())
    }

    /// Refuses writes from now on, for `why` (logged, and said by
    /// `/healthz` and every refused upload).
    pub(crate) fn stop_writes(&self, why: String) {
        tracing::error!("writes stopped: {why}");
        if let Ok(mut s) = self.inner.stopped.lock() {
            s.get_or_insert(why);
        }
    }

    /// `Err` (503 `writes_stopped`) once writes stopped; 503 `disk_full`
    /// while the disk is full; 503 `not_writer` on a standby.
    pub(crate) fn check_writable(&self) -> Result<(), ServiceError> {
        self.check_health()?;
        if self.is_standby() {
            return Err(self.not_writer());
        }
        Ok(())
    }

    // What `/healthz` says: the service can do what it promises (a standby
    // can: it serves reads and takes over).
    fn check_health(&self) -> Result<(), ServiceError> {
        if let Some(why) = self.writes_stopped() {
            return Err(ServiceError::unavailable(
                "writes_stopped",
                format!("writes stopped: {why}"),
                60_000,
            ));
        }
        match self.disk_full() {
            None => Ok(()),
            Some(why) => Err(disk::deltas_refused(&why)),
        }
    }

    /// `GET /healthz`: `Err` says why the service (any of its maps) cannot
    /// do what it promises.
    pub fn health(&self) -> Result<(), ServiceError> {
        self.check_health()?;
        for m in self.other_maps() {
            m.check_health().map_err(|e| match e {
                ServiceError::Unavailable {
                    code,
                    message,
                    retry_after_ms,
                } => ServiceError::unavailable(
                    code,
                    format!("map {}: {message}", m.map_name()),
                    retry_after_ms,
                ),
                e => e,
            })?;
        }
        Ok(())
    }

    /// What every delta is checked against on the way in, by
    /// `cograph_core::wire::accept_delta`.
    pub fn accept_rules(&self) -> &AcceptRules {
        &self.inner.rules
    }

    /// The configuration in force.
    pub fn config(&self) -> &ServiceConfig {
        &self.inner.config
    }

    /// The feature dimension D.
    pub fn feature_dim(&self) -> usize {
        self.inner.rules.dim
    }

    /// Ends every change stream (the server is shutting down).
    pub fn begin_shutdown(&self) {
        self.inner.closing.send_replace(true);
        for m in self.other_maps() {
            m.begin_shutdown();
        }
    }

    /// Takes no more deltas, waits for the ones in flight, then closes the
    /// database cleanly.
    pub async fn close(&self) {
        self.close_other_maps().await;
        // Uploads that were taken finish first (their requests may be gone).
        self.inner.uploads.close();
        self.inner.uploads.wait().await;
        // Dropping the sender ends the writer once the queue is empty.
        drop(self.inner.jobs.lock().ok().and_then(|mut j| j.take()));
        let writer = self.inner.writer.lock().ok().and_then(|mut w| w.take());
        if let Some(w) = writer
            && let Err(e) = w.await
        {
            tracing::error!("the writer failed: {e}");
        }
        self.save_at_close().await;
        self.release_lease().await;
        self.inner.store.close().await;
    }

    /// `GET /v1/robots`.
    pub async fn robots(&self) -> RobotList {
        robot_list(&*self.inner.state.read().await)
    }

    /// `GET /v1/robots/{robot}/graph?version=N`.
    pub async fn robot_graph(
        &self,
        robot: &str,
        version: Option<u64>,
    ) -> Result<RobotGraphView, ServiceError> {
        let name = RobotName::new(robot)?;
        let latest = {
            let s = self.inner.state.read().await;
            s.team
                .robot(&name)
                .map(|r| r.graph().version())
                .ok_or_else(|| ServiceError::NotFound(format!("robot {name}")))?
        };
        // The map may hold versions still being stored (the writer applies a
        // batch while the one before is committed), and a standby's map
        // follows the writer's stored ones: a version is read back once
        // stored, never half of it from the rows of the one before.
        let stored = self.inner.store.latest_version(&name).await?;
        let version = version.unwrap_or(stored.min(latest));
        if version > latest {
            return Err(ServiceError::NotFound(format!(
                "version {version} of robot {name} (latest is {latest})"
            )));
        }
        if version > stored {
            return Err(ServiceError::unavailable(
                "in_flight",
                format!("version {version} of robot {name} is being stored; ask again in a moment"),
                ingest::RETRY_SOON_MS,
            ));
        }
        if !self.inner.store.version_kept(&name, version).await? {
            return Err(ServiceError::invalid(
                "compacted",
                "version",
                format!(
                    "version {version} of robot {name} was compacted ([retention] keeps one \
                     version per {} s before its base): ask for a kept one or a later one",
                    self.inner.config.retention.period_secs
                ),
            ));
        }
        let g = self.inner.store.graph_at(&name, version).await?;
        Ok(views::robot_graph(&name, version, g))
    }

    // A text query's embedding, from the text model (off the async threads:
    // a forward pass takes milliseconds of CPU).
    async fn embed_text(
        &self,
        text: String,
        with_embedding: bool,
    ) -> Result<Vec<f32>, ServiceError> {
        if with_embedding {
            return Err(ServiceError::invalid(
                "text_and_embedding",
                "text",
                "give text or embedding, not both",
            ));
        }
        let text = text.trim().to_owned();
        if text.is_empty() || text.len() > 2048 {
            return Err(ServiceError::invalid(
                "bad_text",
                "text",
                "1 to 2048 bytes of text",
            ));
        }
        let Some(encoder) = self.inner.deployment.text.clone() else {
            return Err(ServiceError::invalid(
                "no_text_model",
                "text",
                "this service has no text model: run `cogctl model fetch --db DB` (it puts \
                 the model next to the database, where the server looks) and restart the \
                 server, or give it `--text-model DIR` (or text_model in its config)",
            ));
        };
        tokio::task::spawn_blocking(move || encoder.embed(&text))
            .await
            .map_err(|e| ServiceError::Internal(format!("text encoder task: {e}")))?
            .map_err(|e| ServiceError::Internal(e.to_string()))
    }

    /// Whether text queries are available.
    pub fn has_text_model(&self) -> bool {
        self.inner.deployment.text.is_some()
    }

    /// `GET /v1/robots/{robot}/alignments`.
    pub async fn alignment_history(&self, robot: &str) -> Result<AlignmentHistory, ServiceError> {
        let name = RobotName::new(robot)?;
        if self.inner.state.read().await.team.robot(&name).is_none() {
            return Err(ServiceError::NotFound(format!("robot {name}")));
        }
        let records = self.inner.store.alignment_history(&name).await?;
        Ok(AlignmentHistory {
            robot: name.to_string(),
            alignments: records.into_iter().map(views::alignment_record).collect(),
        })
    }

    /// `GET /v1/map/history`: every recorded change, oldest first.
    pub async fn map_history(&self) -> Result<MapHistory, ServiceError> {
        let rows = self.inner.store.map_history().await?;
        Ok(MapHistory {
            changes: rows
                .into_iter()
                .map(|(robot, seq, at)| MapHistoryEntry { at, robot, seq })
                .collect(),
        })
    }

    /// `GET /v1/map`.
    pub async fn map(&self, features: bool) -> MapView {
        let s = self.inner.state.read().await;
        views::map_view(s.team.map(), features)
    }

    /// `GET /v1/map?format=spark-dsg`: the global map, now or as it was at
    /// `at`, as a Spark-DSG scene graph (features included).
    pub async fn spark_dsg(&self, at: Option<&str>) -> Result<serde_json::Value, ServiceError> {
        let map = match at {
            Some(at) => self.map_at(at, true).await?,
            None => self.map(true).await,
        };
        Ok(cograph_core::wire::spark_dsg::spark_dsg_json(
            &map,
            &self.inner.rules.vocabulary,
        ))
    }

    /// `POST /v1/query`.
    pub async fn query(&self, q: QueryRequest) -> Result<QueryResponse, ServiceError> {
        let started = std::time::Instant::now();
        let kind = if q.text.is_some() {
            "text"
        } else {
            "embedding"
        };
        let result = self.answer(q).await;
        let outcome = result.as_ref().map_or_else(|e| e.code(), |_| "ok");
        self.inner.metrics.queried(kind, outcome, started.elapsed());
        result
    }

    /// `GET /metrics`: the Prometheus text exposition.
    pub async fn metrics(&self) -> String {
        let (nodes, aligned, pending) = {
            let s = self.inner.state.read().await;
            let aligned = s
                .team
                .robots()
                .values()
                .filter(|r| r.alignment().is_some())
                .count();
            (s.team.map().len(), aligned, s.team.robots().len() - aligned)
        };
        self.inner.metrics.render(nodes, (aligned, pending))
    }

    async fn answer(&self, mut q: QueryRequest) -> Result<QueryResponse, ServiceError> {
        if let Some(text) = q.text.take() {
            q.embedding = self.embed_text(text, !q.embedding.is_empty()).await?;
        }
        let mut mq =
            cograph_core::wire::map_query(&q, self.feature_dim(), self.inner.config.max_k)?;
        if q.at.is_none() {
            self.propose(&mut mq, q.exact).await?;
        }
        let plan = |team: &TeamMap| {
            if let Some(r) = &mq.robot
                && team.robot(r).is_none()
            {
                return Err(ServiceError::NotFound(format!("robot {r}")));
            }
            Ok(team.map().query_plan(&mq))
        };
        // The scan runs on a blocking thread over a snapshot of the rows, so
        // neither the async workers nor the writer wait for it; the hits are
        // then read against the map as it is (a node removed meanwhile drops
        // out of the answer).
        let scan = |plan: cograph_core::merge::QueryPlan| async move {
            tokio::task::spawn_blocking(move || plan.run())
                .await
                .map_err(|e| ServiceError::Internal(format!("query scan: {e}")))
        };
        match q.at.as_deref() {
            Some(at) => {
                let team = self.team_at(self.look_back(at).await?).await?;
                let hits = scan(plan(&team)?).await?;
                Ok(views::query_response(team.map(), &hits))
            }
            None => {
                let p = plan(&self.inner.state.read().await.team)?;
                let hits = scan(p).await?;
                let s = self.inner.state.read().await;
                Ok(views::query_response(s.team.map(), &hits))
            }
        }
    }

    /// `GET /v1/map?at=RFC3339`: the global map as it was then. Without
    /// features it is read from the timeline (a view and the changes after
    /// it); with them, or where the timeline cannot tell, the team map is
    /// rebuilt.
    pub async fn map_at(&self, at: &str, features: bool) -> Result<MapView, ServiceError> {
        let t = self.look_back(at).await?;
        if !features && let Some(map) = self.timeline_map(t).await? {
            return Ok(map);
        }
        Ok(views::map_view(self.team_at(t).await?.map(), features))
    }

    // The team map as it was at `t`: the deltas accepted by then, replayed
    // with the alignment decisions taken when they arrived.
    async fn team_at(&self, t: std::time::SystemTime) -> Result<TeamMap, ServiceError> {
        match replay::rebuild(
            &self.inner.config,
            &self.inner.codecs,
            &self.inner.store,
            Some(t),
        )
        .await
        .map(|s| s.team)
        {
            Ok(team) => Ok(team),
            // Compacted since the time was checked: the history is gone.
            Err(_) if let Err(e) = self.look_back_at(t).await => Err(e),
            Err(StartError::Store(e)) => Err(e.into()),
            Err(e) => Err(ServiceError::Internal(e.to_string())),
        }
    }

    /// `GET /v1/info`.
    pub fn info(&self) -> ServiceInfo {
        let c = &self.inner.config;
        ServiceInfo {
            version: env!("CARGO_PKG_VERSION").into(),
            feature_dim: self.feature_dim(),
            codecs: self
                .inner
                .codecs
                .iter()
                .map(|k| CodecInfo {
                    id: k.id().into(),
                    fingerprint: k.fingerprint(),
                    dim: k.dim(),
                    code_len: k.code_len(0),
                    tiers: k
                        .tiers()
                        .iter()
                        .enumerate()
                        .map(|(i, t)| TierInfo {
                            id: t.tag().id.clone(),
                            fingerprint: t.tag().fingerprint,
                            code_len: k.code_len(i),
                            kind: t.kind().into(),
                        })
                        .collect(),
                })
                .collect(),
            matching_codec: c.matching_codec.clone(),
            thresholds: c.merge.clone(),
            body_limit: c.body_limit,
            ann_min_nodes: if self.inner.ann.is_some() {
                c.ann.min_nodes
            } else {
                0
            },
        }
    }
}

// A look back's time (`at`, RFC 3339).
fn parse_at(at: &str) -> Result<std::time::SystemTime, ServiceError> {
    cograph_core::wire::parse_time(at).map_err(|e| {
        ServiceError::invalid(
            "bad_time",
            "at",
            format!("{at:?} is not an RFC 3339 time: {e}"),
        )
    })
}

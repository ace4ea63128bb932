//! One delta, from request bytes to a stored version: the accept path
//! (`cograph_core::wire::accept_delta`: parse and check) and decoding its
//! codes, in the upload's task; then check against the robot's history
//! (retry, conflict, gap), merge
//! (the writer, a batch at a time, on a thread of its own, the map's write
//! lock taken for one delta at a time; every
//! `snapshot_every` deltas, no sooner than `snapshot_min_ms` after the last
//! save, the map is saved (and once the writer is idle
//! for `snapshot_idle_ms`, `snapshot.rs`), and
//! when the timeline is due the global map is taken whole as a view, both
//! under the read lock, to be stored with the delta), store with its batch
//! and each delta's change to the global map (the timeline) in one
//! transaction (the committer), answer.

use std::collections::BTreeSet;

use cograph_core::codec::tier_counts;
use cograph_core::graph::{Edge, GraphDelta};
use cograph_core::merge::AlignMode;
use cograph_core::wire::api::UploadReceipt;
use cograph_core::wire::{DeltaBody, accept_delta};
use sha2::{Digest, Sha256};
use std::sync::atomic::Ordering;

use tokio::sync::{mpsc, oneshot};

use cograph_core::wire::api::{MapChange, MapView};

use super::snapshot::SaveAhead;
use super::{MapService, State, views};
use crate::error::ServiceError;
use crate::store::{DeltaWrite, SnapshotWrite};

/// Most deltas the writer applies between two hand-overs to the committer.
const MAX_BATCH: usize = 64;

/// Most deltas the committer stores in one transaction: the batches that
/// waited for it, joined (`commit_loop`).
pub(crate) const MAX_COMMIT: usize = 256;

/// Applied batches waiting for the committer, at most: the writer goes on
/// applying while one is stored, and waits only once this many wait.
const BATCHES_WAITING: usize = 8;

/// When to send again a delta refused for a passing reason (its first copy
/// still being stored; an earlier batch failed): a commit takes milliseconds.
pub(super) const RETRY_SOON_MS: u64 = 200;

pub(super) fn shutting_down() -> ServiceError {
    ServiceError::unavailable(
        "shutting_down",
        "the service is shutting down; send it again once it is back",
        1000,
    )
}

// A delta refused because an earlier batch failed to store (and the map was
// rebuilt without it): sending it again will do.
fn retry_later() -> ServiceError {
    ServiceError::unavailable(
        "retry",
        "an earlier delta failed to store, so this one was not; send it again",
        RETRY_SOON_MS,
    )
}

/// A parsed delta waiting for the writer; its answer goes back on `reply`.
pub(super) struct Job {
    // Decoded (dense features), with the code each node came as.
    delta: GraphDelta,
    codes: Vec<Option<Vec<i8>>>,
    hash: [u8; 32],
    bytes: usize,
    reply: Reply,
}

type Reply = oneshot::Sender<Result<UploadReceipt, ServiceError>>;

/// What the writer hands the committer, stored in order.
enum ToCommit {
    /// Applied deltas.
    Batch(Batch),
    /// The map saved while the writer was idle (`snapshot_idle_ms`), as of
    /// the last delta applied: stored once the batches before it are, as
    /// the map after the last stored delta, unless the map was rebuilt
    /// since (its generation then).
    Saved(u64, SnapshotWrite),
}

/// Applied deltas on their way to the committer.
struct Batch {
    // The map's generation they were applied to.
    generation: u64,
    prepared: Vec<(Prepared, Reply)>,
}

/// What one job came to before the commit.
enum Step {
    /// A retry of a stored delta: its stored answer.
    Answered(UploadReceipt),
    /// Applied to the map, to be stored.
    Prepared(Box<Prepared>),
}

/// A delta applied to the team map, waiting for the batch's commit.
struct Prepared {
    dense: GraphDelta,
    codes: Vec<Option<Vec<i8>>>,
    hash: [u8; 32],
    bytes: usize,
    receipt: UploadReceipt,
    receipt_json: String,
    closed: Vec<Edge>,
    opened: Vec<Edge>,
    decisions: Vec<cograph_core::merge::AlignmentDecision>,
    // Nodes sent as the graph held them: their stored rows stay.
    unchanged: Vec<cograph_core::graph::NodeId>,
    // Its nodes by code length (`tier_counts`).
    counts: cograph_core::codec::TierCounts,
    // The change to announce once stored (numbered then).
    event: Option<MapChange>,
    // The map right after it, saved, to store from its batch on.
    snapshot: Option<SnapshotWrite>,
    // The global map right after it, when the timeline takes a view here.
    view: Option<MapView>,
    // `event` and `view` as stored (encoded by the committer).
    map_change: Option<Vec<u8>>,
    map_view: Option<Vec<u8>>,
}

impl Prepared {
    fn write(&self) -> DeltaWrite<'_> {
        DeltaWrite {
            delta: &self.dense,
            codes: &self.codes,
            tier_counts: &self.counts,
            content_hash: self.hash,
            bytes: self.bytes,
            receipt: self.receipt_json.clone(),
            closed_edges: &self.closed,
            opened_edges: &self.opened,
            decisions: &self.decisions,
            unchanged: &self.unchanged,
            map_change: self.map_change.as_deref(),
            map_view: self.map_view.as_deref(),
        }
    }

    // The timeline's rows: its change and view encoded (off the writer). One
    // that fails to encode is left out: a look back over it rebuilds.
    fn encode_timeline(&mut self) {
        let warn = |e: postcard::Error| tracing::warn!("the timeline left a delta out: {e}");
        self.map_change = crate::store::encode_change(self.event.as_ref())
            .map_err(warn)
            .ok();
        self.map_view = self
            .view
            .take()
            .and_then(|v| crate::store::encode_view(&v).map_err(warn).ok());
    }
}

impl MapService {
    /// Applies one delta. `robot` is the robot the transport names (the URL);
    /// the delta's own robot field must agree with it.
    ///
    /// The whole of it, from the accept path on, runs as a task of its own:
    /// a request dropped half-way (the client hung up, the request timeout)
    /// can neither stop a delta between accepted and stored nor drop one
    /// that arrived whole.
    pub async fn upload(
        &self,
        robot: Option<&str>,
        body: DeltaBody<'_>,
    ) -> Result<UploadReceipt, ServiceError> {
        let started = std::time::Instant::now();
        let service = self.clone();
        let robot = robot.map(str::to_owned);
        let (json, bytes) = match body {
            DeltaBody::Json(b) => (true, b.to_vec()),
            DeltaBody::Protobuf(b) => (false, b.to_vec()),
        };
        let task = self.inner.uploads.spawn(async move {
            let body = if json {
                DeltaBody::Json(&bytes)
            } else {
                DeltaBody::Protobuf(&bytes)
            };
            let result = service.take_in(robot.as_deref(), body).await;
            let metrics = &service.inner.metrics;
            match &result {
                Ok(r) => metrics.accepted(&r.robot, r.bytes, started.elapsed()),
                Err(e) => metrics.rejected(e.code()),
            }
            result
        });
        task.await
            .map_err(|e| ServiceError::Internal(format!("the upload task: {e}")))?
    }

    async fn take_in(
        &self,
        robot: Option<&str>,
        body: DeltaBody<'_>,
    ) -> Result<UploadReceipt, ServiceError> {
        let bytes = body.len();
        let delta = accept_delta(body, robot, &self.inner.rules)?;
        let hash: [u8; 32] = Sha256::digest(
            serde_json::to_vec(&delta).map_err(|e| ServiceError::Internal(e.to_string()))?,
        )
        .into();
        self.spend_rate(&delta.robot)?;
        // A standby's answer names the writer (the lease row read here).
        self.check_writer().await?;
        self.check_writable()?;
        // Decoded here, in the upload's own task (on any core, many at
        // once), not by the writer under the map's lock.
        let (delta, codes) = self.decode(&delta)?;
        let (reply, answer) = oneshot::channel();
        let jobs = self
            .inner
            .jobs
            .lock()
            .ok()
            .and_then(|j| j.clone())
            .ok_or_else(shutting_down)?;
        // The writer applies and stores it, in order with the others.
        jobs.send(Job {
            delta,
            codes,
            hash,
            bytes,
            reply,
        })
        .await
        .map_err(|_| shutting_down())?;
        answer.await.map_err(|_| shutting_down())?
    }

    /// The writer, in two stages that run at once, each on a thread of its
    /// own ([`on_own_thread`]): this one takes the deltas waiting and
    /// applies them to the team map in order, while the committer
    /// ([`Self::commit_loop`]) stores the batches applied before,
    /// all that wait, in one transaction (one fsync for them: group commit),
    /// then answers each delta and announces the changes. Runs until the job
    /// channel closes, then waits for the committer to finish.
    pub(super) async fn write_loop(self, mut jobs: mpsc::Receiver<Job>) {
        let (to_commit, batches) = mpsc::channel(BATCHES_WAITING);
        let committer = on_own_thread(
            "cograph-committer",
            tracing::Instrument::in_current_span(self.clone().commit_loop(batches)),
        );
        let idle = self.inner.config.snapshot_idle_ms;
        loop {
            let next = if idle == 0 {
                jobs.recv().await
            } else {
                match tokio::time::timeout(std::time::Duration::from_millis(idle), jobs.recv())
                    .await
                {
                    Ok(next) => next,
                    Err(_) => {
                        if let Some((generation, w)) = self.save_when_idle().await
                            && to_commit
                                .send(ToCommit::Saved(generation, w))
                                .await
                                .is_err()
                        {
                            break;
                        }
                        continue;
                    }
                }
            };
            let Some(first) = next else {
                break;
            };
            let mut batch = vec![first];
            while batch.len() < MAX_BATCH {
                match jobs.try_recv() {
                    Ok(j) => batch.push(j),
                    Err(_) => break,
                }
            }
            if let Some(b) = self.apply_batch(batch).await
                && to_commit.send(ToCommit::Batch(b)).await.is_err()
            {
                break;
            }
        }
        drop(to_commit);
        if let Err(e) = committer.await {
            tracing::error!("the committer failed: {e}");
        }
    }

    // Applies a batch to the team map; what must be stored, tagged with the
    // map's generation. The write lock is taken for one delta at a time, so
    // a query (or the committer) waits for one delta's merge at most, not a
    // batch's.
    async fn apply_batch(&self, batch: Vec<Job>) -> Option<Batch> {
        let inner = &self.inner;
        let started = std::time::Instant::now();
        let mut locked = std::time::Duration::ZERO;
        let generation = inner.generation.load(Ordering::SeqCst);
        let mut prepared = Vec::with_capacity(batch.len());
        for job in batch {
            let mut state = inner.state.write().await;
            let held = std::time::Instant::now();
            // A failed commit rebuilt the map since this batch began: the
            // batch will be refused whole, so apply no more of it.
            let rebuilt = generation != inner.generation.load(Ordering::SeqCst);
            // Queued before the writes stopped.
            if let Err(e) = self.check_writable() {
                let _ = job.reply.send(Err(e));
                continue;
            }
            if rebuilt {
                let _ = job.reply.send(Err(retry_later()));
                continue;
            }
            match self
                .prepare(&mut state, job.delta, job.codes, job.hash, job.bytes)
                .await
            {
                Ok(Step::Answered(receipt)) => {
                    let _ = job.reply.send(Ok(receipt));
                }
                Ok(Step::Prepared(mut p)) => {
                    // Counted as applied, as the map holds it (a snapshot
                    // saves both as of this delta).
                    state.meta.entry(p.dense.robot.clone()).or_default().record(
                        &inner.codecs,
                        p.bytes as u64,
                        p.dense.codec.as_ref().map(|c| c.id.as_str()),
                        &p.counts,
                    );
                    state.since_snapshot += 1;
                    state.digest = crate::store::digest_step(state.digest, &p.hash);
                    state.since_view = state
                        .since_view
                        .saturating_add(p.event.as_ref().map_or(0, super::timeline::records));
                    let view = super::timeline::view_due(&state);
                    let snapshot = super::snapshot::due(&inner.config, &state);
                    if view {
                        state.since_view = 0;
                    }
                    if snapshot {
                        super::snapshot::taken(&mut state);
                    }
                    if view || snapshot {
                        // Under the read lock: queries go on meanwhile.
                        let state = state.downgrade();
                        if view {
                            p.view = Some(views::map_view(state.team.map(), false));
                        }
                        if snapshot {
                            match super::snapshot::save(&inner.config, &state) {
                                Ok(w) => p.snapshot = Some(w),
                                Err(e) => tracing::warn!("saving the map failed: {e}"),
                            }
                        }
                    }
                    if let Ok(mut pending) = inner.pending.lock() {
                        pending.insert(
                            (p.dense.robot.clone(), p.dense.seq),
                            (p.hash, p.receipt_json.clone()),
                        );
                    }
                    prepared.push((*p, job.reply));
                }
                Err(e) => {
                    drop(state);
                    let e = self.confirm_refusal(e).await;
                    let _ = job.reply.send(Err(e));
                }
            }
            locked += held.elapsed();
        }
        tracing::debug!(
            deltas = prepared.len(),
            locked_ms = locked.as_secs_f64() * 1e3,
            apply_ms = started.elapsed().as_secs_f64() * 1e3,
            "applied"
        );
        (!prepared.is_empty()).then_some(Batch {
            generation,
            prepared,
        })
    }

    // What a failed write says about the service beyond itself: a full disk
    // (writes refused until space returns) or another instance holding the
    // lease (this one stands by). Every write the writer's side makes
    // passes its failure here.
    pub(super) fn note_write_failure(&self, e: &crate::store::StoreError) {
        if e.is_disk_full() {
            self.mark_disk_full(e.to_string());
        }
        if let crate::store::StoreError::Fenced(why) = e {
            self.fenced(why);
        }
    }

    // The committer: stores the applied batches, then answers and announces.
    // Every batch the writer applied while the one before was being stored
    // goes into one transaction (group commit): a commit's fixed cost (its
    // fsync) is shared by all the deltas that waited for it, and a batch of
    // one delta takes no commit of its own.
    async fn commit_loop(self, mut batches: mpsc::Receiver<ToCommit>) {
        let mut waiting = None;
        let mut ahead = None;
        loop {
            let next = match waiting.take() {
                Some(n) => n,
                None => match batches.recv().await {
                    Some(n) => n,
                    None => break,
                },
            };
            match next {
                ToCommit::Batch(mut batch) => {
                    while batch.prepared.len() < MAX_COMMIT {
                        match batches.try_recv() {
                            Ok(ToCommit::Batch(b)) if b.generation == batch.generation => {
                                batch.prepared.extend(b.prepared);
                            }
                            // Stored after this group, in order.
                            Ok(other) => {
                                waiting = Some(other);
                                break;
                            }
                            Err(_) => break,
                        }
                    }
                    self.commit_batch(batch, &mut ahead).await;
                }
                ToCommit::Saved(generation, w) => {
                    self.finish_ahead(&mut ahead).await;
                    self.store_idle_save(generation, &w).await;
                }
            }
        }
        self.finish_ahead(&mut ahead).await;
    }

    // Stores a batch with the steps of the saved maps due (`ahead`: the one
    // being stored a few parts a batch), then answers it.
    async fn commit_batch(&self, batch: Batch, ahead: &mut Option<SaveAhead>) {
        let inner = &self.inner;
        let Batch {
            generation,
            mut prepared,
        } = batch;
        for (p, _) in &mut prepared {
            p.encode_timeline();
        }
        // Applied on top of a batch that failed to store (and so was undone
        // by a rebuild): it must not be stored either.
        let stale = generation != inner.generation.load(Ordering::SeqCst);
        if ahead.as_ref().is_some_and(|a| a.generation != generation) {
            *ahead = None;
        }
        let started = std::time::Instant::now();
        let mut saved = Vec::new();
        let stored = if stale {
            Err(retry_later())
        } else {
            let writes: Vec<DeltaWrite<'_>> = prepared.iter().map(|(p, _)| p.write()).collect();
            let taken: Vec<(usize, &SnapshotWrite)> = prepared
                .iter()
                .enumerate()
                .filter_map(|(i, (p, _))| Some((i, p.snapshot.as_ref()?)))
                .collect();
            let steps = super::snapshot::steps(ahead.as_ref(), &taken);
            saved = steps
                .iter()
                .map(|s| (s.after, s.parts.clone(), s.finish))
                .collect();
            inner.store.write_batch(&writes, &steps).await.map_err(|e| {
                self.note_write_failure(&e);
                ServiceError::from(e)
            })
        };
        tracing::debug!(
            deltas = prepared.len(),
            write_ms = started.elapsed().as_secs_f64() * 1e3,
            "stored"
        );
        if stored.is_ok() {
            inner.metrics.committed(prepared.len());
        }
        let mut state = inner.state.write().await;
        if let Ok(mut pending) = inner.pending.lock() {
            for (p, _) in &prepared {
                pending.remove(&(p.dense.robot.clone(), p.dense.seq));
            }
        }
        let stored = stored.map(|orders| {
            if let Some(&order) = orders.last() {
                state.order = order;
            }
            super::snapshot::after_steps(
                &mut state,
                ahead,
                generation,
                &orders,
                |i| prepared.get_mut(i)?.0.snapshot.take(),
                &saved,
            );
        });
        if let Err(e) = stored {
            // Its parts stored before are deleted when the next save begins.
            *ahead = None;
            if !stale {
                // The map holds this batch (and maybe the next): rebuild it
                // from what is stored, and retire the batches applied since.
                // If that fails too, the map holds deltas the database does
                // not: stop taking writes rather than build on it.
                match super::replay::rebuild(&inner.config, &inner.codecs, &inner.store, None).await
                {
                    Ok(fresh) => *state = fresh,
                    Err(r) => self.stop_writes(format!(
                        "a write failed ({e}) and rebuilding the map from the database \
                         failed too ({r}); the map may hold deltas the database does not. \
                         Restart the service to rebuild it"
                    )),
                }
                inner.generation.fetch_add(1, Ordering::SeqCst);
            }
            for (_, reply) in prepared {
                let _ = reply.send(Err(e.clone()));
            }
            return;
        }
        for (p, reply) in prepared {
            let codec = p.dense.codec.as_ref().map(|c| c.id.as_str());
            for (&len, &n) in &p.counts {
                let tier = inner.codecs.tier_name(codec, len);
                inner
                    .metrics
                    .nodes_received(p.dense.robot.as_str(), &tier, n);
            }
            if let Some(mut event) = p.event {
                state.change_seq += 1;
                event.sequence = state.change_seq;
                // No watcher is not an error.
                let _ = inner.changes.send(event);
            }
            let _ = reply.send(Ok(p.receipt));
        }
    }

    // Checks `delta` (decoded; `codes`: the code each node came as) against
    // the robot's history (including the deltas applied but not yet stored)
    // and applies it to the team map.
    async fn prepare(
        &self,
        state: &mut State,
        delta: GraphDelta,
        codes: Vec<Option<Vec<i8>>>,
        hash: [u8; 32],
        bytes: usize,
    ) -> Result<Step, ServiceError> {
        let inner = &self.inner;
        let last = state
            .team
            .robot(&delta.robot)
            .map_or(0, |r| r.graph().version());
        if delta.seq >= 1 && delta.seq <= last {
            let in_flight = inner
                .pending
                .lock()
                .ok()
                .and_then(|p| p.get(&(delta.robot.clone(), delta.seq)).cloned());
            // Not answered before it is stored: the first copy may yet fail.
            if in_flight.as_ref().is_some_and(|(h, _)| *h == hash) {
                return Err(ServiceError::unavailable(
                    "in_flight",
                    format!(
                        "seq {} is being stored; send it again in a moment",
                        delta.seq
                    ),
                    RETRY_SOON_MS,
                ));
            }
            let stored = match in_flight {
                Some(r) => Some(r),
                None => inner.store.receipt(&delta.robot, delta.seq).await?,
            };
            return match stored {
                Some((h, receipt)) if h == hash => serde_json::from_str(&receipt)
                    .map(Step::Answered)
                    .map_err(|e| ServiceError::Internal(format!("stored receipt: {e}"))),
                _ => Err(ServiceError::Conflict {
                    code: "seq_conflict",
                    field: "seq".into(),
                    message: format!(
                        "seq {} is taken by a different delta; the next is {}",
                        delta.seq,
                        last + 1
                    ),
                }),
            };
        }
        if delta.seq != last + 1 {
            // The graph's own rule and code (409 `seq_gap`), before any work.
            return Err(cograph_core::graph::GraphError::BadSeq {
                expected: last + 1,
                got: delta.seq,
            }
            .into());
        }
        let dense = delta;
        state.team.check(&dense)?;
        let (closed, opened) = edge_changes(state, &dense);
        let ladder = dense.codec.as_ref().and_then(|c| inner.codecs.get(&c.id));
        let anchors = super::codecs::anchors(ladder, &dense.nodes, &codes);
        let outcome = state
            .team
            .apply_anchored(&dense, AlignMode::Search, &anchors)?;
        inner.metrics.decided(&outcome.decisions);
        let receipt = UploadReceipt {
            robot: dense.robot.to_string(),
            version: outcome.version,
            alignment: views::alignment_view(&state.team, &dense.robot)
                .ok_or_else(|| ServiceError::Internal("robot missing after apply".into()))?,
            global_nodes_created: outcome.created,
            global_nodes_merged: outcome.merged,
            bytes,
        };
        let receipt_json =
            serde_json::to_string(&receipt).map_err(|e| ServiceError::Internal(e.to_string()))?;
        let event = views::map_change(state.team.map(), &outcome.changes);
        let counts = tier_counts(codes.iter().map(|c| c.as_deref()));
        Ok(Step::Prepared(Box::new(Prepared {
            dense,
            codes,
            hash,
            bytes,
            receipt,
            receipt_json,
            closed,
            opened,
            decisions: outcome.decisions,
            unchanged: outcome.unchanged,
            event,
            counts,
            snapshot: None,
            view: None,
            map_change: None,
            map_view: None,
        })))
    }

    // Decodes every code with the codec the delta names (the accept path
    // checked that it is known and that every node fits it): the delta with
    // dense features, and per node the code it came as.
    #[allow(clippy::type_complexity)]
    fn decode(
        &self,
        delta: &GraphDelta,
    ) -> Result<(GraphDelta, Vec<Option<Vec<i8>>>), ServiceError> {
        let codec = match &delta.codec {
            None => None,
            Some(tag) => Some(self.inner.codecs.get(&tag.id).ok_or_else(|| {
                ServiceError::Internal(format!("codec {} passed the accept path unknown", tag.id))
            })?),
        };
        super::codecs::decode_delta(codec, delta)
            .map_err(|e| ServiceError::invalid("bad_code", "codec", e.to_string()))
    }
}

/// Runs `work` on a thread of its own, driven by the runtime it is called
/// on (its timers, its spawns); what it returns ends with `work`, or when
/// that runtime shuts down before `work` ends (a test's, say: `work` is
/// then dropped, as a task would be). The writer's two stages run so: each
/// is a queue's one server, and as a task among the runtime's others
/// (uploads' decoding, answers) it waited for a worker behind them at
/// every hand-over (a statement's answer, the map's lock). Without a thread
/// (the system has none to give), `work` runs as a task.
pub(super) fn on_own_thread<F>(name: &str, work: F) -> tokio::task::JoinHandle<()>
where
    F: std::future::Future<Output = ()> + Send + 'static,
{
    let handle = tokio::runtime::Handle::current();
    let (give, take) = std::sync::mpsc::channel::<F>();
    let (done, ended) = oneshot::channel::<()>();
    // Cancelled when the waiter below is dropped: by the runtime's shutdown
    // (its timers would fail `work` next), or once `work` ended.
    let gone = tokio_util::sync::CancellationToken::new();
    let (runtime, cancelled) = (handle.clone(), gone.clone());
    let thread = std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            if let Ok(work) = take.recv() {
                runtime.block_on(async move {
                    tokio::select! {
                        biased;
                        _ = cancelled.cancelled() => {}
                        _ = work => {}
                    }
                });
            }
            let _ = done.send(());
        });
    match thread {
        Ok(_) => {
            // The thread is waiting for it: it cannot have gone.
            let _ = give.send(work);
            let name = name.to_owned();
            // Held by the waiter's future, so dropped with it even unpolled.
            let guard = gone.drop_guard();
            handle.spawn(async move {
                let _guard = guard;
                if ended.await.is_err() {
                    tracing::error!("{name} stopped half-way (a panic)");
                }
            })
        }
        Err(e) => {
            tracing::warn!("no thread for {name} ({e}): it runs as a task");
            handle.spawn(work)
        }
    }
}

// Edges the delta ends (removed, or touching a removed node) and begins
// (added and not already there, or dropped and added again).
fn edge_changes(state: &State, delta: &GraphDelta) -> (Vec<Edge>, Vec<Edge>) {
    let Some(r) = state.team.robot(&delta.robot) else {
        let opened: BTreeSet<Edge> = delta.added_edges.iter().copied().collect();
        return (Vec::new(), opened.into_iter().collect());
    };
    let old = r.graph().edges();
    let removed_nodes: BTreeSet<_> = delta.removed_nodes.iter().copied().collect();
    let mut closed: BTreeSet<Edge> = delta.removed_edges.iter().copied().collect();
    closed.extend(
        old.iter()
            .filter(|e| removed_nodes.contains(&e.low()) || removed_nodes.contains(&e.high())),
    );
    let opened: BTreeSet<Edge> = delta
        .added_edges
        .iter()
        .filter(|e| !old.contains(e) || closed.contains(e))
        .copied()
        .collect();
    (closed.into_iter().collect(), opened.into_iter().collect())
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    // Dropped with the work that holds it: tells the test so.
    struct Dropped(std::sync::mpsc::Sender<()>);

    impl Drop for Dropped {
        fn drop(&mut self) {
            let _ = self.0.send(());
        }
    }

    #[tokio::test]
    async fn work_runs_on_its_named_thread_with_the_runtimes_timers() {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let ran = super::on_own_thread("cograph-test-own", async move {
            tokio::time::sleep(Duration::from_millis(5)).await;
            let _ = tx.send(std::thread::current().name().map(str::to_owned));
        });
        ran.await.unwrap();
        assert_eq!(rx.await.unwrap().as_deref(), Some("cograph-test-own"));
    }

    #[test]
    fn a_runtime_shut_down_drops_the_work_and_ends_its_thread() {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        rt.block_on(async {
            let held = Dropped(tx);
            drop(super::on_own_thread("cograph-test-forever", async move {
                let _held = held;
                std::future::pending::<()>().await;
            }));
        });
        drop(rt);
        rx.recv_timeout(Duration::from_secs(30))
            .expect("the work was dropped with the runtime");
    }
}

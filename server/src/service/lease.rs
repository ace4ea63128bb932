//! Several instances on one PostgreSQL database: the one that holds the
//! writer's lease (`store::Store::take_lease`) applies and stores deltas;
//! every other is a standby. A standby refuses deltas (503 `not_writer`,
//! naming the writer); follows the writer through the database (the stored
//! deltas after the last one its map holds, replayed with their stored
//! decisions, as each batch commits, by LISTEN/NOTIFY, and every third of
//! `lease_ms` besides); serves reads from that map and announces its
//! changes to its watchers (`WatchMap`, `/v1/events`); and tries the lease
//! every third of `lease_ms`: once it has expired, the standby takes it,
//! replays what it has not yet followed, and takes deltas. A writer renews
//! the lease every third of `lease_ms`; one that finds it taken over (it
//! was paused or cut off for longer) refuses deltas from then on and
//! follows as a standby. Whatever either believes, the database fences: a
//! batch is stored only in a transaction that reads the generation its
//! writer took.
//!
//! On SQLite there is no lease: one process owns the file.

use std::sync::atomic::{AtomicI64, Ordering};
use std::time::{Duration, Instant};

use super::{MapService, replay};
use crate::error::ServiceError;
use crate::store::LOAD_CHUNK;

/// This instance's part in the lease.
pub(super) struct Lease {
    /// Who this instance is, as the lease row names it: a random id and
    /// the REST address it serves on.
    pub(super) holder: String,
    /// The generation it holds and writes under; 0 while it is a standby.
    pub(super) generation: AtomicI64,
}

impl Lease {
    /// A lease part for an instance serving REST on `advertise`.
    pub(super) fn new(advertise: &str) -> Self {
        let id: u64 = rand::random();
        Self {
            holder: format!("{id:016x} at {advertise}"),
            generation: AtomicI64::new(0),
        }
    }
}

/// At start, before the map is rebuilt: the lease part of an instance on
/// PostgreSQL (None on SQLite), with the lease taken if it is free, so a
/// writer's map is rebuilt under its own lease.
pub(super) async fn take_at_start(
    store: &crate::store::Store,
    config: &crate::config::ServiceConfig,
) -> Result<Option<Lease>, crate::store::StoreError> {
    if !store.is_postgres() {
        return Ok(None);
    }
    let lease = Lease::new(config.advertise.as_deref().unwrap_or("an unnamed address"));
    match store.take_lease(&lease.holder, config.lease_ms).await? {
        Some(g) => {
            lease.generation.store(g, Ordering::SeqCst);
            tracing::info!(generation = g, "took the writer's lease");
        }
        None => {
            tracing::info!("another instance holds the writer's lease: a standby, following it")
        }
    }
    Ok(Some(lease))
}

impl MapService {
    /// The lease's generation this instance writes under: 0 on a standby,
    /// None on SQLite (no lease).
    fn lease_generation(&self) -> Option<i64> {
        self.inner
            .lease
            .as_ref()
            .map(|l| l.generation.load(Ordering::SeqCst))
    }

    /// Whether this instance is a standby (PostgreSQL: another instance
    /// holds the writer's lease).
    pub fn is_standby(&self) -> bool {
        self.lease_generation() == Some(0)
    }

    /// `Err` (503 `not_writer`, naming the writer) on a standby.
    pub(super) async fn check_writer(&self) -> Result<(), ServiceError> {
        if !self.is_standby() {
            return Ok(());
        }
        let writer = match self.inner.store.lease_holder().await {
            Ok(Some(h)) if h.live => h.holder,
            Ok(_) => "nobody yet (its lease expired; one instance takes it over shortly)".into(),
            Err(e) => format!("unknown ({e})"),
        };
        let ms = self.inner.config.lease_ms;
        Err(ServiceError::unavailable(
            "not_writer",
            format!(
                "this instance is a standby: the writer is {writer}. Send deltas there, or \
                 here again: a standby takes over within {ms} ms of losing the writer"
            ),
            (ms / 2).max(100),
        ))
    }

    /// 503 `not_writer` without naming the writer (where the lease row
    /// cannot be read: under the map's lock).
    pub(super) fn not_writer(&self) -> ServiceError {
        ServiceError::unavailable(
            "not_writer",
            "this instance is a standby: another instance holds the writer's lease",
            (self.inner.config.lease_ms / 2).max(100),
        )
    }

    /// From writer to standby at once, for `why`: a batch was fenced off.
    pub(super) fn fenced(&self, why: &str) {
        if let Some(g) = self.lease_generation().filter(|g| *g > 0) {
            self.step_down(g, why);
        }
    }

    /// Starts the lease's task (PostgreSQL only): renewing it as writer,
    /// following and taking it over as standby, until shutdown.
    pub(super) fn start_lease(&self) {
        if self.inner.lease.is_some() {
            use tracing::Instrument;
            let span = tracing::info_span!("lease", map = %self.map_name());
            tokio::spawn(self.clone().lease_loop().instrument(span));
        }
    }

    async fn lease_loop(self) {
        let ttl = self.inner.config.lease_ms;
        // An interval, not a sleep per turn: commits are heard far more
        // often than a tick, and a sleep made again at each would never end,
        // so a busy writer would never renew its lease.
        let mut ticks = tokio::time::interval(Duration::from_millis((ttl / 3).max(10)));
        ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut closing = self.inner.closing.subscribe();
        let mut renewed = Instant::now();
        // A standby follows as each batch commits, not a tick later; the
        // tick is there for what a lost connection did not hear.
        let mut commits = match self.inner.store.commits().await {
            Ok(c) => Some(c),
            Err(e) => {
                tracing::warn!("not listening for commits (following every tick): {e}");
                None
            }
        };
        loop {
            let closed = async {
                let _ = closing.wait_for(|c| *c).await;
            };
            // Heard by the writer too (its own commits), and dropped: the
            // listener would keep them all otherwise.
            let heard = async {
                match commits.as_mut() {
                    Some(c) => c.next().await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                _ = ticks.tick() => {}
                r = heard => {
                    // Only follow: the lease is tried at the tick, not at
                    // every commit (its row is the writer's fence).
                    let followed = match r {
                        Ok(()) if !self.is_standby() => Ok(()),
                        Ok(()) => self.follow().await.map(drop),
                        Err(e) => {
                            commits = None;
                            Err(e.into())
                        }
                    };
                    if let Err(e) = followed {
                        tracing::warn!("the standby could not follow the writer: {e}");
                    }
                    continue;
                }
                _ = closed => return,
            }
            match self.lease_generation() {
                Some(0) => {
                    if let Err(e) = self.follow_or_take_over().await {
                        tracing::warn!("the standby could not follow the writer: {e}");
                    }
                    renewed = Instant::now();
                }
                Some(g) => match self.inner.store.renew_lease(g, ttl).await {
                    Ok(true) => renewed = Instant::now(),
                    Ok(false) => self.step_down(g, "another instance took it over"),
                    // Unrenewed for a whole lease: another may hold it now.
                    Err(e) if renewed.elapsed() >= Duration::from_millis(ttl) => {
                        self.step_down(g, &format!("it could not be renewed ({e})"))
                    }
                    Err(e) => {
                        tracing::warn!("renewing the writer's lease failed (trying again): {e}")
                    }
                },
                None => return,
            }
        }
    }

    /// A delta the writer's map refused as out of sequence (409) is
    /// refused for good only while this instance still holds the lease: a
    /// writer paused past its lease, that has not noticed the takeover yet,
    /// holds a map behind the new writer's. Then it steps down and the
    /// delta is 503 `not_writer`; every other refusal is as it was.
    pub(super) async fn confirm_refusal(&self, e: ServiceError) -> ServiceError {
        let Some(g) = self.lease_generation().filter(|g| *g > 0) else {
            return e;
        };
        if !matches!(e, ServiceError::Conflict { .. }) {
            return e;
        }
        match self.inner.store.lease_holder().await {
            Ok(Some(now)) if now.generation == g => e,
            Ok(_) => {
                self.step_down(g, "another instance took it over");
                self.not_writer()
            }
            // Not known now: the robot asks again.
            Err(err) => err.into(),
        }
    }

    // From writer to standby: deltas are refused from now on; the batches in
    // flight fail their fence, and their failure rebuilds the map.
    fn step_down(&self, generation: i64, why: &str) {
        if let Some(lease) = &self.inner.lease {
            lease.generation.store(0, Ordering::SeqCst);
        }
        tracing::error!(
            generation,
            "lost the writer's lease: {why}; a standby from now on"
        );
    }

    // A standby's tick: takes the lease if it is free (then catches up and
    // takes deltas), else follows the writer's stored deltas.
    async fn follow_or_take_over(&self) -> Result<(), ServiceError> {
        let Some(lease) = &self.inner.lease else {
            return Ok(());
        };
        let taken = self
            .inner
            .store
            .take_lease(&lease.holder, self.inner.config.lease_ms)
            .await?;
        // Followed to the last stored delta; under a taken lease nothing
        // can be stored after it but by this instance.
        let caught_up = self.follow().await?;
        if let Some(g) = taken {
            tracing::info!(
                generation = g,
                deltas = caught_up,
                "took the writer's lease over; taking deltas"
            );
            lease.generation.store(g, Ordering::SeqCst);
        }
        Ok(())
    }

    // Replays onto the map the stored deltas after the last one it holds;
    // how many.
    async fn follow(&self) -> Result<usize, ServiceError> {
        let inner = &self.inner;
        let after = inner.state.read().await.order;
        let mut history = inner.store.history(LOAD_CHUNK, None, after).await?;
        let mut n = 0;
        while let Some(chunk) = history.next_chunk().await? {
            n += chunk.len();
            let mut state = inner.state.write().await;
            let mut changes = Vec::new();
            replay::replay_into(&mut state, &inner.codecs, chunk, Some(&mut changes))
                .map_err(|e| ServiceError::Internal(e.to_string()))?;
            // Announced as the writer announced them, numbered here.
            for mut change in changes {
                state.change_seq += 1;
                change.sequence = state.change_seq;
                // No watcher is not an error.
                let _ = inner.changes.send(change);
            }
        }
        history.close().await?;
        if n > 0 {
            tracing::debug!(deltas = n, "followed the writer");
        }
        Ok(n)
    }

    /// At a clean stop, once every delta is stored: gives the lease up, so a
    /// standby takes over at once.
    pub(super) async fn release_lease(&self) {
        let Some(g) = self.lease_generation().filter(|g| *g > 0) else {
            return;
        };
        if let Some(lease) = &self.inner.lease {
            lease.generation.store(0, Ordering::SeqCst);
        }
        match self.inner.store.release_lease(g).await {
            Ok(()) => tracing::info!(generation = g, "gave the writer's lease up"),
            // It expires by itself; a standby then takes it.
            Err(e) => tracing::warn!("giving the writer's lease up failed: {e}"),
        }
    }
}

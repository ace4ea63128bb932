//! History retention (`[retention]`): a task that compacts the history
//! every `every_secs` ([`crate::store::Store::compact`]), and the refusal of
//! a look back before the compacted history's base.

use std::time::{Duration, SystemTime};

use super::MapService;
use crate::config::ServiceConfig;
use crate::error::ServiceError;
use crate::store::Store;

/// Why `[retention]` cannot be used (with this store), if it cannot.
pub(super) fn check(config: &ServiceConfig, store: &Store) -> Result<(), String> {
    let r = &config.retention;
    if r.keep_secs == 0 {
        return Ok(());
    }
    if store.is_postgres() {
        return Err(crate::store::NO_RETENTION.into());
    }
    if config.snapshot_every == 0 {
        return Err("[retention] keep_secs needs saved maps (snapshot_every > 0)".into());
    }
    if r.period_secs == 0 || r.every_secs == 0 {
        return Err("[retention] period_secs and every_secs must be positive".into());
    }
    Ok(())
}

/// Saved maps kept this far apart besides the newest `snapshot_keep` (0:
/// none): an eighth of `keep_secs`, so that one older than the kept window
/// is never more than that older, and the base lags it by as much at most.
pub(super) fn snapshot_spacing(config: &ServiceConfig) -> u64 {
    match config.retention.keep_secs {
        0 => 0,
        keep => (keep / 8).max(1),
    }
}

impl MapService {
    /// Starts compaction when retention is on (it ends when the service
    /// begins to shut down).
    pub(super) fn start_retention(&self) {
        let r = self.inner.config.retention.clone();
        if r.keep_secs == 0 {
            return;
        }
        let service = self.clone();
        tokio::spawn(async move {
            let mut closing = service.inner.closing.subscribe();
            let mut tick = tokio::time::interval(Duration::from_secs(r.every_secs));
            tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
            loop {
                tokio::select! {
                    _ = tick.tick() => {}
                    _ = closing.wait_for(|c| *c) => return,
                }
                if let Err(e) = service.compact_once().await {
                    tracing::warn!("compacting the history failed (tried again later): {e}");
                }
            }
        });
    }

    // One compaction: up to the newest saved map older than `keep_secs`.
    async fn compact_once(&self) -> Result<(), ServiceError> {
        let r = &self.inner.config.retention;
        let cutoff = SystemTime::now() - Duration::from_secs(r.keep_secs);
        let cutoff = humantime::format_rfc3339_millis(cutoff).to_string();
        let basis = self.inner.state.read().await.team.basis();
        let started = std::time::Instant::now();
        let Some(done) = self
            .inner
            .store
            .compact(&cutoff, &basis, r.period_secs)
            .await?
        else {
            return Ok(());
        };
        tracing::info!(
            base = done.base,
            deltas = done.deltas,
            versions = done.versions,
            timeline = done.timeline,
            longest_ms = done.longest_ms,
            longest_in = done.longest_in,
            ms = started.elapsed().as_secs_f64() * 1e3,
            "compacted the history"
        );
        Ok(())
    }

    /// A look back's time (`at`, RFC 3339), refused (422 `compacted`) when
    /// it is before the compacted history's base.
    pub(super) async fn look_back(&self, at: &str) -> Result<SystemTime, ServiceError> {
        let t = super::parse_at(at)?;
        self.look_back_at(t).await?;
        Ok(t)
    }

    /// `Err` (422 `compacted`) when `t` is before the compacted history's base.
    pub(super) async fn look_back_at(&self, t: SystemTime) -> Result<(), ServiceError> {
        let Some(base) = self.inner.store.history_base().await? else {
            return Ok(());
        };
        match humantime::parse_rfc3339_weak(&base.received_by) {
            Ok(kept) if t < kept => Err(ServiceError::invalid(
                "compacted",
                "at",
                format!(
                    "the history before {} was compacted ([retention] keeps {} s whole): \
                     ask for a time from then on",
                    base.received_by, self.inner.config.retention.keep_secs
                ),
            )),
            _ => Ok(()),
        }
    }
}

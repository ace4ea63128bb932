//! The change feed: what gRPC `WatchMap` and `GET /v1/events` stream. One
//! implementation, so both transports send the same changes in the same
//! order, and both end a feed whose token is revoked.

use std::time::Duration;

use cograph_core::wire::api::MapChange;
use futures_util::{Stream, StreamExt};
use tokio::sync::broadcast;
use tokio::sync::broadcast::error::RecvError;

use super::{MapService, views};
use crate::auth::Action;
use crate::error::ServiceError;

/// How often a feed's token is checked again, for revocations made outside
/// this process (straight in the database); one made through the service
/// ends its feeds at once. Bounds how long a revoked token still streams.
pub const TOKEN_RECHECK: Duration = Duration::from_secs(2);

impl MapService {
    /// The whole map now, as a snapshot, and a receiver of every later change.
    async fn subscribe(&self) -> (MapChange, broadcast::Receiver<MapChange>) {
        let s = self.inner.state.read().await;
        // Subscribed under the lock, so no change falls between the two.
        let rx = self.inner.changes.subscribe();
        let map = s.team.map();
        let snapshot = MapChange {
            sequence: s.change_seq,
            snapshot: true,
            upserted: map
                .nodes()
                .map(|n| views::map_node(map, n, false))
                .collect(),
            removed: Vec::new(),
            added_edges: map.edges().map(|(a, b)| [a, b]).collect(),
            removed_edges: Vec::new(),
        };
        (snapshot, rx)
    }

    /// Every change to the global map from now on, after a snapshot of it.
    /// A watcher that falls behind gets a fresh snapshot instead of the
    /// changes it missed; the stream ends when the server shuts down.
    pub async fn changes(&self) -> impl Stream<Item = MapChange> + Send + use<> {
        let (snapshot, rx) = self.subscribe().await;
        // State: the receiver, and a snapshot still to send.
        futures_util::stream::unfold(
            (self.clone(), rx, Some(snapshot)),
            |(service, mut rx, pending)| async move {
                if let Some(s) = pending {
                    return Some((s, (service, rx, None)));
                }
                let next = tokio::select! {
                    r = rx.recv() => r,
                    _ = service.closing() => return None,
                };
                match next {
                    Ok(e) => Some((e, (service, rx, None))),
                    Err(RecvError::Lagged(_)) => {
                        let (s, rx) = service.subscribe().await;
                        Some((s, (service, rx, None)))
                    }
                    Err(RecvError::Closed) => None,
                }
            },
        )
    }

    /// [`Self::changes`] for a feed opened with `token`: ends with an
    /// `Unauthenticated` error within [`TOKEN_RECHECK`] of the token's
    /// revocation (at once when revoked through the service).
    pub async fn changes_for(
        &self,
        token: Option<String>,
    ) -> impl Stream<Item = Result<MapChange, ServiceError>> + Send + use<> {
        let (why, told) = tokio::sync::oneshot::channel();
        let until = self.clone().until_revoked(token);
        let revoked = async move {
            if let Some(e) = until.await {
                let _ = why.send(e);
            }
        };
        // The changes until the token is revoked (or the server stops),
        // then the error if it was revoked.
        self.changes()
            .await
            .map(Ok)
            .take_until(revoked)
            .chain(futures_util::stream::once(told).filter_map(|e| async move { e.ok().map(Err) }))
    }

    // Resolves with why once `token` may no longer read, or with None when
    // the server shuts down first. A failed check (the database busy) is
    // not a revocation: the feed goes on and is checked again.
    async fn until_revoked(self, token: Option<String>) -> Option<ServiceError> {
        if !self.config().auth {
            self.closing().await;
            return None;
        }
        let mut changed = self.inner.deployment.tokens.subscribe();
        loop {
            tokio::select! {
                _ = changed.changed() => {}
                _ = tokio::time::sleep(TOKEN_RECHECK) => {}
                _ = self.closing() => return None,
            }
            if let Err(e @ (ServiceError::Unauthenticated(_) | ServiceError::Forbidden(_))) =
                self.authorize(token.as_deref(), Action::Read).await
            {
                return Some(e);
            }
        }
    }

    /// Tells the change feeds that a token was revoked, so they check theirs.
    pub(crate) fn tokens_changed(&self) {
        self.inner.deployment.tokens.send_modify(|n| *n += 1);
    }

    /// Resolves once [`Self::begin_shutdown`] was called.
    pub async fn closing(&self) {
        let mut rx = self.inner.closing.subscribe();
        let _ = rx.wait_for(|c| *c).await;
    }
}

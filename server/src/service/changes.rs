//! The change feed: what gRPC `WatchMap` and `GET /v1/events` stream. One
//! implementation, so both transports send the same changes in the same order.

use cograph_core::wire::api::MapChange;
use futures_util::Stream;
use tokio::sync::broadcast;
use tokio::sync::broadcast::error::RecvError;

use super::{MapService, views};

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
            upserted: map.nodes().map(|n| views::map_node(n, false)).collect(),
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

    /// Resolves once [`Self::begin_shutdown`] was called.
    pub async fn closing(&self) {
        let mut rx = self.inner.closing.subscribe();
        let _ = rx.wait_for(|c| *c).await;
    }
}

//! The ANN index beside the team map: the task that makes it follow the map
//! (`[ann] follow_ms`), and the rule of when a query takes its candidates.
//!
//! The index is derived state, never stored: a restart, or the rebuild after
//! a failed write, gives a new map whose rows the follower reads again (only
//! rows whose codes differ are inserted), and until the first follow is done
//! every query scans every row.

use std::sync::Arc;
use std::time::Duration;

use cograph_core::merge::MapQuery;
use cograph_core::vector::normalize;

use super::MapService;
use crate::error::ServiceError;

impl MapService {
    /// Starts the follower when the index is on (it ends when the service
    /// begins to shut down).
    pub(super) fn start_ann(&self) {
        let Some(ann) = self.inner.ann.clone() else {
            return;
        };
        let every = Duration::from_millis(self.inner.config.ann.follow_ms);
        let min_nodes = self.inner.config.ann.min_nodes;
        let service = self.clone();
        tokio::spawn(async move {
            let mut closing = service.inner.closing.subscribe();
            loop {
                tokio::select! {
                    _ = closing.wait_for(|c| *c) => break,
                    _ = tokio::time::sleep(every) => {}
                }
                let rows = {
                    let s = service.inner.state.read().await;
                    // Below the size the index is used at, it is not built.
                    if s.team.map().len() < min_nodes && ann.is_empty() {
                        continue;
                    }
                    s.team.map().query_rows()
                };
                let ann = ann.clone();
                let started = std::time::Instant::now();
                match tokio::task::spawn_blocking(move || {
                    let stats = ann.follow(&rows);
                    (stats, ann.len(), ann.lists())
                })
                .await
                {
                    Ok((stats, live, lists)) => {
                        if stats.rebuilt {
                            tracing::info!(
                                nodes = live,
                                lists,
                                seconds = started.elapsed().as_secs_f64(),
                                "ANN index built"
                            );
                        }
                        service.inner.metrics.ann_followed(live, lists);
                    }
                    Err(e) => {
                        tracing::error!("the ANN index follower failed: {e}");
                        break;
                    }
                }
            }
        });
    }

    /// Restricts `q` to the index's candidates when it should use them: the
    /// index is on and built, the map is large enough, and the query asks
    /// for no exact ranking and no filter the index does not know.
    pub(super) async fn propose(&self, q: &mut MapQuery, exact: bool) -> Result<(), ServiceError> {
        let Some(ann) = &self.inner.ann else {
            return Ok(());
        };
        if exact || q.robot.is_some() || q.near.is_some() || ann.is_empty() {
            return Ok(());
        }
        if self.inner.state.read().await.team.map().len() < self.inner.config.ann.min_nodes {
            return Ok(());
        }
        let mut e = q.embedding.clone();
        normalize(&mut e);
        let (ann, k) = (Arc::clone(ann), q.k);
        let candidates = tokio::task::spawn_blocking(move || ann.candidates(&e, k))
            .await
            .map_err(|e| ServiceError::Internal(format!("ANN search: {e}")))?;
        q.only = Some(candidates);
        self.inner.metrics.ann_queried();
        Ok(())
    }
}

//! One delta, from request bytes to a stored version: parse, check against
//! the robot's history (retry, conflict, gap), decode codes, validate, merge,
//! store in one transaction, answer.

use std::collections::BTreeSet;

use cograph_core::graph::{Edge, Feature, GraphDelta, RobotName};
use cograph_core::merge::AlignMode;
use cograph_core::wire::api::UploadReceipt;
use cograph_core::wire::{DecodeLimits, JsonDelta, decode_delta};
use sha2::{Digest, Sha256};

use cograph_core::wire::api::MapChange;

use super::{MapService, State, views};
use crate::error::ServiceError;
use crate::store::DeltaWrite;

/// A delta as it arrives.
#[derive(Clone, Copy, Debug)]
pub enum DeltaBody<'a> {
    /// The JSON delta.
    Json(&'a [u8]),
    /// The protobuf `cograph.v1.GraphDelta`.
    Protobuf(&'a [u8]),
}

impl DeltaBody<'_> {
    fn len(&self) -> usize {
        match self {
            Self::Json(b) | Self::Protobuf(b) => b.len(),
        }
    }
}

impl MapService {
    /// Applies one delta. `robot` is the robot the transport names (the URL);
    /// the delta's own robot field must agree with it.
    pub async fn upload(
        &self,
        robot: Option<&str>,
        body: DeltaBody<'_>,
    ) -> Result<UploadReceipt, ServiceError> {
        let started = std::time::Instant::now();
        let result = self.take_in(robot, body).await;
        let metrics = &self.inner.metrics;
        match &result {
            Ok(r) => metrics.accepted(&r.robot, r.bytes, started.elapsed()),
            Err(e) => metrics.rejected(e.code()),
        }
        result
    }

    async fn take_in(
        &self,
        robot: Option<&str>,
        body: DeltaBody<'_>,
    ) -> Result<UploadReceipt, ServiceError> {
        let inner = &self.inner;
        let limit = inner.config.body_limit;
        let bytes = body.len();
        if bytes > limit {
            return Err(ServiceError::TooLarge { limit, got: bytes });
        }
        let robot = robot.map(RobotName::new).transpose()?;
        let delta = self.parse(robot.clone(), body)?;
        if let Some(r) = &robot
            && *r != delta.robot
        {
            return Err(ServiceError::invalid(
                "wrong_robot",
                "robot",
                format!("the delta is for {}, the URL names {r}", delta.robot),
            ));
        }
        let hash: [u8; 32] = Sha256::digest(
            serde_json::to_vec(&delta).map_err(|e| ServiceError::Internal(e.to_string()))?,
        )
        .into();
        self.spend_rate(&delta.robot)?;
        // From here the delta is applied to the map and stored as one step.
        // It runs as its own task, so a request dropped half-way (the client
        // hung up, a timeout) cannot leave the map and the database apart.
        let this = self.clone();
        self.inner
            .ingests
            .spawn(async move { this.commit(delta, hash, bytes).await })
            .await
            .map_err(|e| ServiceError::Internal(format!("ingest task: {e}")))?
    }

    // Checks `delta` against the robot's history, applies it to the team map
    // and stores it, under the write lock.
    async fn commit(
        &self,
        delta: GraphDelta,
        hash: [u8; 32],
        bytes: usize,
    ) -> Result<UploadReceipt, ServiceError> {
        let inner = &self.inner;
        let mut state = inner.state.write().await;
        let last = state
            .team
            .robot(&delta.robot)
            .map_or(0, |r| r.graph().version());
        if delta.seq >= 1 && delta.seq <= last {
            return match inner.store.receipt(&delta.robot, delta.seq).await? {
                Some((h, receipt)) if h == hash => serde_json::from_str(&receipt)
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
            return Err(ServiceError::Conflict {
                code: "seq_gap",
                field: "seq".into(),
                message: format!("expected {}, got {}", last + 1, delta.seq),
            });
        }
        let (dense, codes) = self.decode(&delta)?;
        state.team.check(&dense)?;
        let (closed, opened) = edge_changes(&state, &dense);
        let outcome = state.team.apply(&dense, AlignMode::Search)?;
        inner.metrics.decided(&outcome.decisions);
        let receipt = {
            UploadReceipt {
                robot: dense.robot.to_string(),
                version: outcome.version,
                alignment: views::alignment_view(&state.team, &dense.robot)
                    .ok_or_else(|| ServiceError::Internal("robot missing after apply".into()))?,
                global_nodes_created: outcome.created,
                global_nodes_merged: outcome.merged,
                bytes,
            }
        };
        let receipt_json =
            serde_json::to_string(&receipt).map_err(|e| ServiceError::Internal(e.to_string()))?;
        let write = DeltaWrite {
            delta: &dense,
            codes: &codes,
            content_hash: hash,
            bytes,
            receipt: receipt_json,
            closed_edges: &closed,
            opened_edges: &opened,
            decisions: &outcome.decisions,
        };
        if let Err(e) = inner.store.write(&write).await {
            // The map already holds the delta: rebuild it from what is stored.
            match super::rebuild(&inner.config, &inner.codecs, &inner.store).await {
                Ok(fresh) => *state = fresh,
                Err(r) => tracing::error!("rebuilding after a failed write: {r}"),
            }
            return Err(e.into());
        }
        let meta = state.meta.entry(dense.robot.clone()).or_default();
        meta.bytes_received += bytes as u64;
        if let Some(c) = &dense.codec {
            meta.codec = Some(c.id.clone());
        }
        if !outcome.changes.is_empty() {
            state.change_seq += 1;
            let map = state.team.map();
            let event = MapChange {
                sequence: state.change_seq,
                snapshot: false,
                upserted: outcome
                    .changes
                    .upserted
                    .iter()
                    .filter_map(|id| map.node(*id))
                    .map(|n| views::map_node(n, false))
                    .collect(),
                removed: outcome.changes.removed.iter().copied().collect(),
                added_edges: outcome
                    .changes
                    .added_edges
                    .iter()
                    .map(|&(a, b)| [a, b])
                    .collect(),
                removed_edges: outcome
                    .changes
                    .removed_edges
                    .iter()
                    .map(|&(a, b)| [a, b])
                    .collect(),
            };
            // No watcher is not an error.
            let _ = inner.changes.send(event);
        }
        Ok(receipt)
    }

    fn parse(
        &self,
        robot: Option<RobotName>,
        body: DeltaBody<'_>,
    ) -> Result<GraphDelta, ServiceError> {
        let inner = &self.inner;
        let delta = match body {
            DeltaBody::Json(b) => {
                let json: JsonDelta =
                    serde_json::from_slice(b).map_err(|e| ServiceError::Malformed {
                        field: "body".into(),
                        message: format!("not a JSON delta: {e}"),
                    })?;
                if json.nodes.len() > inner.config.max_nodes_per_delta {
                    return Err(ServiceError::invalid(
                        "too_large",
                        "nodes",
                        format!(
                            "{} nodes, more than the limit of {}",
                            json.nodes.len(),
                            inner.config.max_nodes_per_delta
                        ),
                    ));
                }
                if let (Some(r), Some(j)) = (&robot, &json.robot)
                    && r.as_str() != j
                {
                    return Err(ServiceError::invalid(
                        "wrong_robot",
                        "robot",
                        format!("the delta is for {j}, the URL names {r}"),
                    ));
                }
                json.into_delta_with(robot, |id| inner.codecs.get(id).map(|c| c.fingerprint()))?
            }
            DeltaBody::Protobuf(b) => {
                let limits = DecodeLimits {
                    max_nodes: inner.config.max_nodes_per_delta,
                    ..DecodeLimits::default()
                };
                decode_delta(b, &inner.vocabulary, &limits)?
            }
        };
        Ok(delta)
    }

    // Checks the codec and dimensions, then decodes every code: the delta
    // with dense features, and per node the code it came as.
    #[allow(clippy::type_complexity)]
    fn decode(
        &self,
        delta: &GraphDelta,
    ) -> Result<(GraphDelta, Vec<Option<Vec<i8>>>), ServiceError> {
        let codec = match &delta.codec {
            None => None,
            Some(tag) => {
                let c = self.inner.codecs.get(&tag.id).ok_or_else(|| {
                    ServiceError::invalid(
                        "unknown_codec",
                        "codec",
                        format!(
                            "{:?} is not a codec of this service ({})",
                            tag.id,
                            self.inner.codecs.ids().join(", ")
                        ),
                    )
                })?;
                if c.fingerprint() != tag.fingerprint {
                    return Err(ServiceError::invalid(
                        "unknown_codec",
                        "codec",
                        format!(
                            "{} with fingerprint {:08x}: this service's {} is {:08x}",
                            tag.id,
                            tag.fingerprint,
                            tag.id,
                            c.fingerprint()
                        ),
                    ));
                }
                Some(c)
            }
        };
        let dim = self.feature_dim();
        delta.validate(Some(dim), codec.map(|c| c.code_len()))?;
        let mut dense = delta.clone();
        let mut codes = Vec::with_capacity(delta.nodes.len());
        let coded: Vec<usize> = (0..delta.nodes.len())
            .filter(|&i| matches!(delta.nodes[i].feature, Feature::Code(_)))
            .collect();
        if let (Some(c), false) = (codec, coded.is_empty()) {
            let flat: Vec<i8> = coded
                .iter()
                .flat_map(|&i| match &delta.nodes[i].feature {
                    Feature::Code(code) => code.clone(),
                    Feature::Dense(_) => Vec::new(),
                })
                .collect();
            let decoded = c
                .decode_batch(c.tag(), &flat, coded.len())
                .map_err(|e| ServiceError::invalid("bad_code", "codec", e.to_string()))?;
            for (k, &i) in coded.iter().enumerate() {
                dense.nodes[i].feature = Feature::Dense(decoded[k * dim..(k + 1) * dim].to_vec());
            }
        }
        for n in &delta.nodes {
            codes.push(match &n.feature {
                Feature::Code(c) => Some(c.clone()),
                Feature::Dense(_) => None,
            });
        }
        Ok((dense, codes))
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

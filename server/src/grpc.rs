//! The gRPC API (tonic, `cograph.v1.MapService`): a thin layer over
//! [`MapService`] that converts the JSON model to protobuf messages.

use std::pin::Pin;

use cograph_core::wire::api::{
    AlignmentState, AlignmentView, MapChange, MapNodeView, MemberView, Near, QueryRequest,
};
use cograph_proto::v1 as pb;
use cograph_proto::v1::map_service_server::{self, MapServiceServer};
use futures_util::{Stream, StreamExt};
use prost::Message;
use tonic::{Request, Response, Status};

use crate::auth::Action;
use crate::error::ServiceError;
use crate::service::{DeltaBody, MapService};

/// The gRPC status of each error.
pub fn status_of(e: &ServiceError) -> tonic::Code {
    use tonic::Code;
    match e {
        ServiceError::Malformed { .. } | ServiceError::Invalid { .. } => Code::InvalidArgument,
        ServiceError::Conflict { .. } => Code::FailedPrecondition,
        ServiceError::TooLarge { .. } => Code::ResourceExhausted,
        ServiceError::UnsupportedMedia(_) => Code::InvalidArgument,
        ServiceError::NotFound(_) => Code::NotFound,
        ServiceError::Unauthenticated(_) => Code::Unauthenticated,
        ServiceError::Forbidden(_) => Code::PermissionDenied,
        ServiceError::RateLimited { .. } => Code::ResourceExhausted,
        ServiceError::Timeout(_) => Code::DeadlineExceeded,
        ServiceError::Unavailable { .. } => Code::Unavailable,
        ServiceError::NotImplemented(_) => Code::Unimplemented,
        ServiceError::Internal(_) => Code::Internal,
    }
}

impl From<ServiceError> for Status {
    fn from(e: ServiceError) -> Self {
        // The JSON error body rides along in the details, so gRPC clients get
        // the same code and field as REST clients.
        e.log();
        let details = serde_json::to_vec(&e.body()).unwrap_or_default();
        let mut status = Status::with_details(status_of(&e), e.to_string(), details.into());
        if let Some(seconds) = e.retry_after_seconds() {
            status.metadata_mut().insert("retry-after", seconds.into());
        }
        status
    }
}

/// The tonic service over `service`, with the message limit set to the body limit.
pub fn server(service: MapService) -> MapServiceServer<GrpcMapService> {
    let limit = service.config().body_limit;
    MapServiceServer::new(GrpcMapService { service }).max_decoding_message_size(limit)
}

/// The layer that answers requests tonic could not decode as the service
/// answers every other bad input: an undecodable message is
/// INVALID_ARGUMENT with the `malformed` body (tonic says INTERNAL), one over
/// the limit is RESOURCE_EXHAUSTED with `too_large` (tonic says
/// OUT_OF_RANGE). Both happen before a handler runs, so only a layer sees them.
pub fn decode_errors_layer(
    limit: usize,
) -> tower::util::MapResponseLayer<impl Fn(GrpcResponse) -> GrpcResponse + Clone> {
    tower::util::MapResponseLayer::new(move |r: GrpcResponse| {
        match Status::from_header_map(r.headers()).and_then(|s| decode_error(&s, limit)) {
            Some(e) => Status::from(e).into_http(),
            None => r,
        }
    })
}

/// A response of the gRPC server.
pub type GrpcResponse = axum::http::Response<tonic::body::Body>;

// The service's error for a status tonic's decoder made, if it is one.
fn decode_error(s: &Status, limit: usize) -> Option<ServiceError> {
    let message = s.message();
    match s.code() {
        tonic::Code::Internal if message.starts_with("failed to decode Protobuf message") => {
            Some(ServiceError::Malformed {
                field: "body".into(),
                message: format!("not a cograph.v1 message: {message}"),
            })
        }
        tonic::Code::OutOfRange if message.contains("decoded message length too large") => {
            // "...: found N bytes, the limit is: M bytes"
            let got = message
                .split("found ")
                .nth(1)
                .and_then(|r| r.split(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or(limit + 1);
            Some(ServiceError::TooLarge { limit, got })
        }
        _ => None,
    }
}

/// `cograph.v1.MapService` implemented by [`MapService`].
#[derive(Clone)]
pub struct GrpcMapService {
    service: MapService,
}

fn alignment(a: AlignmentView) -> pb::Alignment {
    pb::Alignment {
        state: match a.state {
            AlignmentState::Aligned => pb::alignment::State::Aligned,
            AlignmentState::Pending => pb::alignment::State::Pending,
        } as i32,
        yaw: a.yaw,
        translation: a.translation.map(|t| t.to_vec()).unwrap_or_default(),
        matched_pairs: a.matched_pairs as u32,
        inliers: a.inliers as u32,
        runner_up: a.runner_up as u32,
        pending_group: a.pending_group,
        conflicts: a.conflicts as u32,
        last_decision: a.last_decision,
    }
}

fn members(m: Vec<MemberView>) -> Vec<pb::Member> {
    m.into_iter()
        .map(|m| pb::Member {
            robot: m.robot,
            node: m.node,
        })
        .collect()
}

fn global_node(n: MapNodeView) -> pb::GlobalNode {
    pb::GlobalNode {
        id: n.id,
        position: n.position.to_vec(),
        size: n.size.to_vec(),
        label: n.label,
        members: members(n.members),
        feature: n.feature.unwrap_or_default(),
    }
}

fn pairs<T: Into<u64> + Copy>(edges: &[[T; 2]]) -> Vec<pb::NodePair> {
    edges
        .iter()
        .map(|e| pb::NodePair {
            a: e[0].into(),
            b: e[1].into(),
        })
        .collect()
}

fn change(e: MapChange) -> pb::MapChange {
    pb::MapChange {
        sequence: e.sequence,
        snapshot: e.snapshot,
        upserted: e.upserted.into_iter().map(global_node).collect(),
        removed: e.removed,
        added_edges: pairs(&e.added_edges),
        removed_edges: pairs(&e.removed_edges),
    }
}

// The bearer token in a request's `authorization` metadata.
fn bearer<T>(request: &Request<T>) -> Option<String> {
    let value = request.metadata().get("authorization")?.to_str().ok()?;
    crate::auth::bearer(value).map(str::to_owned)
}

/// The metadata key that names an `UploadDelta`'s map (every other
/// request has a `map` field).
pub const MAP_METADATA: &str = "cograph-map";

impl GrpcMapService {
    // The service of map `map` (empty: `default`).
    async fn in_map(&self, map: &str) -> Result<MapService, Status> {
        Ok(match map {
            "" => self.service.clone(),
            m => self.service.map_named(m).await?,
        })
    }

    // The service of the request's map, once its token may read there.
    async fn read<T>(&self, request: &Request<T>, map: &str) -> Result<MapService, Status> {
        let token = bearer(request);
        let s = self.in_map(map).await?;
        s.authorize(token.as_deref(), Action::Read).await?;
        Ok(s)
    }
}

type ChangeStream = Pin<Box<dyn Stream<Item = Result<pb::MapChange, Status>> + Send>>;

#[tonic::async_trait]
impl map_service_server::MapService for GrpcMapService {
    async fn upload_delta(
        &self,
        request: Request<pb::GraphDelta>,
    ) -> Result<Response<pb::UploadReply>, Status> {
        let token = bearer(&request);
        let map = match request.metadata().get(MAP_METADATA) {
            None => "",
            Some(v) => v.to_str().map_err(|_| {
                Status::from(ServiceError::invalid(
                    "bad_map",
                    MAP_METADATA,
                    "not a map name",
                ))
            })?,
        };
        let service = self.in_map(map).await?;
        service
            .authorize(token.as_deref(), Action::Upload(&request.get_ref().robot))
            .await?;
        // The core decoder owns every check of the wire form, so hand it the bytes.
        let bytes = request.into_inner().encode_to_vec();
        let r = service.upload(None, DeltaBody::Protobuf(&bytes)).await?;
        Ok(Response::new(pb::UploadReply {
            robot: r.robot,
            version: r.version,
            alignment: Some(alignment(r.alignment)),
            global_nodes_created: r.global_nodes_created as u32,
            global_nodes_merged: r.global_nodes_merged as u32,
            bytes: r.bytes as u64,
        }))
    }

    async fn list_robots(
        &self,
        request: Request<pb::ListRobotsRequest>,
    ) -> Result<Response<pb::ListRobotsReply>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let list = s.robots().await;
        Ok(Response::new(pb::ListRobotsReply {
            robots: list
                .robots
                .into_iter()
                .map(|r| pb::RobotSummary {
                    robot: r.robot,
                    version: r.version,
                    alignment: Some(alignment(r.alignment)),
                    nodes: r.nodes as u32,
                    edges: r.edges as u32,
                    bytes_received: r.bytes_received,
                    codec: r.codec,
                })
                .collect(),
        }))
    }

    async fn get_alignment_history(
        &self,
        request: Request<pb::GetAlignmentHistoryRequest>,
    ) -> Result<Response<pb::AlignmentHistory>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let h = s.alignment_history(&request.into_inner().robot).await?;
        Ok(Response::new(pb::AlignmentHistory {
            robot: h.robot,
            alignments: h
                .alignments
                .into_iter()
                .map(|a| pb::AlignmentRecord {
                    robot_version: a.robot_version,
                    kind: a.kind,
                    via: a.via,
                    yaw: a.yaw,
                    translation: a.translation.to_vec(),
                    matched_pairs: a.matched_pairs as u32,
                    inliers: a.inliers as u32,
                    runner_up: a.runner_up as u32,
                    decided_at: a.decided_at,
                    conflicts: a.conflicts as u32,
                })
                .collect(),
        }))
    }

    async fn get_robot_graph(
        &self,
        request: Request<pb::GetRobotGraphRequest>,
    ) -> Result<Response<pb::RobotGraph>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let q = request.into_inner();
        let g = s.robot_graph(&q.robot, q.version).await?;
        Ok(Response::new(pb::RobotGraph {
            robot: g.robot,
            version: g.version,
            nodes: g
                .nodes
                .into_iter()
                .map(|n| pb::RobotNode {
                    id: n.id,
                    position: n.position.to_vec(),
                    size: n.size.to_vec(),
                    label: n.label,
                    feature: n.feature.unwrap_or_default(),
                    code: n.code.unwrap_or_default(),
                })
                .collect(),
            edges: pairs(&g.edges),
        }))
    }

    async fn get_map_history(
        &self,
        request: Request<pb::GetMapHistoryRequest>,
    ) -> Result<Response<pb::MapHistory>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let h = s.map_history().await?;
        Ok(Response::new(pb::MapHistory {
            changes: h
                .changes
                .into_iter()
                .map(|c| pb::MapHistoryEntry {
                    at: c.at,
                    robot: c.robot,
                    seq: c.seq,
                })
                .collect(),
        }))
    }

    async fn get_global_map(
        &self,
        request: Request<pb::GetGlobalMapRequest>,
    ) -> Result<Response<pb::GlobalMap>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let r = request.into_inner();
        let m = match &r.at {
            Some(at) => s.map_at(at, r.features).await?,
            None => s.map(r.features).await,
        };
        Ok(Response::new(pb::GlobalMap {
            edges: pairs(&m.edges),
            nodes: m.nodes.into_iter().map(global_node).collect(),
        }))
    }

    async fn query(
        &self,
        request: Request<pb::QueryRequest>,
    ) -> Result<Response<pb::QueryReply>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let q = request.into_inner();
        let near = match q.near {
            None => None,
            Some(n) => {
                let center: [f32; 3] = n.center.as_slice().try_into().map_err(|_| {
                    Status::from(ServiceError::invalid(
                        "bad_near",
                        "near.center",
                        "needs 3 numbers",
                    ))
                })?;
                Some(Near {
                    center,
                    radius: n.radius,
                })
            }
        };
        let r = s
            .query(QueryRequest {
                embedding: q.embedding,
                text: q.text,
                at: q.at,
                k: q.k.map_or(5, |k| k as usize),
                robot: q.robot,
                near,
                exact: q.exact,
            })
            .await?;
        Ok(Response::new(pb::QueryReply {
            results: r
                .results
                .into_iter()
                .map(|h| pb::QueryResult {
                    node: h.node,
                    score: h.score,
                    label: h.label,
                    position: h.position.to_vec(),
                    size: h.size.to_vec(),
                    members: members(h.members),
                })
                .collect(),
        }))
    }

    type WatchMapStream = ChangeStream;

    async fn watch_map(
        &self,
        request: Request<pb::WatchMapRequest>,
    ) -> Result<Response<Self::WatchMapStream>, Status> {
        let s = self.read(&request, &request.get_ref().map).await?;
        let stream = s
            .changes_for(bearer(&request))
            .await
            .map(|c| c.map(change).map_err(Status::from));
        Ok(Response::new(Box::pin(stream)))
    }
}

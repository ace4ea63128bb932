//! [`GrpcClient`]: the gRPC `cograph.v1.MapService` (the `grpc` feature).

use cograph_proto::v1 as pb;
use cograph_proto::v1::map_service_client::MapServiceClient;
use prost::Message;

use crate::{ClientError, retry_transient};

/// Puts the bearer token, if any, in every gRPC request's metadata.
#[derive(Clone, Debug)]
struct BearerInterceptor(Option<tonic::metadata::AsciiMetadataValue>);

impl tonic::service::Interceptor for BearerInterceptor {
    fn call(
        &mut self,
        mut request: tonic::Request<()>,
    ) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            request.metadata_mut().insert("authorization", v.clone());
        }
        Ok(request)
    }
}

type GrpcChannel =
    tonic::service::interceptor::InterceptedService<tonic::transport::Channel, BearerInterceptor>;

/// A gRPC client of one service.
#[derive(Clone, Debug)]
pub struct GrpcClient {
    inner: MapServiceClient<GrpcChannel>,
    // The map every call is for (empty: `default`).
    map: String,
}

impl GrpcClient {
    /// Connects to `url` (`http://127.0.0.1:50051`).
    pub async fn connect(url: impl Into<String>) -> Result<Self, ClientError> {
        Self::connect_with_token(url, None).await
    }

    /// Connects to `url`, sending `token` (when given) with every call.
    pub async fn connect_with_token(
        url: impl Into<String>,
        token: Option<&str>,
    ) -> Result<Self, ClientError> {
        let token = token
            .map(|t| format!("Bearer {t}").parse())
            .transpose()
            .map_err(|_| ClientError::BadToken)?;
        let channel = tonic::transport::Endpoint::from_shared(url.into())?
            .connect()
            .await?;
        Ok(Self {
            inner: MapServiceClient::with_interceptor(channel, BearerInterceptor(token)),
            map: String::new(),
        })
    }

    /// The same client, for map `map` (each request's `map`, and an
    /// upload's `cograph-map` metadata).
    pub fn in_map(mut self, map: &str) -> Self {
        self.map = map.to_owned();
        self
    }

    /// Uploads a protobuf delta, sent again while the service answers
    /// UNAVAILABLE (as [`Client::push_bytes`]).
    pub async fn upload(&mut self, bytes: &[u8]) -> Result<pb::UploadReply, ClientError> {
        let delta = pb::GraphDelta::decode(bytes)?;
        let inner = &self.inner;
        let map: Option<tonic::metadata::AsciiMetadataValue> = match self.map.as_str() {
            "" => None,
            m => Some(m.parse().map_err(|_| ClientError::BadMap(m.to_owned()))?),
        };
        retry_transient(|| {
            let mut c = inner.clone();
            let mut request = tonic::Request::new(delta.clone());
            if let Some(m) = &map {
                request.metadata_mut().insert("cograph-map", m.clone());
            }
            async move { Ok(c.upload_delta(request).await?.into_inner()) }
        })
        .await
    }

    /// Every robot.
    pub async fn robots(&mut self) -> Result<pb::ListRobotsReply, ClientError> {
        Ok(self
            .inner
            .list_robots(pb::ListRobotsRequest {
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }

    /// The global map.
    pub async fn map(&mut self, features: bool) -> Result<pb::GlobalMap, ClientError> {
        Ok(self
            .inner
            .get_global_map(pb::GetGlobalMapRequest {
                features,
                at: None,
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }

    /// A robot's graph.
    pub async fn robot_graph(
        &mut self,
        robot: &str,
        version: Option<u64>,
    ) -> Result<pb::RobotGraph, ClientError> {
        Ok(self
            .inner
            .get_robot_graph(pb::GetRobotGraphRequest {
                robot: robot.into(),
                version,
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }

    /// The global map as it was at `at` (RFC 3339).
    pub async fn map_at(&mut self, at: &str) -> Result<pb::GlobalMap, ClientError> {
        Ok(self
            .inner
            .get_global_map(pb::GetGlobalMapRequest {
                features: false,
                at: Some(at.into()),
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }

    /// Every recorded change to the global map, oldest first.
    pub async fn map_history(&mut self) -> Result<pb::MapHistory, ClientError> {
        Ok(self
            .inner
            .get_map_history(pb::GetMapHistoryRequest {
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }

    /// Every alignment decision about `robot`, oldest first.
    pub async fn alignments(&mut self, robot: &str) -> Result<pb::AlignmentHistory, ClientError> {
        Ok(self
            .inner
            .get_alignment_history(pb::GetAlignmentHistoryRequest {
                robot: robot.into(),
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }

    /// A ranked query (in the client's map unless `q` names one).
    pub async fn query(&mut self, mut q: pb::QueryRequest) -> Result<pb::QueryReply, ClientError> {
        if q.map.is_empty() {
            q.map.clone_from(&self.map);
        }
        Ok(self.inner.query(q).await?.into_inner())
    }

    /// The map now, then its changes.
    pub async fn watch(&mut self) -> Result<tonic::Streaming<pb::MapChange>, ClientError> {
        Ok(self
            .inner
            .watch_map(pb::WatchMapRequest {
                map: self.map.clone(),
            })
            .await?
            .into_inner())
    }
}

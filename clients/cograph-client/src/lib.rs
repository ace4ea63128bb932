//! Rust client of the cograph map service.
//!
//! - [`Client`]: the REST API, returning the JSON model of
//!   [`cograph_core::wire::api`]; [`Client::events`] the change feed
//!   (`events.rs`).
//! - [`GrpcClient`]: the gRPC `cograph.v1.MapService`, for planners that
//!   want the change stream ([`GrpcClient::watch`]); with the `grpc`
//!   feature (on by default), so that a robot's REST-only build carries no
//!   gRPC stack.

mod events;
#[cfg(feature = "grpc")]
mod grpc;
#[cfg(feature = "grpc")]
pub use grpc::GrpcClient;

use cograph_core::wire::api::{
    AlignmentHistory, BackupInfo, ErrorBody, MapHistory, MapInfo, MapList, MapRequest, MapView,
    QueryRequest, QueryResponse, RobotGraphView, RobotList, ServiceInfo, TokenCreated, TokenList,
    TokenRequest, UploadReceipt,
};
use cograph_core::wire::{JsonDelta, MapName};
use serde::de::DeserializeOwned;

/// The forms of the global map [`Client::export`] fetches.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapFormat {
    /// cograph's JSON (`MapView`), features included.
    Json,
    /// Spark-DSG node-link JSON, for Hydra's tools and `spark_dsg`.
    SparkDsg,
}

impl MapFormat {
    /// The `format` parameter of `GET /v1/map`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Json => "json",
            Self::SparkDsg => "spark-dsg",
        }
    }
}

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The request did not get an HTTP answer (connection refused, timeout).
    #[error("request failed: {0}")]
    Transport(#[from] reqwest::Error),
    /// The service answered with an error body.
    #[error("{status}: {}{}", body.error.field.as_deref().map(|f| format!("{f}: ")).unwrap_or_default(), body.error.message)]
    Api {
        /// HTTP status.
        status: u16,
        /// The error body.
        body: ErrorBody,
        /// The `Retry-After` the service sent (429, 503).
        retry_after: Option<std::time::Duration>,
    },
    /// The service answered with something that is not the API's JSON.
    #[error("{status}: unexpected answer: {text}")]
    Unexpected {
        /// HTTP status.
        status: u16,
        /// The body.
        text: String,
    },
    /// The token has characters a header cannot carry.
    #[error("the token is not a valid header value")]
    BadToken,
    /// The map's name has characters gRPC metadata cannot carry.
    #[error("{0:?} is not a map name")]
    BadMap(String),
    /// A gRPC call failed.
    #[cfg(feature = "grpc")]
    #[error("grpc: {0}")]
    Grpc(#[from] tonic::Status),
    /// The gRPC channel could not connect.
    #[cfg(feature = "grpc")]
    #[error("grpc connect: {0}")]
    Connect(#[from] tonic::transport::Error),
    /// Bytes given as a protobuf delta are not one.
    #[error("not a protobuf delta: {0}")]
    Protobuf(#[from] prost::DecodeError),
    /// What arrived could not be written out (a backup's file).
    #[error("writing: {0}")]
    Write(std::io::Error),
}

impl ClientError {
    /// The HTTP status, for an error the service answered.
    pub fn status(&self) -> Option<u16> {
        match self {
            Self::Api { status, .. } | Self::Unexpected { status, .. } => Some(*status),
            _ => None,
        }
    }

    /// Whether sending the same request again may succeed: no answer at
    /// all, a timeout, too many requests, or a server-side failure. A
    /// refused delta (4xx) is not: it would be refused again.
    pub fn is_retryable(&self) -> bool {
        match self {
            Self::Transport(_) => true,
            Self::Api { status, .. } | Self::Unexpected { status, .. } => {
                matches!(status, 408 | 429) || *status >= 500
            }
            #[cfg(feature = "grpc")]
            Self::Grpc(s) => matches!(
                s.code(),
                tonic::Code::Unavailable
                    | tonic::Code::ResourceExhausted
                    | tonic::Code::DeadlineExceeded
            ),
            #[cfg(feature = "grpc")]
            Self::Connect(_) => true,
            Self::Protobuf(_) | Self::BadToken | Self::BadMap(_) | Self::Write(_) => false,
        }
    }

    /// Whether the service said to send the request again later: 503 /
    /// UNAVAILABLE (a copy of the delta still being stored, shutting down)
    /// or 429 / RESOURCE_EXHAUSTED with a `Retry-After`. Uploads are
    /// retried on these by [`Client`] and [`GrpcClient`] themselves. Not
    /// `writes_stopped`: that one waits for an operator's restart.
    pub fn is_transient(&self) -> bool {
        if self.code().as_deref() == Some("writes_stopped") {
            return false;
        }
        let unavailable = match self {
            Self::Api { status, .. } | Self::Unexpected { status, .. } => *status == 503,
            #[cfg(feature = "grpc")]
            Self::Grpc(s) => s.code() == tonic::Code::Unavailable,
            _ => false,
        };
        unavailable || self.retry_after().is_some()
    }

    /// When the service said to try again (`Retry-After`, in REST headers
    /// or gRPC metadata).
    pub fn retry_after(&self) -> Option<std::time::Duration> {
        match self {
            Self::Api { retry_after, .. } => *retry_after,
            #[cfg(feature = "grpc")]
            Self::Grpc(s) => s
                .metadata()
                .get("retry-after")
                .and_then(|v| v.to_str().ok()?.trim().parse().ok())
                .map(std::time::Duration::from_secs),
            _ => None,
        }
    }

    /// The stable error code the service sent (REST body or gRPC details).
    pub fn code(&self) -> Option<String> {
        match self {
            Self::Api { body, .. } => Some(body.error.code.clone()),
            #[cfg(feature = "grpc")]
            Self::Grpc(s) => serde_json::from_slice::<ErrorBody>(s.details())
                .ok()
                .map(|b| b.error.code),
            _ => None,
        }
    }

    /// The error body, for an error the service answered.
    pub fn body(&self) -> Option<&ErrorBody> {
        match self {
            Self::Api { body, .. } => Some(body),
            _ => None,
        }
    }
}

/// Most times an upload is sent again after a transient refusal.
pub const UPLOAD_RETRIES: usize = 8;

// Runs `attempt` until it succeeds, fails for good, or was refused
// transiently UPLOAD_RETRIES times; waits as the service said (Retry-After,
// capped at 10 s), else 0.2 s doubling.
pub(crate) async fn retry_transient<T, F, Fut>(mut attempt: F) -> Result<T, ClientError>
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Result<T, ClientError>>,
{
    let mut fallback = std::time::Duration::from_millis(200);
    let mut tries = 0;
    loop {
        match attempt().await {
            Err(e) if e.is_transient() && tries < UPLOAD_RETRIES => {
                tries += 1;
                let wait = e
                    .retry_after()
                    .unwrap_or(fallback)
                    .min(std::time::Duration::from_secs(10));
                fallback *= 2;
                tokio::time::sleep(wait).await;
            }
            other => return other,
        }
    }
}

/// A REST client of one service.
#[derive(Clone, Debug)]
pub struct Client {
    http: reqwest::Client,
    base: String,
    // Where the map's routes are: `/v1` (the map `default`) or
    // `/v1/maps/{map}`.
    map_routes: String,
}

impl Client {
    /// A client of the service at `base` (`http://127.0.0.1:8080`).
    pub fn new(base: impl Into<String>) -> Self {
        Self {
            http: reqwest::Client::new(),
            base: base.into().trim_end_matches('/').to_owned(),
            map_routes: "/v1".into(),
        }
    }

    /// A client that sends `token` (when given) as `Authorization: Bearer`.
    pub fn with_token(base: impl Into<String>, token: Option<&str>) -> Result<Self, ClientError> {
        let mut headers = reqwest::header::HeaderMap::new();
        if let Some(t) = token {
            let mut value: reqwest::header::HeaderValue = format!("Bearer {t}")
                .parse()
                .map_err(|_| ClientError::BadToken)?;
            value.set_sensitive(true);
            headers.insert(reqwest::header::AUTHORIZATION, value);
        }
        let http = reqwest::Client::builder()
            .default_headers(headers)
            .build()?;
        Ok(Self {
            http,
            base: base.into().trim_end_matches('/').to_owned(),
            map_routes: "/v1".into(),
        })
    }

    /// The same client, for map `map` (`/v1/maps/{map}/…`; `default`: the
    /// routes under `/v1`, as without it).
    pub fn in_map(mut self, map: &str) -> Self {
        self.map_routes = if map == MapName::DEFAULT {
            "/v1".into()
        } else {
            format!("/v1/maps/{map}")
        };
        self
    }

    /// The service's address.
    pub fn base(&self) -> &str {
        &self.base
    }

    async fn answer<T: DeserializeOwned>(r: reqwest::Response) -> Result<T, ClientError> {
        let status = r.status().as_u16();
        let retry_after = r
            .headers()
            .get(reqwest::header::RETRY_AFTER)
            .and_then(|v| v.to_str().ok()?.trim().parse().ok())
            .map(std::time::Duration::from_secs);
        let text = r.text().await?;
        if (200..300).contains(&status) {
            return serde_json::from_str(&text)
                .map_err(|_| ClientError::Unexpected { status, text });
        }
        match serde_json::from_str::<ErrorBody>(&text) {
            Ok(body) => Err(ClientError::Api {
                status,
                body,
                retry_after,
            }),
            Err(_) => Err(ClientError::Unexpected { status, text }),
        }
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    // A route of the client's map: `path` after `/v1` or `/v1/maps/{map}`.
    fn map_url(&self, path: &str) -> String {
        format!("{}{}{path}", self.base, self.map_routes)
    }

    /// Uploads a JSON delta for `robot`.
    pub async fn push_json(
        &self,
        robot: &str,
        delta: &JsonDelta,
    ) -> Result<UploadReceipt, ClientError> {
        let body = serde_json::to_vec(delta).map_err(|e| ClientError::Unexpected {
            status: 0,
            text: e.to_string(),
        })?;
        self.push_bytes(robot, "application/json", body).await
    }

    /// Uploads a protobuf delta (`cogctl encode`'s output) for `robot`.
    pub async fn push_protobuf(
        &self,
        robot: &str,
        bytes: Vec<u8>,
    ) -> Result<UploadReceipt, ClientError> {
        self.push_bytes(robot, "application/x-protobuf", bytes)
            .await
    }

    /// Uploads a body of `content_type` as it is (tests use it for bad
    /// bodies). Sent again, as the service says, while it answers that the
    /// refusal is transient ([`ClientError::is_transient`]); a delta is
    /// idempotent, so a copy that did land gets its stored answer.
    pub async fn push_bytes(
        &self,
        robot: &str,
        content_type: &str,
        body: Vec<u8>,
    ) -> Result<UploadReceipt, ClientError> {
        let url = self.map_url(&format!("/robots/{robot}/deltas"));
        retry_transient(|| async {
            let r = self
                .http
                .post(&url)
                .header(reqwest::header::CONTENT_TYPE, content_type)
                .body(body.clone())
                .send()
                .await?;
            Self::answer(r).await
        })
        .await
    }

    /// Every map of the deployment (`GET /v1/maps`).
    pub async fn maps(&self) -> Result<MapList, ClientError> {
        Self::answer(self.http.get(self.url("/v1/maps")).send().await?).await
    }

    /// Makes map `map` (`PUT /v1/maps/{map}`, admin), or answers it as it is.
    pub async fn create_map(&self, map: &str, req: &MapRequest) -> Result<MapInfo, ClientError> {
        let url = self.url(&format!("/v1/maps/{map}"));
        Self::answer(self.http.put(url).json(req).send().await?).await
    }

    /// Writes a consistent copy of the service's database (`GET /v1/backup`,
    /// admin) into `out`, as it arrives; what the copy holds.
    pub async fn backup(
        &self,
        out: &mut (impl tokio::io::AsyncWrite + Unpin),
    ) -> Result<BackupInfo, ClientError> {
        use tokio::io::AsyncWriteExt;
        let mut r = self.http.get(self.map_url("/backup")).send().await?;
        if !r.status().is_success() {
            return Self::answer(r).await;
        }
        let header = |name: &str| {
            r.headers()
                .get(name)
                .and_then(|v| v.to_str().ok())
                .map(str::to_owned)
        };
        let mut info = BackupInfo {
            bytes: 0,
            deltas: header(BackupInfo::DELTAS_HEADER)
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
            last_order: header(BackupInfo::LAST_ORDER_HEADER).and_then(|v| v.parse().ok()),
            last_received_at: header(BackupInfo::LAST_RECEIVED_HEADER),
        };
        let expected = r.content_length();
        while let Some(chunk) = r.chunk().await? {
            out.write_all(&chunk).await.map_err(ClientError::Write)?;
            info.bytes += chunk.len() as u64;
        }
        out.flush().await.map_err(ClientError::Write)?;
        if expected.is_some_and(|n| n != info.bytes) {
            return Err(ClientError::Unexpected {
                status: 200,
                text: format!(
                    "the backup ended after {} of {} bytes",
                    info.bytes,
                    expected.unwrap_or(0)
                ),
            });
        }
        Ok(info)
    }

    /// Every robot.
    pub async fn robots(&self) -> Result<RobotList, ClientError> {
        Self::answer(self.http.get(self.map_url("/robots")).send().await?).await
    }

    /// A robot's graph at `version` (default the latest).
    pub async fn robot_graph(
        &self,
        robot: &str,
        version: Option<u64>,
    ) -> Result<RobotGraphView, ClientError> {
        let mut req = self
            .http
            .get(self.map_url(&format!("/robots/{robot}/graph")));
        if let Some(v) = version {
            req = req.query(&[("version", v)]);
        }
        Self::answer(req.send().await?).await
    }

    /// Every alignment decision about `robot`, oldest first.
    pub async fn alignments(&self, robot: &str) -> Result<AlignmentHistory, ClientError> {
        let url = self.map_url(&format!("/robots/{robot}/alignments"));
        Self::answer(self.http.get(url).send().await?).await
    }

    /// The global map as it was at `at` (RFC 3339).
    pub async fn map_at(&self, at: &str, features: bool) -> Result<MapView, ClientError> {
        let req = self
            .http
            .get(self.map_url("/map"))
            .query(&[("features", features.to_string().as_str()), ("at", at)]);
        Self::answer(req.send().await?).await
    }

    /// Every recorded change to the global map (one per stored delta),
    /// oldest first.
    pub async fn map_history(&self) -> Result<MapHistory, ClientError> {
        Self::answer(self.http.get(self.map_url("/map/history")).send().await?).await
    }

    /// The global map, with features when asked.
    pub async fn map(&self, features: bool) -> Result<MapView, ClientError> {
        let req = self
            .http
            .get(self.map_url("/map"))
            .query(&[("features", features)]);
        Self::answer(req.send().await?).await
    }

    /// The global map (features included), now or as it was at `at`, in
    /// `format`: a file for other tools.
    pub async fn export(
        &self,
        format: MapFormat,
        at: Option<&str>,
    ) -> Result<serde_json::Value, ClientError> {
        let mut params = vec![("format", format.as_str()), ("features", "true")];
        if let Some(at) = at {
            params.push(("at", at));
        }
        let req = self.http.get(self.map_url("/map")).query(&params);
        Self::answer(req.send().await?).await
    }

    /// Makes a token (an admin token's call); the answer holds its secret.
    pub async fn create_token(&self, req: &TokenRequest) -> Result<TokenCreated, ClientError> {
        Self::answer(
            self.http
                .post(self.url("/v1/tokens"))
                .json(req)
                .send()
                .await?,
        )
        .await
    }

    /// Every token, without secrets (admin).
    pub async fn tokens(&self) -> Result<TokenList, ClientError> {
        Self::answer(self.http.get(self.url("/v1/tokens")).send().await?).await
    }

    /// Revokes token `id` (admin).
    pub async fn revoke_token(&self, id: &str) -> Result<(), ClientError> {
        let r = self
            .http
            .delete(self.url(&format!("/v1/tokens/{id}")))
            .send()
            .await?;
        if r.status().is_success() {
            return Ok(());
        }
        Self::answer::<serde_json::Value>(r).await.map(|_| ())
    }

    /// A ranked query.
    pub async fn query(&self, q: &QueryRequest) -> Result<QueryResponse, ClientError> {
        Self::answer(
            self.http
                .post(self.map_url("/query"))
                .json(q)
                .send()
                .await?,
        )
        .await
    }

    /// The service's dimensions, codecs and thresholds.
    pub async fn info(&self) -> Result<ServiceInfo, ClientError> {
        Self::answer(self.http.get(self.map_url("/info")).send().await?).await
    }

    /// The Prometheus metrics text of `/metrics`.
    pub async fn metrics(&self) -> Result<String, ClientError> {
        let r = self.http.get(self.url("/metrics")).send().await?;
        let status = r.status().as_u16();
        let text = r.text().await?;
        if status == 200 {
            Ok(text)
        } else {
            Err(ClientError::Unexpected { status, text })
        }
    }

    /// Whether the service answers its health check.
    pub async fn healthy(&self) -> bool {
        matches!(self.http.get(self.url("/healthz")).send().await, Ok(r) if r.status().is_success())
    }
}

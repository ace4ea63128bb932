//! The REST API (axum): a thin layer that turns requests into
//! [`MapService`] calls and [`ServiceError`]s into JSON error bodies.
//!
//! Every route is registered through utoipa's [`OpenApiRouter`], from the
//! handler's `#[utoipa::path]`, so the OpenAPI document at `/openapi.json`
//! (browsable at `/docs`) lists exactly the routes that are served.

use std::convert::Infallible;

use axum::Json;
use axum::Router;
use axum::body::Body;
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use cograph_core::graph::RobotName;
use cograph_core::wire::api::{
    AlignmentHistory, BackupInfo, ErrorBody, MapChange, MapHistory, MapInfo, MapList, MapRequest,
    MapView, QueryRequest, QueryResponse, RobotGraphView, RobotList, ServiceInfo, TokenCreated,
    TokenList, TokenRequest, UploadReceipt,
};
use cograph_core::wire::{JsonDelta, MapName};
use futures_util::{Stream, StreamExt};
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

use crate::auth::Action;
use crate::error::ServiceError;
use crate::service::{DeltaBody, MapService};
use crate::web;

/// The bearer token of a request: `Authorization: Bearer TOKEN`. A token in
/// the URL would end up in logs and browser history, so only the event feed
/// takes one there ([`StreamToken`]).
pub struct BearerToken(pub Option<String>);

fn header_token(parts: &axum::http::request::Parts) -> Option<String> {
    parts
        .headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(crate::auth::bearer)
        .map(str::to_owned)
}

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for BearerToken {
    type Rejection = Infallible;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _: &S,
    ) -> Result<Self, Infallible> {
        Ok(Self(header_token(parts)))
    }
}

/// The token of `GET /v1/events`: the `Authorization` header, or the
/// `access_token` query parameter, for a browser's EventSource, which
/// cannot set headers.
pub struct StreamToken(pub Option<String>);

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for StreamToken {
    type Rejection = Infallible;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _: &S,
    ) -> Result<Self, Infallible> {
        let query = || {
            parts.uri.query().and_then(|q| {
                q.split('&')
                    .find_map(|kv| kv.strip_prefix("access_token="))
                    .map(str::to_owned)
            })
        };
        Ok(Self(header_token(parts).or_else(query)))
    }
}

/// The HTTP status of each error.
pub fn status_of(e: &ServiceError) -> StatusCode {
    match e {
        ServiceError::Malformed { .. } => StatusCode::BAD_REQUEST,
        ServiceError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
        ServiceError::Conflict { .. } => StatusCode::CONFLICT,
        ServiceError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        ServiceError::UnsupportedMedia(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ServiceError::NotFound(_) => StatusCode::NOT_FOUND,
        ServiceError::Unauthenticated(_) => StatusCode::UNAUTHORIZED,
        ServiceError::Forbidden(_) => StatusCode::FORBIDDEN,
        ServiceError::RateLimited { .. } => StatusCode::TOO_MANY_REQUESTS,
        ServiceError::Timeout(_) => StatusCode::REQUEST_TIMEOUT,
        ServiceError::Unavailable { .. } => StatusCode::SERVICE_UNAVAILABLE,
        ServiceError::NotImplemented(_) => StatusCode::NOT_IMPLEMENTED,
        ServiceError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

impl IntoResponse for ServiceError {
    fn into_response(self) -> Response {
        self.log();
        let mut response = (status_of(&self), Json(self.body())).into_response();
        let headers = response.headers_mut();
        if let Some(seconds) = self.retry_after_seconds() {
            headers.insert(header::RETRY_AFTER, seconds.into());
        }
        if let Self::TooLarge { .. } = &self {
            // The rest of the body was not read: the connection cannot carry
            // another request, so say so rather than let a client reuse it.
            headers.insert(
                header::CONNECTION,
                axum::http::HeaderValue::from_static("close"),
            );
        }
        if let Self::Unauthenticated(_) = &self {
            headers.insert(
                header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer"),
            );
        }
        response
    }
}

// The routes of one map, served under `/v1` (the map `default`) and
// under `/v1/maps/{map}`, each registered with its OpenAPI operation.
fn map_routes() -> OpenApiRouter<MapService> {
    OpenApiRouter::new()
        .routes(routes!(info))
        .routes(routes!(robots))
        .routes(routes!(upload))
        .routes(routes!(robot_graph))
        .routes(routes!(alignment_history))
        .routes(routes!(map))
        .routes(routes!(map_history))
        .routes(routes!(events))
        .routes(routes!(query))
        .routes(routes!(backup))
}

// Every route, each registered with its OpenAPI operation.
fn routes() -> OpenApiRouter<MapService> {
    OpenApiRouter::with_openapi(crate::openapi::head())
        .routes(routes!(healthz))
        .routes(routes!(metrics))
        .routes(routes!(list_maps))
        .routes(routes!(create_map))
        .routes(routes!(create_token, list_tokens))
        .routes(routes!(revoke_token))
        .routes(routes!(web::page))
        .routes(routes!(web::asset))
        .nest("/v1", map_routes())
        .nest(MAP_PREFIX, map_routes())
}

/// Where the routes of a map besides `default` are: `/v1/maps/{map}/…`.
pub const MAP_PREFIX: &str = "/v1/maps/{map}";

/// The map a request is for: the `{map}` of `/v1/maps/{map}/…`, or
/// `default` for the routes under `/v1` alone. 404 for a map not made,
/// 422 for a name no map can have.
pub struct InMap(pub MapService);

impl axum::extract::FromRequestParts<MapService> for InMap {
    type Rejection = ServiceError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        service: &MapService,
    ) -> Result<Self, ServiceError> {
        let params = axum::extract::RawPathParams::from_request_parts(parts, service)
            .await
            .map_err(|e| ServiceError::Malformed {
                field: "path".into(),
                message: e.body_text(),
            })?;
        match params.iter().find(|(k, _)| *k == "map") {
            Some((_, map)) => Ok(Self(service.map_named(map).await?)),
            None => Ok(Self(service.clone())),
        }
    }
}

/// The robot of a route's path (beside the map, when it names one).
#[derive(Deserialize)]
struct RobotPath {
    robot: String,
}

/// The OpenAPI document of a service with auth on or off (what
/// `/openapi.json` serves).
pub fn document(auth: bool) -> serde_json::Value {
    let (_, doc) = routes().split_for_parts();
    crate::openapi::complete(doc, auth)
}

/// The routes and the OpenAPI document that describes them.
pub fn api(service: MapService) -> (Router, serde_json::Value) {
    let auth = service.config().auth;
    let (router, doc) = routes().with_state(service).split_for_parts();
    (router, crate::openapi::complete(doc, auth))
}

/// The routes over `service`, with `/openapi.json` and its Swagger UI at
/// `/docs`, each request bounded by the configured timeout.
pub fn router(service: MapService) -> Router {
    let timeout = std::time::Duration::from_millis(service.config().request_timeout_ms);
    let (router, doc) = api(service);
    router
        .merge(SwaggerUi::new("/docs").external_url_unchecked("/openapi.json", doc))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn(
            move |req: axum::extract::Request, next: axum::middleware::Next| async move {
                match tokio::time::timeout(timeout, next.run(req)).await {
                    Ok(response) => response,
                    Err(_) => ServiceError::Timeout(timeout.as_millis() as u64).into_response(),
                }
            },
        ))
}

/// Health: 200 while the service takes writes; 503 with why once it
/// stopped (the map and the database may differ) or while the disk is full.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses(
        (status = 200, description = "The service is up", body = String, content_type = "text/plain"),
        (status = 503, description = "Writes stopped, or the disk is full (`disk_full`), and why", body = ErrorBody)
    ))]
async fn healthz(State(s): State<MapService>) -> Result<&'static str, ServiceError> {
    s.health()?;
    Ok("ok\n")
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses((status = 200, description = "Prometheus text exposition format", body = String,
        content_type = "text/plain; version=0.0.4")))]
async fn metrics(
    State(s): State<MapService>,
    BearerToken(token): BearerToken,
) -> Result<Response, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        s.metrics().await,
    )
        .into_response())
}

async fn not_found() -> ServiceError {
    ServiceError::NotFound("route".into())
}

// A route that exists, asked with a method it does not take: the JSON error
// body of every other error (axum adds the `Allow` header). Not a
// `ServiceError`: methods are HTTP's, the service has none.
async fn method_not_allowed(method: axum::http::Method) -> Response {
    let body = ErrorBody {
        error: cograph_core::wire::api::ErrorDetail {
            code: "method_not_allowed".into(),
            field: None,
            message: format!("this route does not take {method}"),
        },
    };
    (StatusCode::METHOD_NOT_ALLOWED, Json(body)).into_response()
}

/// The media type of the Spark-DSG node-link JSON (`GET /v1/map?format=spark-dsg`).
pub const SPARK_DSG_MEDIA_TYPE: &str = "application/vnd.spark-dsg+json";

/// Feature dimension, codecs, merge thresholds, limits.
#[utoipa::path(get, path = "/info", tag = "service",
    responses((status = 200, description = "Dimension, codecs, thresholds, limits", body = ServiceInfo)))]
async fn info(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
) -> Result<Json<ServiceInfo>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    Ok(Json(s.info()))
}

/// Every robot: version, alignment, nodes, edges, bytes received, codec.
#[utoipa::path(get, path = "/robots", tag = "robots",
    responses((status = 200, description = "Every robot", body = RobotList)))]
async fn robots(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
) -> Result<Json<RobotList>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    Ok(Json(s.robots().await))
}

/// Upload one delta of a robot's graph, as JSON or protobuf (`cograph.v1.GraphDelta`).
#[utoipa::path(post, path = "/robots/{robot}/deltas", tag = "robots",
    params(("robot" = RobotName, Path, description = "The robot's name")),
    request_body(content(
        (JsonDelta = "application/json"),
        (Vec<u8> = "application/x-protobuf")
    )),
    responses(
        (status = 200, description = "Stored and merged", body = UploadReceipt),
        (status = 400, description = "Not parseable", body = ErrorBody),
        (status = 409, description = "Out of sequence, or a different delta under a stored seq", body = ErrorBody),
        (status = 413, description = "Body over the limit", body = ErrorBody),
        (status = 415, description = "Neither JSON nor protobuf", body = ErrorBody),
        (status = 422, description = "Parsed but invalid, or a bad robot name", body = ErrorBody),
        (status = 429, description = "The robot sends faster than `max_deltas_per_second`; `Retry-After` says when to send again", body = ErrorBody),
        (status = 503, description = "Not now: a copy of this delta is still being stored, the service is shutting down, the disk is full (`disk_full`), or writes stopped (`/healthz` says why); `Retry-After` says when to send again", body = ErrorBody)
    ))]
async fn upload(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
    Path(RobotPath { robot }): Path<RobotPath>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<UploadReceipt>, ServiceError> {
    s.authorize(token.as_deref(), Action::Upload(&robot))
        .await?;
    let limit = s.config().body_limit;
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<usize>().ok());
    if let Some(n) = declared
        && n > limit
    {
        return Err(ServiceError::TooLarge { limit, got: n });
    }
    let content_type = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("application/json")
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    let bytes = axum::body::to_bytes(body, limit)
        .await
        .map_err(|_| ServiceError::TooLarge {
            limit,
            got: limit + 1,
        })?;
    let body = match content_type.as_str() {
        "application/json" => DeltaBody::Json(&bytes),
        "application/x-protobuf" | "application/protobuf" => DeltaBody::Protobuf(&bytes),
        other => return Err(ServiceError::UnsupportedMedia(other.into())),
    };
    Ok(Json(s.upload(Some(&robot), body).await?))
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
struct GraphParams {
    /// The version to show (default: the latest).
    version: Option<u64>,
}

fn bad_query(e: QueryRejection) -> ServiceError {
    ServiceError::Malformed {
        field: "query".into(),
        message: e.body_text(),
    }
}

/// A robot's graph at a version, in its own frame.
#[utoipa::path(get, path = "/robots/{robot}/graph", tag = "robots",
    params(("robot" = RobotName, Path, description = "The robot's name"), GraphParams),
    responses(
        (status = 200, description = "The robot's graph at that version", body = RobotGraphView),
        (status = 404, description = "No such robot or version", body = ErrorBody),
        (status = 422, description = "`compacted`: a version the history retention did not keep", body = ErrorBody)
    ))]
async fn robot_graph(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
    Path(RobotPath { robot }): Path<RobotPath>,
    params: Result<Query<GraphParams>, QueryRejection>,
) -> Result<Json<RobotGraphView>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    let Query(p) = params.map_err(bad_query)?;
    Ok(Json(s.robot_graph(&robot, p.version).await?))
}

/// Every alignment decision about a robot, oldest first.
#[utoipa::path(get, path = "/robots/{robot}/alignments", tag = "robots",
    params(("robot" = RobotName, Path, description = "The robot's name")),
    responses(
        (status = 200, description = "Every decision, oldest first", body = AlignmentHistory),
        (status = 404, description = "No such robot", body = ErrorBody)
    ))]
async fn alignment_history(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
    Path(RobotPath { robot }): Path<RobotPath>,
) -> Result<Json<AlignmentHistory>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    Ok(Json(s.alignment_history(&robot).await?))
}

/// The forms `GET /v1/map` writes.
#[derive(Clone, Copy, Debug, Default, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
enum MapFormat {
    /// cograph's own JSON ([`MapView`]).
    #[default]
    Json,
    /// Spark-DSG node-link JSON, as Hydra's tools and `spark_dsg` load it.
    SparkDsg,
}

#[derive(Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
struct MapParams {
    /// Include each node's feature (always included in `spark-dsg`).
    #[serde(default)]
    features: bool,
    /// RFC 3339: the map as it was then.
    at: Option<String>,
    /// `json` (default) or `spark-dsg`.
    #[serde(default)]
    #[param(inline)]
    format: MapFormat,
}

/// The global map: nodes with their members, edges; with `at`, as it was then.
#[utoipa::path(get, path = "/map", tag = "map",
    params(MapParams),
    responses(
        (status = 200, description = "The global map", content(
            (MapView = "application/json"),
            (serde_json::Value = "application/vnd.spark-dsg+json")
        )),
        (status = 400, description = "Bad parameters", body = ErrorBody),
        (status = 422, description = "`at` is not an RFC 3339 time, or is before the history \
            retention's base (`compacted`)", body = ErrorBody)
    ))]
async fn map(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
    params: Result<Query<MapParams>, QueryRejection>,
) -> Result<Response, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    let Query(p) = params.map_err(bad_query)?;
    Ok(match p.format {
        MapFormat::SparkDsg => (
            [(header::CONTENT_TYPE, SPARK_DSG_MEDIA_TYPE)],
            Json(s.spark_dsg(p.at.as_deref()).await?),
        )
            .into_response(),
        MapFormat::Json => {
            let map = match &p.at {
                Some(at) => s.map_at(at, p.features).await?,
                None => s.map(p.features).await,
            };
            Json(map).into_response()
        }
    })
}

/// Every recorded change to the global map (one per stored delta), oldest
/// first: when each was received, for `GET /v1/map?at=`.
#[utoipa::path(get, path = "/map/history", tag = "map",
    responses((status = 200, description = "The recorded changes, oldest first", body = MapHistory)))]
async fn map_history(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
) -> Result<Json<MapHistory>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    Ok(Json(s.map_history().await?))
}

/// Server-sent events: a `change` event per change to the global map, the
/// first one a snapshot of the whole map (the same feed as gRPC `WatchMap`).
/// When its token is revoked the feed sends a `revoked` event (an ErrorBody)
/// and ends.
#[utoipa::path(get, path = "/events", tag = "map",
    responses((status = 200, description = "`event: change`, `data:` a MapChange as JSON",
        body = MapChange, content_type = "text/event-stream")))]
async fn events(
    InMap(s): InMap,
    StreamToken(token): StreamToken,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    let stream = s.changes_for(token).await.map(|c| {
        // Plain data; serialising it cannot fail.
        Ok(match c {
            Ok(c) => Event::default()
                .event("change")
                .data(serde_json::to_string(&c).unwrap_or_default()),
            // The token was revoked: say so, then the feed ends.
            Err(e) => Event::default()
                .event("revoked")
                .data(serde_json::to_string(&e.body()).unwrap_or_default()),
        })
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// Rank the map's nodes against words or an embedding.
#[utoipa::path(post, path = "/query", tag = "map",
    request_body = QueryRequest,
    responses(
        (status = 200, description = "Ranked nodes, best first", body = QueryResponse),
        (status = 400, description = "Not parseable", body = ErrorBody),
        (status = 404, description = "The `robot` to filter by is not known", body = ErrorBody),
        (status = 422, description = "Invalid, or a text query without a text model", body = ErrorBody)
    ))]
async fn query(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
    body: Result<Json<QueryRequest>, JsonRejection>,
) -> Result<Json<QueryResponse>, ServiceError> {
    s.authorize(token.as_deref(), Action::Read).await?;
    let Json(q) = body.map_err(json_error)?;
    Ok(Json(s.query(q).await?))
}

/// A consistent copy of the database (admin; anyone with auth off, on
/// loopback), taken while robots go on
/// uploading: one SQLite file, which `cograph-server --restore` or
/// `cogctl restore` checks and puts in place. The headers say what it holds.
/// A service on PostgreSQL answers 501 (`pg_dump` backs that up).
#[utoipa::path(get, path = "/backup", tag = "service",
    responses(
        (status = 200, description = "The database as one SQLite file; headers             `x-cograph-deltas` (deltas in it), `x-cograph-last-order` and             `x-cograph-last-received-at` (its newest delta)",
            body = Vec<u8>, content_type = "application/vnd.sqlite3"),
        (status = 501, description = "The service runs on PostgreSQL: back it up with pg_dump", body = ErrorBody),
        (status = 503, description = "Another backup is being taken, or the disk is full", body = ErrorBody)
    ))]
async fn backup(
    InMap(s): InMap,
    BearerToken(token): BearerToken,
) -> Result<Response, ServiceError> {
    s.authorize(token.as_deref(), Action::Backup).await?;
    let b = s.backup().await?;
    let mut headers = HeaderMap::new();
    headers.insert(
        header::CONTENT_TYPE,
        header::HeaderValue::from_static("application/vnd.sqlite3"),
    );
    headers.insert(header::CONTENT_LENGTH, b.facts.bytes.into());
    headers.insert(
        header::CONTENT_DISPOSITION,
        header::HeaderValue::from_static("attachment; filename=\"cograph-backup.db\""),
    );
    headers.insert(BackupInfo::DELTAS_HEADER, b.facts.deltas.into());
    if let Some((order, at)) = &b.facts.last {
        headers.insert(BackupInfo::LAST_ORDER_HEADER, (*order).into());
        if let Ok(v) = header::HeaderValue::from_str(at) {
            headers.insert(BackupInfo::LAST_RECEIVED_HEADER, v);
        }
    }
    let file = tokio::fs::File::from_std(b.file);
    let body = Body::from_stream(tokio_util::io::ReaderStream::new(file));
    Ok((headers, body).into_response())
}

/// Every map of the deployment, `default` first.
#[utoipa::path(get, path = "/v1/maps", tag = "maps",
    responses((status = 200, description = "Every map", body = MapList)))]
async fn list_maps(
    State(s): State<MapService>,
    BearerToken(token): BearerToken,
) -> Result<Json<MapList>, ServiceError> {
    s.authorize_deployment(token.as_deref(), Action::Read)
        .await?;
    Ok(Json(s.list_maps().await?))
}

/// Make a map (admin; anyone with auth off, on loopback): a namespace of
/// its own under `/v1/maps/{map}/…`, with its own robots, team map and
/// thresholds. Asking again with the same body answers the map as it is.
#[utoipa::path(put, path = "/v1/maps/{map}", tag = "maps",
    params(("map" = MapName, Path, description = "The map's name")),
    request_body = MapRequest,
    responses(
        (status = 200, description = "The map, made now or before", body = MapInfo),
        (status = 400, description = "Not parseable", body = ErrorBody),
        (status = 409, description = "`map_exists`: the map exists with other thresholds (or is `default`)", body = ErrorBody),
        (status = 422, description = "Not a valid map name, or bad thresholds", body = ErrorBody)
    ))]
async fn create_map(
    State(s): State<MapService>,
    BearerToken(token): BearerToken,
    Path(map): Path<String>,
    body: Result<Json<MapRequest>, JsonRejection>,
) -> Result<Json<MapInfo>, ServiceError> {
    s.authorize_deployment(token.as_deref(), Action::MakeMap)
        .await?;
    let Json(req) = body.map_err(json_error)?;
    Ok(Json(s.create_map(&map, req).await?))
}

/// Make a token (admin). The answer holds the token, shown this once.
#[utoipa::path(post, path = "/v1/tokens", tag = "tokens",
    request_body = TokenRequest,
    responses(
        (status = 200, description = "The token, shown this once", body = TokenCreated),
        (status = 400, description = "Not parseable", body = ErrorBody),
        (status = 401, description = "No or unknown token", body = ErrorBody),
        (status = 403, description = "Not an admin token", body = ErrorBody),
        (status = 422, description = "A robot token without its robot, or the like", body = ErrorBody)
    ))]
async fn create_token(
    State(s): State<MapService>,
    BearerToken(token): BearerToken,
    body: Result<Json<TokenRequest>, JsonRejection>,
) -> Result<Json<TokenCreated>, ServiceError> {
    s.authorize_deployment(token.as_deref(), Action::Admin)
        .await?;
    let Json(req) = body.map_err(json_error)?;
    Ok(Json(s.create_token(req).await?))
}

/// Every token, revoked ones included, without secrets (admin).
#[utoipa::path(get, path = "/v1/tokens", tag = "tokens",
    responses(
        (status = 200, description = "Every token, without secrets", body = TokenList),
        (status = 401, description = "No or unknown token", body = ErrorBody),
        (status = 403, description = "Not an admin token", body = ErrorBody)
    ))]
async fn list_tokens(
    State(s): State<MapService>,
    BearerToken(token): BearerToken,
) -> Result<Json<TokenList>, ServiceError> {
    s.authorize_deployment(token.as_deref(), Action::Admin)
        .await?;
    Ok(Json(s.list_tokens().await?))
}

/// Revoke a token (admin): it is refused from now on.
#[utoipa::path(delete, path = "/v1/tokens/{id}", tag = "tokens",
    params(("id" = String, Path, description = "The token's public id")),
    responses(
        (status = 204, description = "Revoked"),
        (status = 401, description = "No or unknown token", body = ErrorBody),
        (status = 403, description = "Not an admin token", body = ErrorBody),
        (status = 404, description = "No live token of that id", body = ErrorBody)
    ))]
async fn revoke_token(
    State(s): State<MapService>,
    BearerToken(token): BearerToken,
    Path(id): Path<String>,
) -> Result<StatusCode, ServiceError> {
    s.authorize_deployment(token.as_deref(), Action::Admin)
        .await?;
    s.revoke_token(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

// A JSON body the extractor refused: 422 when it parsed but does not fit, else 400.
fn json_error(e: JsonRejection) -> ServiceError {
    match e {
        JsonRejection::JsonDataError(_) => {
            ServiceError::invalid("bad_request", "body", e.body_text())
        }
        _ => ServiceError::Malformed {
            field: "body".into(),
            message: e.body_text(),
        },
    }
}

#[cfg(test)]
mod tests {
    /// Routes must go through `routes!` (and so into the OpenAPI document):
    /// a plain axum `.route(` here would serve a path the document misses.
    #[test]
    fn every_route_is_registered_through_the_openapi_router() {
        let source = include_str!("rest.rs");
        let tests_start = source.find("#[cfg(test)]").unwrap_or(source.len());
        let code = &source[..tests_start];
        let plain = code.matches(concat!(".route", "(")).count();
        assert_eq!(plain, 0, "a route registered outside OpenApiRouter::routes");
        let registered: Vec<&str> = code
            .split(".routes(routes!(")
            .skip(1)
            .flat_map(|r| r.split(')').next().unwrap_or("").split(','))
            .map(str::trim)
            .collect();
        // Each documented handler here, by the name of the fn after its attribute.
        for attr in code.split("#[utoipa::path(").skip(1) {
            let name = attr
                .split("async fn ")
                .nth(1)
                .and_then(|r| r.split('(').next())
                .unwrap_or("");
            assert!(registered.contains(&name), "{name} is not registered");
        }
        // The two web handlers live in web.rs.
        assert!(registered.contains(&"web::page") && registered.contains(&"web::asset"));
        assert_eq!(
            code.matches("#[utoipa::path(").count() + 2,
            registered.len(),
            "{registered:?}"
        );
    }
}

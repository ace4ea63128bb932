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
use cograph_core::wire::JsonDelta;
use cograph_core::wire::api::{
    AlignmentHistory, ErrorBody, MapChange, MapView, QueryRequest, QueryResponse, RobotGraphView,
    RobotList, ServiceInfo, UploadReceipt,
};
use futures_util::{Stream, StreamExt};
use serde::Deserialize;
use utoipa::{IntoParams, OpenApi, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

use crate::error::ServiceError;
use crate::service::{DeltaBody, MapService};
use crate::web;

/// The HTTP status of each error.
pub fn status_of(e: &ServiceError) -> StatusCode {
    match e {
        ServiceError::Malformed { .. } => StatusCode::BAD_REQUEST,
        ServiceError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
        ServiceError::Conflict { .. } => StatusCode::CONFLICT,
        ServiceError::TooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
        ServiceError::UnsupportedMedia(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        ServiceError::NotFound(_) => StatusCode::NOT_FOUND,
        ServiceError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

impl IntoResponse for ServiceError {
    fn into_response(self) -> Response {
        if let Self::Internal(m) = &self {
            tracing::error!("{m}");
        }
        (status_of(&self), Json(self.body())).into_response()
    }
}

#[derive(OpenApi)]
#[openapi(
    info(
        title = "cograph",
        description = "A map service for robot teams: robots upload graph deltas, the service merges them into one global open-vocabulary scene graph and answers queries."
    ),
    tags(
        (name = "robots", description = "Uploads and robot graphs"),
        (name = "map", description = "The global map, its changes and queries"),
        (name = "service", description = "Health, facts and metrics"),
        (name = "web", description = "The web map")
    )
)]
struct ApiDoc;

/// The routes and the OpenAPI document that describes them.
pub fn api(service: MapService) -> (Router, utoipa::openapi::OpenApi) {
    let mut doc = ApiDoc::openapi();
    doc.info.version = env!("CARGO_PKG_VERSION").into();
    let (router, doc) = OpenApiRouter::with_openapi(doc)
        .routes(routes!(healthz))
        .routes(routes!(metrics))
        .routes(routes!(info))
        .routes(routes!(robots))
        .routes(routes!(upload))
        .routes(routes!(robot_graph))
        .routes(routes!(alignment_history))
        .routes(routes!(map))
        .routes(routes!(events))
        .routes(routes!(query))
        .routes(routes!(web::page))
        .routes(routes!(web::asset))
        .with_state(service)
        .split_for_parts();
    (router, doc)
}

/// The routes over `service`, with `/openapi.json` and its Swagger UI at `/docs`.
pub fn router(service: MapService) -> Router {
    let (router, doc) = api(service);
    router
        .merge(SwaggerUi::new("/docs").url("/openapi.json", doc))
        .fallback(not_found)
}

/// Liveness.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses((status = 200, description = "The service is up", body = String, content_type = "text/plain")))]
async fn healthz() -> &'static str {
    "ok\n"
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses((status = 200, description = "Prometheus text exposition format", body = String,
        content_type = "text/plain; version=0.0.4")))]
async fn metrics(State(s): State<MapService>) -> Response {
    (
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        s.metrics().await,
    )
        .into_response()
}

async fn not_found() -> ServiceError {
    ServiceError::NotFound("route".into())
}

/// Feature dimension, codecs, merge thresholds, limits.
#[utoipa::path(get, path = "/v1/info", tag = "service",
    responses((status = 200, body = ServiceInfo)))]
async fn info(State(s): State<MapService>) -> Json<ServiceInfo> {
    Json(s.info())
}

/// Every robot: version, alignment, nodes, edges, bytes received, codec.
#[utoipa::path(get, path = "/v1/robots", tag = "robots",
    responses((status = 200, body = RobotList)))]
async fn robots(State(s): State<MapService>) -> Json<RobotList> {
    Json(s.robots().await)
}

/// Upload one delta of a robot's graph, as JSON or protobuf (`cograph.v1.GraphDelta`).
#[utoipa::path(post, path = "/v1/robots/{robot}/deltas", tag = "robots",
    params(("robot" = String, Path, description = "The robot's name")),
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
        (status = 422, description = "Parsed but invalid", body = ErrorBody)
    ))]
async fn upload(
    State(s): State<MapService>,
    Path(robot): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Json<UploadReceipt>, ServiceError> {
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
#[utoipa::path(get, path = "/v1/robots/{robot}/graph", tag = "robots",
    params(("robot" = String, Path, description = "The robot's name"), GraphParams),
    responses(
        (status = 200, body = RobotGraphView),
        (status = 404, description = "No such robot or version", body = ErrorBody)
    ))]
async fn robot_graph(
    State(s): State<MapService>,
    Path(robot): Path<String>,
    params: Result<Query<GraphParams>, QueryRejection>,
) -> Result<Json<RobotGraphView>, ServiceError> {
    let Query(p) = params.map_err(bad_query)?;
    Ok(Json(s.robot_graph(&robot, p.version).await?))
}

/// Every alignment decision about a robot, oldest first.
#[utoipa::path(get, path = "/v1/robots/{robot}/alignments", tag = "robots",
    params(("robot" = String, Path, description = "The robot's name")),
    responses(
        (status = 200, body = AlignmentHistory),
        (status = 404, description = "No such robot", body = ErrorBody)
    ))]
async fn alignment_history(
    State(s): State<MapService>,
    Path(robot): Path<String>,
) -> Result<Json<AlignmentHistory>, ServiceError> {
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
#[utoipa::path(get, path = "/v1/map", tag = "map",
    params(MapParams),
    responses(
        (status = 200, content(
            (MapView = "application/json"),
            (serde_json::Value = "application/vnd.spark-dsg+json")
        )),
        (status = 400, description = "Bad parameters", body = ErrorBody),
        (status = 422, description = "`at` is not an RFC 3339 time", body = ErrorBody)
    ))]
async fn map(
    State(s): State<MapService>,
    params: Result<Query<MapParams>, QueryRejection>,
) -> Result<Response, ServiceError> {
    let Query(p) = params.map_err(bad_query)?;
    Ok(match p.format {
        MapFormat::SparkDsg => Json(s.spark_dsg(p.at.as_deref()).await?).into_response(),
        MapFormat::Json => {
            let map = match &p.at {
                Some(at) => s.map_at(at, p.features).await?,
                None => s.map(p.features).await,
            };
            Json(map).into_response()
        }
    })
}

/// Server-sent events: a `change` event per change to the global map, the
/// first one a snapshot of the whole map (the same feed as gRPC `WatchMap`).
#[utoipa::path(get, path = "/v1/events", tag = "map",
    responses((status = 200, description = "`event: change`, `data:` a MapChange as JSON",
        body = MapChange, content_type = "text/event-stream")))]
async fn events(State(s): State<MapService>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let stream = s.changes().await.map(|c| {
        // A MapChange is plain data; serialising it cannot fail.
        let data = serde_json::to_string(&c).unwrap_or_default();
        Ok(Event::default().event("change").data(data))
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

/// Rank the map's nodes against words or an embedding.
#[utoipa::path(post, path = "/v1/query", tag = "map",
    request_body = QueryRequest,
    responses(
        (status = 200, body = QueryResponse),
        (status = 400, description = "Not parseable", body = ErrorBody),
        (status = 422, description = "Invalid, or a text query without a text model", body = ErrorBody)
    ))]
async fn query(
    State(s): State<MapService>,
    body: Result<Json<QueryRequest>, JsonRejection>,
) -> Result<Json<QueryResponse>, ServiceError> {
    let Json(q) = body.map_err(|e| match e {
        JsonRejection::JsonDataError(_) => {
            ServiceError::invalid("bad_query", "body", e.body_text())
        }
        _ => ServiceError::Malformed {
            field: "body".into(),
            message: e.body_text(),
        },
    })?;
    Ok(Json(s.query(q).await?))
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
        let handlers = code.matches("#[utoipa::path(").count();
        let registered = code.matches(".routes(routes!(").count();
        // The two web handlers live in web.rs.
        assert_eq!(handlers + 2, registered, "every handler registered, once");
    }
}

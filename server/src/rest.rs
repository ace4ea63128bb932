//! The REST API (axum): a thin layer that turns requests into
//! [`MapService`] calls and [`ServiceError`]s into JSON error bodies.

use axum::Json;
use axum::Router;
use axum::body::Body;
use axum::extract::rejection::{JsonRejection, QueryRejection};
use axum::extract::{Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use cograph_core::wire::api::QueryRequest;
use serde::Deserialize;

use crate::error::ServiceError;
use crate::service::{DeltaBody, MapService};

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

/// The routes, over `service`.
pub fn router(service: MapService) -> Router {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .route("/v1/info", get(info))
        .route("/v1/robots", get(robots))
        .route("/v1/robots/{robot}/deltas", post(upload))
        .route("/v1/robots/{robot}/graph", get(robot_graph))
        .route("/v1/robots/{robot}/alignments", get(alignment_history))
        .route("/v1/map", get(map))
        .route("/v1/query", post(query))
        .fallback(not_found)
        .with_state(service)
}

async fn metrics(State(s): State<MapService>) -> Response {
    (
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        s.metrics().await,
    )
        .into_response()
}

async fn healthz() -> &'static str {
    "ok\n"
}

async fn not_found() -> ServiceError {
    ServiceError::NotFound("route".into())
}

async fn info(State(s): State<MapService>) -> Response {
    Json(s.info()).into_response()
}

async fn robots(State(s): State<MapService>) -> Response {
    Json(s.robots().await).into_response()
}

async fn upload(
    State(s): State<MapService>,
    Path(robot): Path<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ServiceError> {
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
    let receipt = s.upload(Some(&robot), body).await?;
    Ok(Json(receipt).into_response())
}

#[derive(Deserialize)]
struct GraphParams {
    version: Option<u64>,
}

fn bad_query(e: QueryRejection) -> ServiceError {
    ServiceError::Malformed {
        field: "query".into(),
        message: e.body_text(),
    }
}

async fn robot_graph(
    State(s): State<MapService>,
    Path(robot): Path<String>,
    params: Result<Query<GraphParams>, QueryRejection>,
) -> Result<Response, ServiceError> {
    let Query(p) = params.map_err(bad_query)?;
    Ok(Json(s.robot_graph(&robot, p.version).await?).into_response())
}

async fn alignment_history(
    State(s): State<MapService>,
    Path(robot): Path<String>,
) -> Result<Response, ServiceError> {
    Ok(Json(s.alignment_history(&robot).await?).into_response())
}

#[derive(Deserialize)]
struct MapParams {
    #[serde(default)]
    features: bool,
    // RFC 3339: the map as it was then.
    at: Option<String>,
}

async fn map(
    State(s): State<MapService>,
    params: Result<Query<MapParams>, QueryRejection>,
) -> Result<Response, ServiceError> {
    let Query(p) = params.map_err(bad_query)?;
    let map = match &p.at {
        Some(at) => s.map_at(at, p.features).await?,
        None => s.map(p.features).await,
    };
    Ok(Json(map).into_response())
}

async fn query(
    State(s): State<MapService>,
    body: Result<Json<QueryRequest>, JsonRejection>,
) -> Result<Response, ServiceError> {
    let Json(q) = body.map_err(|e| match e {
        JsonRejection::JsonDataError(_) => {
            ServiceError::invalid("bad_query", "body", e.body_text())
        }
        _ => ServiceError::Malformed {
            field: "body".into(),
            message: e.body_text(),
        },
    })?;
    Ok(Json(s.query(q).await?).into_response())
}

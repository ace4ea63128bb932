//! The web map at `/`: one page and its script and style, compiled into the
//! binary (the machines it runs on have no internet, so no CDN). The page
//! reads the same API as every other client: `GET /v1/map` and
//! `GET /v1/robots`, `POST /v1/query` for its search box, and the change
//! feed at `GET /v1/events` for live updates.

use axum::extract::Path;
use axum::http::header;
use axum::response::{Html, IntoResponse, Response};

use crate::error::ServiceError;

/// The files under `/assets/`: name, media type, contents.
const ASSETS: &[(&str, &str, &str)] = &[
    (
        "map.js",
        "text/javascript; charset=utf-8",
        include_str!("../web/map.js"),
    ),
    (
        "map.css",
        "text/css; charset=utf-8",
        include_str!("../web/map.css"),
    ),
];

/// The web map.
#[utoipa::path(get, path = "/", tag = "web",
    responses((status = 200, description = "The web map", body = String, content_type = "text/html")))]
pub async fn page() -> Html<&'static str> {
    Html(include_str!("../web/index.html"))
}

/// The web map's script and style.
#[utoipa::path(get, path = "/assets/{file}", tag = "web",
    params(("file" = String, Path, description = "`map.js` or `map.css`")),
    responses(
        (status = 200, description = "The file", body = String),
        (status = 404, description = "No such file", body = cograph_core::wire::api::ErrorBody)
    ))]
pub async fn asset(Path(file): Path<String>) -> Result<Response, ServiceError> {
    let (_, media, body) = ASSETS
        .iter()
        .find(|(name, _, _)| *name == file)
        .ok_or_else(|| ServiceError::NotFound(format!("asset {file:?}")))?;
    Ok((
        [
            (header::CONTENT_TYPE, *media),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        *body,
    )
        .into_response())
}

//! cograph's map service: robots upload graph deltas, SQLite keeps every
//! version, the graphs merge into one global map, REST and gRPC answer.
//!
//! # Layout
//! - [`service`]: [`MapService`], the transport-neutral service of one map:
//!   ingest, reads, queries, the change feed. It owns the map's
//!   [`cograph_core::merge::TeamMap`]; the default map's service also holds
//!   the deployment's other maps.
//! - [`store`]: [`store::Store`], a map's database: a SQLite file or
//!   PostgreSQL (sqlx, `migrations/`).
//! - [`rest`]: the axum routes and their OpenAPI document; [`grpc`]: the
//!   tonic `cograph.v1.MapService`.
//! - [`error`]: [`ServiceError`], mapped to HTTP by `rest` and to gRPC by `grpc`.
//! - [`config`]: [`ServiceConfig`], limits and merge thresholds.
//! - [`auth`]: tokens and roles, checked by `MapService::authorize`.
//! - [`listener`]: [`listener::CappedListener`], the cap on open connections.
//! - [`metrics`]: [`metrics::ServiceMetrics`], what `/metrics` reports.
//! - [`text`]: the text encoder for text queries, and fetching its model.
//! - [`web`]: the web map at `/`, its files built into the binary.
//!
//! [`run`] serves both APIs on listeners the caller binds (tests bind port
//! 0) until a shutdown future resolves, then closes the database.

pub mod auth;
pub mod config;
pub mod error;
pub mod grpc;
pub mod listener;
pub mod metrics;
pub mod openapi;
pub mod rest;
pub mod service;
pub mod store;
pub mod text;
pub mod web;

use std::future::Future;

pub use config::ServiceConfig;
pub use error::ServiceError;
pub use service::MapService;
use tokio::net::TcpListener;

/// Why the server stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The service could not start.
    #[error(transparent)]
    Start(#[from] service::StartError),
    /// The store could not open.
    #[error(transparent)]
    Store(#[from] store::StoreError),
    /// The HTTP server failed.
    #[error("http: {0}")]
    Http(std::io::Error),
    /// The gRPC server failed.
    #[error("grpc: {0}")]
    Grpc(#[from] tonic::transport::Error),
}

/// Opens the database at `db` (a SQLite file, created when missing, or a
/// PostgreSQL database), migrates it and rebuilds the default map from it,
/// then opens every other map it lists (each over its own database).
pub async fn open(
    db: impl Into<store::Location>,
    config: ServiceConfig,
) -> Result<MapService, RunError> {
    let store = store::Store::open_with(&db.into(), config.durability, config.max_db_mb).await?;
    Ok(MapService::open(config, store).await?)
}

/// Serves REST on `http` and gRPC on `grpc` until `shutdown` resolves; then
/// stops accepting, lets requests in flight finish, and closes the database.
pub async fn run(
    service: MapService,
    http: TcpListener,
    grpc: TcpListener,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), RunError> {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let closing = service.clone();
    tokio::spawn(async move {
        shutdown.await;
        closing.begin_shutdown();
        let _ = stop_tx.send(true);
    });
    let stopped = |mut rx: tokio::sync::watch::Receiver<bool>| async move {
        // An error means the sender is gone, which also means stop.
        let _ = rx.wait_for(|s| *s).await;
    };
    let cap = service.config().max_connections;
    let timeout = std::time::Duration::from_millis(service.config().request_timeout_ms);
    let rest = axum::serve(
        listener::CappedListener::new(http, cap),
        rest::router(service.clone()),
    )
    .with_graceful_shutdown(stopped(stop_rx.clone()));
    let grpc = tonic::transport::Server::builder()
        .timeout(timeout)
        .layer(grpc::decode_errors_layer(service.config().body_limit))
        .add_service(grpc::server(service.clone()))
        .serve_with_incoming_shutdown(
            listener::CappedListener::new(grpc, cap).incoming(),
            stopped(stop_rx),
        );
    let (r, g) = tokio::join!(rest, grpc);
    service.close().await;
    r.map_err(RunError::Http)?;
    g?;
    Ok(())
}

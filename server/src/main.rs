//! `cograph-server`: the map service binary.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Parser;
use cograph_server::ServiceConfig;
use cograph_server::auth::Exposure;
use cograph_server::store::Location;
use tracing_subscriber::EnvFilter;

// mimalloc, not the system's malloc: the merge and the store allocate and
// free many small buffers per delta on several threads. Under the 64-robot
// load the writer spent 7 to 20% less a delta with it, and a 1e6-node map
// held 2.17 KB a node resident against glibc's 2.37 (README, *At scale*).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// cograph's map service: robots upload graph deltas over REST or gRPC, SQLite
/// keeps every version, the graphs merge into one global map.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Args {
    /// REST address.
    #[arg(long, env = "COGRAPH_HTTP", default_value = "127.0.0.1:8080")]
    http: SocketAddr,
    /// gRPC address.
    #[arg(long, env = "COGRAPH_GRPC", default_value = "127.0.0.1:50051")]
    grpc: SocketAddr,
    /// The database: a SQLite file (created when missing), or a PostgreSQL
    /// database as a `postgres://user:password@host:port/name` URL (it must
    /// exist; its tables are made at start).
    #[arg(long, env = "COGRAPH_DB", default_value = "./cograph.db")]
    db: Location,
    /// TOML file with limits and merge thresholds (see `ServiceConfig`).
    #[arg(long, env = "COGRAPH_CONFIG")]
    config: Option<PathBuf>,
    /// Text model folder for text queries (`cogctl model fetch` makes one);
    /// default: `model/all-minilm-l6-v2` next to the database, when it is there.
    #[arg(long, env = "COGRAPH_TEXT_MODEL")]
    text_model: Option<PathBuf>,
    /// Run without a text model even when one is found (text queries answer 422).
    #[arg(long, conflicts_with = "text_model")]
    no_text_model: bool,
    /// Check tokens on every request (`cogctl token create` makes them).
    /// Without it the service serves loopback addresses only.
    #[arg(long, env = "COGRAPH_AUTH")]
    auth: bool,
    /// Serve a non-loopback address without auth (anyone who reaches it may
    /// read and write).
    #[arg(long, env = "COGRAPH_INSECURE")]
    insecure: bool,
    /// Restore this backup (`cogctl backup`) as --db before serving: it is
    /// checked first (integrity, and its saved map against a replay of its
    /// deltas), and --db must not exist.
    #[arg(long, value_name = "FILE")]
    restore: Option<PathBuf>,
    /// The REST address other instances on the same PostgreSQL database
    /// name when they refuse a delta as standby (default: http:// and the
    /// --http address).
    #[arg(long, env = "COGRAPH_ADVERTISE", value_name = "URL")]
    advertise: Option<String>,
    /// Log lines as JSON objects (for log collectors) instead of text.
    #[arg(long, env = "COGRAPH_LOG_JSON")]
    log_json: bool,
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {},
        _ = term => {},
    }
    tracing::info!("shutting down: finishing requests in flight");
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    if args.log_json {
        tracing_subscriber::fmt()
            .json()
            .with_env_filter(filter)
            .init();
    } else {
        tracing_subscriber::fmt().with_env_filter(filter).init();
    }
    let mut config = match &args.config {
        Some(p) => ServiceConfig::from_file(p)?,
        None => ServiceConfig::default(),
    };
    if args.text_model.is_some() {
        config.text_model = args.text_model.clone();
    }
    if args.no_text_model {
        config.text_model = None;
    } else if config.text_model.is_none() {
        let fetched = cograph_server::text::default_model_dir_for(&args.db);
        if fetched.join("model.safetensors").is_file() {
            config.text_model = Some(fetched);
        } else {
            tracing::info!(
                "no text model: text queries answer 422 until `cogctl model fetch` is run"
            );
        }
    }
    if let Some(url) = &args.advertise {
        config.advertise = Some(url.clone());
    }
    if config.advertise.is_none() {
        config.advertise = Some(format!("http://{}", args.http));
    }
    let exposure = cograph_server::auth::check_exposure(
        &[args.http, args.grpc],
        args.auth || config.auth,
        args.insecure,
    )
    .map_err(anyhow::Error::msg)?;
    config.auth = exposure == Exposure::Guarded;
    if let Some(backup) = &args.restore {
        let Some(db) = args.db.file() else {
            bail!("--restore restores a SQLite file; restore PostgreSQL with pg_restore");
        };
        let report = cograph_server::service::backup::restore(backup, db, &config)
            .await
            .with_context(|| format!("restoring {}", backup.display()))?;
        tracing::info!(
            "restored {} as {}: {} deltas, {} robots, {} nodes, checked",
            backup.display(),
            args.db,
            report.facts.deltas,
            report.robots,
            report.nodes
        );
    }
    let service = cograph_server::open(args.db.clone(), config)
        .await
        .with_context(|| format!("opening {}", args.db))?;
    let http = tokio::net::TcpListener::bind(args.http)
        .await
        .with_context(|| format!("binding REST to {}", args.http))?;
    let grpc = tokio::net::TcpListener::bind(args.grpc)
        .await
        .with_context(|| format!("binding gRPC to {}", args.grpc))?;
    match exposure {
        Exposure::Guarded if !service.has_admin_token().await? => tracing::warn!(
            "auth is on and no admin token exists: make one with `cogctl token create --db {} --role admin`",
            args.db
        ),
        Exposure::Guarded => {
            tracing::info!("auth on: every request but health and the docs needs a token")
        }
        Exposure::OpenOnLoopback => tracing::warn!(
            "auth off: anyone on this machine may read and write (loopback only; --auth checks tokens)"
        ),
        Exposure::OpenOnNetwork => tracing::warn!(
            "auth off on a network address (--insecure): anyone who reaches it may read and write"
        ),
    }
    let robots = service.robots().await.robots.len();
    tracing::info!(
        "cograph-server {}: REST on http://{}, gRPC on {}, database {} ({robots} robots)",
        env!("CARGO_PKG_VERSION"),
        http.local_addr()?,
        grpc.local_addr()?,
        args.db
    );
    cograph_server::run(service, http, grpc, shutdown_signal()).await?;
    Ok(())
}

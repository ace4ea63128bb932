//! `cogctl token create|list|revoke`: access tokens, through the service
//! (with an admin token) or straight in its database (`--db`, how the first
//! admin token is made; the service may be running).

use anyhow::Context;
use clap::{Args, Subcommand};
use cograph_core::wire::MapName;
use cograph_core::wire::api::{Role, TokenRequest, TokenView};
use cograph_server::store::{Durability, Location, Store};

use crate::server_arg::ServerArg;

/// `cogctl token ...`.
#[derive(Subcommand, Debug)]
pub enum TokenCommand {
    /// Make a token and print it (shown this once; only its hash is kept).
    Create(CreateArgs),
    /// List tokens (never their secrets).
    List(ListArgs),
    /// Revoke a token by its id: it is refused from now on.
    Revoke(RevokeArgs),
}

/// Where tokens are managed.
#[derive(Args, Debug)]
pub struct Target {
    /// Work on this database directly instead of through the service: the
    /// server's SQLite file, or its PostgreSQL database as a `postgres://`
    /// URL.
    #[arg(long)]
    db: Option<Location>,
    #[command(flatten)]
    server: ServerArg,
}

/// Options of `cogctl token create`.
#[derive(Args, Debug)]
pub struct CreateArgs {
    /// robot (uploads for --robot, and reads), operator (reads and
    /// queries) or admin (everything, and tokens).
    #[arg(long)]
    role: Role,
    /// The robot a robot token uploads for.
    #[arg(long)]
    robot: Option<String>,
    /// What the token is for.
    #[arg(long, default_value = "")]
    label: String,
    /// The maps the token may act on, comma-separated (default: every
    /// map). A token limited to maps cannot manage tokens or maps.
    #[arg(long, value_delimiter = ',', value_parser = |s: &str| MapName::new(s))]
    maps: Vec<MapName>,
    #[command(flatten)]
    target: Target,
}

/// Options of `cogctl token list`.
#[derive(Args, Debug)]
pub struct ListArgs {
    /// Print JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    target: Target,
}

/// Options of `cogctl token revoke`.
#[derive(Args, Debug)]
pub struct RevokeArgs {
    /// The token's id (the `<id>` in `cg_<id>_...`, or from `token list`).
    id: String,
    #[command(flatten)]
    target: Target,
}

/// Runs `cogctl token ...`.
pub fn run(command: TokenCommand) -> anyhow::Result<()> {
    crate::service::runtime()?.block_on(async {
        match command {
            TokenCommand::Create(a) => create(a).await,
            TokenCommand::List(a) => list(a).await,
            TokenCommand::Revoke(a) => revoke(a).await,
        }
    })
}

async fn open(db: &Location) -> anyhow::Result<Store> {
    if let Some(file) = db.file() {
        anyhow::ensure!(
            file.exists(),
            "{}: no such file (give the path of the service's database; the server creates it when it first starts)",
            file.display()
        );
        anyhow::ensure!(file.is_file(), "{} is not a database file", file.display());
    }
    Store::open_with(db, Durability::Full, 0)
        .await
        .with_context(|| format!("opening {db}"))
}

async fn create(a: CreateArgs) -> anyhow::Result<()> {
    let req = TokenRequest {
        role: a.role,
        robot: a.robot,
        label: a.label,
        maps: a.maps,
    };
    let created = match &a.target.db {
        Some(db) => {
            let store = open(db).await?;
            let created = cograph_server::auth::create_token(&store, req).await;
            store.close().await;
            created?
        }
        None => a.target.server.client()?.create_token(&req).await?,
    };
    eprintln!(
        "{} token {} made; it is shown this once:",
        created.info.role, created.info.id
    );
    println!("{}", created.token);
    Ok(())
}

async fn list(a: ListArgs) -> anyhow::Result<()> {
    let tokens: Vec<TokenView> = match &a.target.db {
        Some(db) => {
            let store = open(db).await?;
            let tokens = store.list_tokens().await;
            store.close().await;
            tokens?
        }
        None => a.target.server.client()?.tokens().await?.tokens,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&tokens)?);
        return Ok(());
    }
    println!(
        "{:<10} {:<9} {:<14} {:<16} {:<26} {:<8} label",
        "id", "role", "robot", "maps", "created", "state"
    );
    for t in tokens {
        let maps = if t.maps.is_empty() {
            "all".to_owned()
        } else {
            t.maps
                .iter()
                .map(MapName::as_str)
                .collect::<Vec<_>>()
                .join(",")
        };
        println!(
            "{:<10} {:<9} {:<14} {:<16} {:<26} {:<8} {}",
            t.id,
            t.role,
            t.robot.as_deref().unwrap_or("-"),
            maps,
            t.created_at,
            if t.revoked_at.is_some() {
                "revoked"
            } else {
                "live"
            },
            t.label
        );
    }
    Ok(())
}

async fn revoke(a: RevokeArgs) -> anyhow::Result<()> {
    match &a.target.db {
        Some(db) => {
            let store = open(db).await?;
            let done = store.revoke_token(&a.id).await;
            store.close().await;
            anyhow::ensure!(done?, "no live token {:?}", a.id);
        }
        None => a.target.server.client()?.revoke_token(&a.id).await?,
    }
    eprintln!("token {} revoked", a.id);
    Ok(())
}

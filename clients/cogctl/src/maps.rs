//! `cogctl maps list|create`: the maps of a deployment, each a namespace
//! with its own robots, team map and thresholds (`--map` picks one for
//! every other command).

use anyhow::Context;
use clap::{Args, Subcommand};
use cograph_core::merge::MergeConfig;
use cograph_core::wire::api::MapRequest;

use crate::server_arg::ServerArg;
use crate::service::runtime;

/// `cogctl maps ...`.
#[derive(Subcommand, Debug)]
pub enum MapsCommand {
    /// List the deployment's maps, `default` first.
    List(ListArgs),
    /// Make a map (admin token; anyone on a loopback server without auth).
    /// Asking again with the same thresholds is fine; a map keeps its
    /// thresholds for life.
    Create(CreateArgs),
}

/// Options of `cogctl maps list`.
#[derive(Args, Debug)]
pub struct ListArgs {
    /// Print the service's JSON answer.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    server: ServerArg,
}

/// Options of `cogctl maps create`.
#[derive(Args, Debug)]
pub struct CreateArgs {
    /// The map's name: 1 to 59 of a-z, 0-9, _ and -.
    name: String,
    /// Its merge thresholds, a JSON file of the server's `[merge]` fields
    /// (`GET /v1/info` shows them); default: the server's.
    #[arg(long)]
    thresholds: Option<std::path::PathBuf>,
    #[command(flatten)]
    server: ServerArg,
}

/// Runs `cogctl maps ...`.
pub fn run(command: MapsCommand) -> anyhow::Result<()> {
    runtime()?.block_on(async {
        match command {
            MapsCommand::List(a) => list(a).await,
            MapsCommand::Create(a) => create(a).await,
        }
    })
}

async fn list(a: ListArgs) -> anyhow::Result<()> {
    let client = a.server.client()?;
    let maps = client
        .maps()
        .await
        .with_context(|| format!("asking {}", client.base()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&maps)?);
        return Ok(());
    }
    println!("{:<24} {:<26} thresholds", "map", "created");
    for m in &maps.maps {
        println!(
            "{:<24} {:<26} {}",
            m.name,
            m.created_at.as_deref().unwrap_or("-"),
            serde_json::to_string(&m.thresholds)?
        );
    }
    Ok(())
}

async fn create(a: CreateArgs) -> anyhow::Result<()> {
    let thresholds = match &a.thresholds {
        None => None,
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let t: MergeConfig = serde_json::from_str(&text)
                .with_context(|| format!("{}: not merge thresholds", path.display()))?;
            Some(t)
        }
    };
    let client = a.server.client()?;
    let info = client
        .create_map(&a.name, &MapRequest { thresholds })
        .await
        .with_context(|| format!("making map {} at {}", a.name, client.base()))?;
    eprintln!(
        "map {} is there; its routes are {}/v1/maps/{}/…",
        info.name,
        client.base(),
        info.name
    );
    Ok(())
}

//! `cogctl backup` and `cogctl restore`: a consistent copy of a running
//! service's database (`GET /v1/backup`, admin), and a copy checked and put
//! in place of a database that is not there (the service stopped).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use cograph_server::ServiceConfig;
use indicatif::{ProgressBar, ProgressStyle};

use crate::server_arg::ServerArg;
use crate::service::runtime;

/// Options of `cogctl backup`.
#[derive(Args, Debug)]
pub struct BackupArgs {
    /// Where to write the copy (must not exist; written beside it as
    /// FILE.partial, then renamed).
    pub file: PathBuf,
    /// Print what the copy holds as JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub server: ServerArg,
}

/// Options of `cogctl restore`.
#[derive(Args, Debug)]
pub struct RestoreArgs {
    /// A backup (`cogctl backup`).
    pub file: PathBuf,
    /// The database to restore it as (must not exist; the service must not
    /// be running on it).
    #[arg(long, env = "COGRAPH_DB")]
    pub db: PathBuf,
    /// The service's TOML config, so that the check replays under its
    /// merge settings (default: the defaults).
    #[arg(long, env = "COGRAPH_CONFIG")]
    pub config: Option<PathBuf>,
}

fn partial(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

async fn sync(path: &Path) -> std::io::Result<()> {
    tokio::fs::File::open(path).await?.sync_all().await
}

/// `cogctl backup FILE`.
pub fn backup(args: BackupArgs) -> anyhow::Result<()> {
    if args.file.exists() {
        bail!(
            "{} exists: a backup never overwrites a file",
            args.file.display()
        );
    }
    let client = args.server.client()?;
    let part = partial(&args.file);
    let started = std::time::Instant::now();
    let bar = ProgressBar::new_spinner().with_style(
        ProgressStyle::with_template("{spinner} backup: {binary_bytes} ({binary_bytes_per_sec})")
            .context("progress style")?,
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let info = runtime()?.block_on(async {
        let file = tokio::fs::File::create(&part)
            .await
            .with_context(|| format!("creating {}", part.display()))?;
        let mut out = bar.wrap_async_write(file);
        let info = client.backup(&mut out).await;
        drop(out);
        match info {
            Ok(info) => {
                // Any handle's fsync syncs the file.
                sync(&part)
                    .await
                    .with_context(|| format!("syncing {}", part.display()))?;
                Ok(info)
            }
            Err(e) => {
                let _ = tokio::fs::remove_file(&part).await;
                Err(anyhow::Error::new(e).context(format!("backing up {}", client.base())))
            }
        }
    });
    bar.finish_and_clear();
    let info = info?;
    std::fs::rename(&part, &args.file)
        .with_context(|| format!("renaming {} to {}", part.display(), args.file.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
        return Ok(());
    }
    println!(
        "backup {}: {} bytes, {} deltas{}, in {:.2} s",
        args.file.display(),
        info.bytes,
        info.deltas,
        match (&info.last_order, &info.last_received_at) {
            (Some(o), Some(at)) => format!(" (the newest #{o}, received {at})"),
            _ => String::new(),
        },
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `cogctl restore FILE --db DB`.
pub fn restore(args: RestoreArgs) -> anyhow::Result<()> {
    let config = match &args.config {
        Some(p) => ServiceConfig::from_file(p)?,
        None => ServiceConfig::default(),
    };
    let bar = ProgressBar::new_spinner().with_message(format!(
        "checking {} (integrity, then its map against a replay of its deltas)",
        args.file.display()
    ));
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let started = std::time::Instant::now();
    let report = runtime()?.block_on(cograph_server::service::backup::restore(
        &args.file, &args.db, &config,
    ));
    bar.finish_and_clear();
    let report = report.with_context(|| format!("restoring {}", args.file.display()))?;
    println!(
        "restored {} as {}: {} deltas, {} robots, {} global nodes, checked in {:.2} s",
        args.file.display(),
        args.db.display(),
        report.facts.deltas,
        report.robots,
        report.nodes,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

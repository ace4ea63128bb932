//! `cogctl agent`: a frame folder (or a ROS 2 bag) processed in order and
//! streamed to the service, a delta every N frames. A delta that cannot be delivered (no
//! answer, a timeout, 429, 5xx) is sent again, unchanged, with exponential
//! back-off, before the next is made: deltas arrive in order, each once
//! (the service answers a repeated delta with its stored receipt). A delta
//! the service refuses (any other 4xx) stops the agent with the reason.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use cograph_client::ClientError;
use cograph_core::codec::{CompressionPolicy, Compressor};
use cograph_core::graph::GraphDelta;
use cograph_core::shipped;
use cograph_core::wire::{JsonDelta, encode_delta};
use cograph_robot::builder::stream_deltas;

use super::{BagArgs, StreamArgs, bar, open_run};

/// Options of `cogctl agent`.
#[derive(Args, Debug)]
pub struct AgentArgs {
    /// The frame folder.
    #[arg(long, required_unless_present = "bag", conflicts_with = "bag")]
    frames: Option<PathBuf>,
    #[command(flatten)]
    bag: BagArgs,
    #[command(flatten)]
    stream: StreamArgs,
    /// Code and validate the features (the default codec) and send protobuf.
    #[arg(long)]
    compress: bool,
    /// Stop retrying a delta after this many seconds (default: never).
    #[arg(long)]
    give_up_after: Option<f64>,
    #[command(flatten)]
    server: crate::server_arg::ServerArg,
}

/// Why a delta was not delivered.
#[derive(Debug, thiserror::Error)]
pub enum SendError {
    /// The service refused it, or retrying ran out of time.
    #[error(transparent)]
    Client(#[from] ClientError),
    /// It could not be coded or encoded.
    #[error("{0}")]
    Encode(String),
}

// What goes over the wire for one delta.
enum Body {
    Protobuf(Vec<u8>),
    Json(JsonDelta),
}

/// Runs `cogctl agent`.
pub fn run(a: AgentArgs) -> anyhow::Result<()> {
    let (run, name) = open_run(a.frames.as_deref(), &a.bag)?;
    let options = a.stream.options(run.len())?;
    let client = a.server.client()?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let codec = shipped::ladder(shipped::DEFAULT_LADDER)
        .context("the default ladder is shipped")?
        .context("loading the default ladder")?;
    let vocabulary = shipped::vocabulary();
    let give_up = a.give_up_after.map(Duration::from_secs_f64);
    let progress = bar(run.len(), "frames")?;
    let mut bytes = 0usize;
    let stats = stream_deltas(
        run.as_ref(),
        &options,
        |mut d: GraphDelta| -> Result<(), SendError> {
            // Encoded once; a retry sends the same body.
            let body = if a.compress {
                Compressor::new(&codec, CompressionPolicy::default())
                    .compress(&mut d)
                    .map_err(|e| SendError::Encode(e.to_string()))?;
                Body::Protobuf(
                    encode_delta(&d, &vocabulary).map_err(|e| SendError::Encode(e.to_string()))?,
                )
            } else {
                Body::Json(JsonDelta::from_delta(&d))
            };
            let started = Instant::now();
            let mut wait = Duration::from_millis(100);
            loop {
                let sent = match &body {
                    Body::Protobuf(bytes) => {
                        rt.block_on(client.push_protobuf(d.robot.as_str(), bytes.clone()))
                    }
                    Body::Json(json) => rt.block_on(client.push_json(d.robot.as_str(), json)),
                };
                match sent {
                    Ok(receipt) => {
                        bytes += receipt.bytes;
                        progress.set_message(format!(
                            "v{} {:?}",
                            receipt.version, receipt.alignment.state
                        ));
                        return Ok(());
                    }
                    Err(e) if e.is_retryable() && give_up.is_none_or(|g| started.elapsed() < g) => {
                        // The service's Retry-After when it sent one (503, 429).
                        let now = e.retry_after().unwrap_or(wait).min(Duration::from_secs(30));
                        progress.suspend(|| {
                            eprintln!("delta {}: {e}; again in {:.1} s", d.seq, now.as_secs_f64())
                        });
                        std::thread::sleep(now);
                        wait = (wait * 2).min(Duration::from_secs(10));
                    }
                    Err(e) => return Err(e.into()),
                }
            }
        },
        |i| progress.set_position(i as u64 + 1),
    )
    .with_context(|| format!("streaming {name} to {}", client.base()))?;
    progress.finish_and_clear();
    println!(
        "{}: {} frames, {} deltas, {} bytes sent; {:.2} ms per frame building",
        a.stream.robot,
        stats.frames,
        stats.deltas,
        bytes,
        stats.building.as_secs_f64() * 1e3 / stats.frames.max(1) as f64
    );
    Ok(())
}

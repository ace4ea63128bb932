//! `cogctl export FILE --format mcap [--at T]`: the map's history, every
//! recorded change up to T, as an MCAP file (the Foxglove SDK's writer):
//! - `/cograph/map`: `foxglove.SceneUpdate`, the whole map at the first
//!   change, then what each change did ([`scene::diff_update`]);
//! - `/tf`: `foxglove.FrameTransforms`, the robots' frames as their
//!   alignment history had them then;
//! - `/cograph/markers`: `visualization_msgs/msg/MarkerArray` in CDR on a
//!   `ros2msg` channel, the whole map each time, for RViz ([`markers`]).
//!
//! Each message is logged at the change's time, and the map is the
//! service's own look back (`GET /v1/map?at=`) at that time, so the file
//! replays exactly what `/v1/map` showed.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::time::SystemTime;

use anyhow::Context;
use cograph_client::Client;
use cograph_core::wire::api::AlignmentRecord;
use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::{McapWriter, PartialMetadata, Schema, ToUnixNanos};

use super::scene::{self, MapState};
use super::{MAP_TOPIC, MARKERS_TOPIC, TF_TOPIC, markers};
use crate::service::ExportArgs;

/// What an export wrote.
#[derive(Debug, Default)]
pub struct Written {
    /// Changes written.
    pub changes: usize,
    /// Nodes in the map at the last one.
    pub nodes: usize,
}

fn time(s: &str) -> anyhow::Result<SystemTime> {
    cograph_core::wire::parse_time(s).with_context(|| format!("{s:?} is not an RFC 3339 time"))
}

// Each robot's frames over time: its alignment decisions, oldest first
// (a withdrawn one takes it off the map).
async fn frames(
    client: &Client,
) -> anyhow::Result<BTreeMap<String, Vec<(SystemTime, AlignmentRecord)>>> {
    let mut out = BTreeMap::new();
    for r in client.robots().await.context("the robots")?.robots {
        let history = client.alignments(&r.robot).await.context("alignments")?;
        let decisions = history
            .alignments
            .into_iter()
            .map(|a| Ok((time(&a.decided_at)?, a)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        out.insert(r.robot, decisions);
    }
    Ok(out)
}

// The robots' frames as decided by `t`.
fn frames_at(
    all: &BTreeMap<String, Vec<(SystemTime, AlignmentRecord)>>,
    t: SystemTime,
) -> FrameTransforms {
    let transforms = all
        .iter()
        .filter_map(|(robot, decisions)| {
            let (_, a) = decisions.iter().rev().find(|(at, _)| *at <= t)?;
            (a.kind != "withdrawn").then(|| scene::frame(robot, a.yaw, a.translation))
        })
        .collect();
    FrameTransforms { transforms }
}

/// Runs `cogctl export --format mcap`.
pub fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let client = args.server.client()?;
    let rt = crate::service::runtime()?;
    let written = crate::service::replace_file(&args.file, |file| {
        rt.block_on(write(&client, file, args.at.as_deref()))
    })
    .with_context(|| format!("exporting {} as MCAP", client.base()))?;
    println!(
        "wrote {} changes to {} (mcap), {} nodes at the last",
        written.changes,
        args.file.display(),
        written.nodes
    );
    Ok(())
}

// Writes the history up to `until` into `file`.
async fn write(
    client: &Client,
    file: std::fs::File,
    until: Option<&str>,
) -> anyhow::Result<Written> {
    let until = until.map(time).transpose()?;
    let history = client.map_history().await.context("the map's history")?;
    // One step per distinct time: a look back at a time shows every delta
    // received by then.
    let mut times: Vec<(String, SystemTime)> = Vec::new();
    for c in history.changes {
        let t = time(&c.at)?;
        if until.is_some_and(|u| t > u) || times.last().is_some_and(|(_, last)| *last == t) {
            continue;
        }
        times.push((c.at, t));
    }
    let robots = frames(client).await?;
    let ctx = foxglove::Context::new();
    let map = ctx.channel_builder(MAP_TOPIC).build::<SceneUpdate>();
    let tf = ctx.channel_builder(TF_TOPIC).build::<FrameTransforms>();
    let rviz = ctx
        .channel_builder(MARKERS_TOPIC)
        .message_encoding("cdr")
        .schema(Schema::new(
            markers::TYPE,
            "ros2msg",
            markers::DEFINITION.as_bytes(),
        ))
        .build_raw()
        .context("the markers' channel")?;
    let writer = McapWriter::new()
        .context(&ctx)
        .create(BufWriter::new(file))
        .context("starting the MCAP file")?;
    let progress = crate::robot::bar(times.len(), "changes")?;
    let mut prev = MapState::default();
    for (i, (at, t)) in times.iter().enumerate() {
        let next = MapState::from(
            client
                .map_at(at, false)
                .await
                .with_context(|| format!("the map at {at}"))?,
        );
        let update = if i == 0 {
            scene::full_update(&next)
        } else {
            scene::diff_update(&prev, &next)
        };
        let nanos = t.to_unix_nanos();
        map.log_with_time(&update, nanos);
        tf.log_with_time(&frames_at(&robots, *t), nanos);
        rviz.log_with_meta(
            &markers::encode(&next, nanos),
            PartialMetadata::with_log_time(nanos),
        );
        prev = next;
        progress.set_position(i as u64 + 1);
    }
    progress.finish_and_clear();
    writer.close().context("finishing the MCAP file")?;
    Ok(Written {
        changes: times.len(),
        nodes: prev.nodes.len(),
    })
}

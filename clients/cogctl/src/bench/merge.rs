//! `cogctl bench merge`: the writer's merge on its own, in this process:
//! the deltas `cogctl load` sends (the same workload, as protobuf bodies)
//! taken in through the service's accept path and its decoding, then merged
//! into one team map in the order the robots' clocks give them, with no
//! store, no HTTP and no other work on the machine. What the writer spends
//! on each delta bounds the rate a service can take them at, whatever the
//! store does; timing it here is free of the load's noise.

use std::time::Instant;

use anyhow::Context;
use clap::Args;
use cograph_core::merge::{AlignMode, TeamMap};
use cograph_core::wire::{AcceptRules, DeltaBody, accept_delta};
use cograph_server::ServiceConfig;
use cograph_server::service::CodecRegistry;
use cograph_server::service::codecs::{anchors, decode_delta};
use serde::Serialize;

use crate::stress::load::percentile;
use crate::stress::workload::workload;

/// `cogctl bench merge` arguments.
#[derive(Args, Debug)]
pub struct MergeBenchArgs {
    /// Robots, as `cogctl load --robots`.
    #[arg(long, default_value_t = 64)]
    pub robots: usize,
    /// Deltas each robot sends.
    #[arg(long, default_value_t = 100)]
    pub deltas: usize,
    /// Nodes per delta.
    #[arg(long, default_value_t = 50)]
    pub nodes: usize,
    /// Deltas per robot left out of the steady figures: its first ones
    /// bring new objects and align it.
    #[arg(long, default_value_t = 10)]
    pub warmup: usize,
    /// Seed of the simulated house (as `cogctl load --seed`).
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Write the report here as JSON too.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

/// Times of one stage, milliseconds per delta.
#[derive(Serialize, Debug)]
pub struct StageTimes {
    /// Deltas timed.
    pub deltas: usize,
    /// Mean.
    pub mean_ms: f64,
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
}

impl StageTimes {
    fn of(mut ms: Vec<f64>) -> Self {
        ms.sort_by(f64::total_cmp);
        let mean = ms.iter().sum::<f64>() / ms.len().max(1) as f64;
        Self {
            deltas: ms.len(),
            mean_ms: mean,
            p50_ms: percentile(&ms, 0.50),
            p99_ms: percentile(&ms, 0.99),
        }
    }
}

/// What `cogctl bench merge` measured.
#[derive(Serialize, Debug)]
pub struct MergeReport {
    /// Robots.
    pub robots: usize,
    /// Nodes per delta.
    pub nodes: usize,
    /// The accept path and decoding (the upload's own task), past the warm-up.
    pub decode: StageTimes,
    /// The merge (the anchors and `TeamMap::apply_anchored`: the writer's),
    /// past the warm-up.
    pub merge: StageTimes,
    /// The merge of the warm-up deltas.
    pub warmup_merge: StageTimes,
    /// Global nodes at the end.
    pub map_nodes: usize,
}

/// Runs `cogctl bench merge`.
pub fn run(args: MergeBenchArgs) -> anyhow::Result<()> {
    let report = measure(&args)?;
    let line = |name: &str, s: &StageTimes| {
        println!(
            "{name:<14} {:>6} deltas  mean {:.3} ms  p50 {:.3} ms  p99 {:.3} ms",
            s.deltas, s.mean_ms, s.p50_ms, s.p99_ms
        )
    };
    line("decode", &report.decode);
    line("merge", &report.merge);
    line("merge, warm-up", &report.warmup_merge);
    println!("{} global nodes", report.map_nodes);
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

// The workload through the accept path, decoding and the merge, timed.
fn measure(args: &MergeBenchArgs) -> anyhow::Result<MergeReport> {
    anyhow::ensure!(args.deltas > args.warmup, "--deltas must exceed --warmup");
    eprintln!(
        "preparing {} robots x {} deltas of {} nodes...",
        args.robots, args.deltas, args.nodes
    );
    let work = workload(args.robots, args.deltas, args.nodes, args.seed)?;
    let config = ServiceConfig::default();
    let codecs = CodecRegistry::shipped().context("the shipped codecs")?;
    let matching = codecs
        .learned(&config.matching_codec)
        .cloned()
        .context("the default matching codec is shipped")?;
    let rules = AcceptRules::shipped();
    let mut team = TeamMap::with_matching_codec(config.merge.clone(), matching);
    let (mut decode, mut merge, mut warm) = (Vec::new(), Vec::new(), Vec::new());
    let bar = crate::robot::bar(args.deltas, "deltas per robot")?;
    for i in 0..args.deltas {
        for r in &work.robots {
            let robot = r.robot.as_str();
            let t = Instant::now();
            let delta = accept_delta(DeltaBody::Protobuf(&r.bodies[i]), Some(robot), &rules)
                .with_context(|| format!("{robot}'s delta {}", i + 1))?;
            let ladder = delta.codec.as_ref().and_then(|c| codecs.get(&c.id));
            let (dense, codes) = decode_delta(ladder, &delta)?;
            let decoded = t.elapsed().as_secs_f64() * 1e3;
            // The writer takes the anchors, as the service's does.
            let t = Instant::now();
            let anchors = anchors(ladder, &dense.nodes, &codes);
            team.apply_anchored(&dense, AlignMode::Search, &anchors)?;
            let merged = t.elapsed().as_secs_f64() * 1e3;
            if i < args.warmup {
                warm.push(merged);
            } else {
                decode.push(decoded);
                merge.push(merged);
            }
        }
        bar.set_position(i as u64 + 1);
    }
    bar.finish_and_clear();
    Ok(MergeReport {
        robots: args.robots,
        nodes: args.nodes,
        decode: StageTimes::of(decode),
        merge: StageTimes::of(merge),
        warmup_merge: StageTimes::of(warm),
        map_nodes: team.map().len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every delta past the warm-up is timed once, each stage took some
    /// time, and the map holds the robots' objects.
    #[test]
    fn a_small_team_is_merged_and_timed() {
        let args = MergeBenchArgs {
            robots: 3,
            deltas: 8,
            nodes: 10,
            warmup: 2,
            seed: 7,
            json: None,
        };
        let r = measure(&args).unwrap();
        assert_eq!(
            (r.merge.deltas, r.decode.deltas, r.warmup_merge.deltas),
            (18, 18, 6)
        );
        assert!(r.merge.mean_ms > 0.0 && r.decode.mean_ms > 0.0);
        assert!(r.merge.p50_ms <= r.merge.p99_ms);
        assert!(r.map_nodes > 0);
    }

    #[test]
    fn the_warm_up_must_leave_deltas_to_time() {
        let args = MergeBenchArgs {
            robots: 1,
            deltas: 3,
            nodes: 5,
            warmup: 3,
            seed: 7,
            json: None,
        };
        assert!(measure(&args).is_err());
    }
}

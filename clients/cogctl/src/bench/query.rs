//! `cogctl bench query`: fills a server's map with `--nodes` clustered
//! nodes (one robot, raw features, 1 m apart so none fuse), then asks
//! `--queries` top-k queries over REST one at a time, each twice: `exact`
//! (every row ranked) and as the service answers by default (over its ANN
//! index's candidates once the map is large enough: it first waits for the
//! index to hold every node). Then the same queries on the service's query
//! engine and on an ANN index of its own in this process. It writes, for
//! the anchors to run on the very same vectors:
//!
//! - `base.f32`: the nodes' features as the service holds them (each delta's
//!   bytes through the service's own accept path, then normalised as the
//!   team map does), row i = node i, little-endian f32;
//! - `queries.f32`: the queries;
//! - `cograph.json`: the answers (node ids per query), latency p50/p99 and
//!   the fill rate, for each way of answering.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use cograph_core::graph::{Feature, GraphDelta, Node, RobotName};
use cograph_core::merge::{AnnIndex, AnnParams, QueryIndex, ScanMode};
use cograph_core::shipped;
use cograph_core::wire::api::QueryRequest;
use cograph_core::wire::{AcceptRules, DeltaBody, accept_delta, encode_delta};
use serde::Serialize;

use crate::server_arg::ServerArg;
use crate::stress::load::percentile;
use cograph_core::simulation::clustered;

/// Options of `cogctl bench query`.
#[derive(Args, Debug)]
pub struct QueryBenchArgs {
    /// The service (its map should be empty).
    #[command(flatten)]
    pub server: ServerArg,
    /// The server's process id, to report its resident memory (Linux).
    #[arg(long)]
    pub server_pid: Option<u32>,
    /// Nodes to fill the map with.
    #[arg(long, default_value_t = 10_000)]
    pub nodes: usize,
    /// Nodes per delta while filling.
    #[arg(long, default_value_t = 2_000)]
    pub batch: usize,
    /// Queries to time (after 10 untimed ones).
    #[arg(long, default_value_t = 200)]
    pub queries: usize,
    /// Results per query.
    #[arg(long, default_value_t = 10)]
    pub k: usize,
    /// The robot that sends the nodes (it must be new to the server).
    #[arg(long, default_value = "bench")]
    pub robot: String,
    /// Seed of the features and the queries.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Folder for base.f32, queries.f32 and cograph.json (made if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Longest wait for the service's ANN index to hold every node before
    /// the queries, seconds (it builds in the background).
    #[arg(long, default_value_t = 3600)]
    pub ann_wait: u64,
}

/// What `cogctl bench query` measured (`cograph.json`).
#[derive(Debug, Serialize)]
pub struct QueryBenchReport {
    /// Nodes in the map.
    pub nodes: usize,
    /// Feature dimension.
    pub dim: usize,
    /// Results per query.
    pub k: usize,
    /// Seconds the fill took.
    pub fill_seconds: f64,
    /// Nodes stored per second while filling.
    pub fill_nodes_per_second: f64,
    /// Query latency over REST with `exact`, median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Whether the service answered the default queries from its ANN index
    /// (the map is at least its `ann_min_nodes`).
    pub ann_used: bool,
    /// Seconds from the end of the fill until the service's ANN index held
    /// every node (when used).
    pub ann_wait_seconds: Option<f64>,
    /// Query latency over REST as the service answers by default, median, ms.
    pub default_p50_ms: f64,
    /// 99th percentile, ms.
    pub default_p99_ms: f64,
    /// The default queries' answers.
    pub default_results: Vec<Vec<cograph_core::graph::NodeId>>,
    /// The same queries on the service's query engine in this process, over
    /// the same rows (no HTTP, no JSON), median, ms.
    pub engine_p50_ms: f64,
    /// 99th percentile, ms.
    pub engine_p99_ms: f64,
    /// The ANN index (the service's default parameters) built in this
    /// process over the same rows: seconds to build it.
    pub engine_ann_build_seconds: f64,
    /// Its queries (candidates, then the exact ranking of those), median, ms.
    pub engine_ann_p50_ms: f64,
    /// 99th percentile, ms.
    pub engine_ann_p99_ms: f64,
    /// Its answers.
    pub engine_ann_results: Vec<Vec<cograph_core::graph::NodeId>>,
    /// The server's resident memory once it has settled after the queries
    /// (with --server-pid): [`settled_rss`], not a moment of the save that
    /// follows a fill.
    pub server_rss_bytes: Option<u64>,
    /// The most it held at any time (`VmHWM`), the save's copy included.
    pub server_rss_peak_bytes: Option<u64>,
    /// Each timed `exact` query's answer: node ids (= rows of base.f32),
    /// best first.
    pub results: Vec<Vec<cograph_core::graph::NodeId>>,
}

/// Runs `cogctl bench query`.
pub fn run(a: QueryBenchArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.nodes >= 1 && a.batch >= 1 && a.k >= 1,
        "--nodes, --batch and --k must be positive"
    );
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let client = a.server.client()?;
    let rt = tokio::runtime::Runtime::new()?;
    let robot = RobotName::new(&a.robot)?;
    if rt
        .block_on(client.robots())?
        .robots
        .iter()
        .any(|r| r.robot == a.robot)
    {
        bail!(
            "robot {} is already on the server: bench an empty map",
            a.robot
        );
    }
    let table = shipped::table();
    let (fill_seconds, dim) = rt.block_on(fill(&client, &robot, &a, &table))?;
    let queries = clustered(&table, a.queries + WARMUP, a.seed ^ 0x9e37_79b9);
    write_rows(
        &a.out.join("queries.f32"),
        queries[WARMUP..].iter().map(|q| q.1.as_slice()),
    )?;
    let min = rt.block_on(client.info())?.ann_min_nodes;
    let ann_used = min > 0 && a.nodes >= min;
    let ann_wait_seconds = if ann_used {
        Some(rt.block_on(wait_for_ann(&client, a.nodes, a.ann_wait))?)
    } else {
        None
    };
    let mut exact = Timed::default();
    let mut default = Timed::default();
    let bar = crate::robot::bar(queries.len(), "queries")?;
    for (i, (_, q)) in queries.iter().enumerate() {
        for (timed, exact_flag) in [(&mut exact, true), (&mut default, false)] {
            let req = QueryRequest {
                embedding: q.clone(),
                text: None,
                k: a.k,
                robot: None,
                near: None,
                at: None,
                exact: exact_flag,
            };
            let started = Instant::now();
            let answer = rt.block_on(client.query(&req))?;
            let took = started.elapsed().as_secs_f64() * 1e3;
            if i >= WARMUP {
                let ids = answer.results.iter().filter_map(|r| r.members.first());
                timed.push(took, ids.map(|m| m.node).collect());
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let rows = load_rows(&a, dim)?;
    let engine = engine_ms(&rows, a.k, &queries[WARMUP..]);
    let ann = engine_ann(&rows, a.k, &queries[WARMUP..]);
    let server_rss_bytes = a.server_pid.and_then(settled_rss);
    let report = QueryBenchReport {
        nodes: a.nodes,
        dim,
        k: a.k,
        fill_seconds,
        fill_nodes_per_second: a.nodes as f64 / fill_seconds,
        p50_ms: exact.percentile(0.5),
        p99_ms: exact.percentile(0.99),
        ann_used,
        ann_wait_seconds,
        default_p50_ms: default.percentile(0.5),
        default_p99_ms: default.percentile(0.99),
        default_results: default.results,
        engine_p50_ms: percentile(&engine, 0.5),
        engine_p99_ms: percentile(&engine, 0.99),
        engine_ann_build_seconds: ann.1,
        engine_ann_p50_ms: ann.0.percentile(0.5),
        engine_ann_p99_ms: ann.0.percentile(0.99),
        engine_ann_results: ann.0.results,
        server_rss_bytes,
        server_rss_peak_bytes: a.server_pid.and_then(|p| status_bytes(p, "VmHWM:")),
        results: exact.results,
    };
    println!(
        "{} nodes: filled in {:.1} s ({:.0} nodes/s); exact query p50 {:.2} ms, p99 {:.2} ms \
         over REST, {:.2} ms, {:.2} ms in-process; default query (ANN {}) p50 {:.2} ms over \
         REST; ANN in-process p50 {:.3} ms, built in {:.1} s",
        report.nodes,
        report.fill_seconds,
        report.fill_nodes_per_second,
        report.p50_ms,
        report.p99_ms,
        report.engine_p50_ms,
        report.engine_p99_ms,
        if report.ann_used { "on" } else { "off" },
        report.default_p50_ms,
        report.engine_ann_p50_ms,
        report.engine_ann_build_seconds,
    );
    std::fs::write(a.out.join("cograph.json"), serde_json::to_vec(&report)?)?;
    Ok(())
}

/// Untimed queries first (connections, caches).
const WARMUP: usize = 10;

// Sends the nodes in deltas of `batch`, writing each node's feature as the
// service will hold it to base.f32; seconds taken and the dimension.
async fn fill(
    client: &cograph_client::Client,
    robot: &RobotName,
    a: &QueryBenchArgs,
    table: &cograph_core::table::EmbeddingTable,
) -> anyhow::Result<(f64, usize)> {
    let features = clustered(table, a.nodes, a.seed);
    let vocabulary = shipped::vocabulary();
    let rules = AcceptRules::shipped();
    let side = (a.nodes as f64).sqrt().ceil() as usize;
    let mut base = std::io::BufWriter::new(std::fs::File::create(a.out.join("base.f32"))?);
    let bar = crate::robot::bar(a.nodes, "nodes sent")?;
    let started = Instant::now();
    for (seq, chunk) in features.chunks(a.batch).enumerate() {
        let first = seq * a.batch;
        let mut delta = GraphDelta::new(robot.clone(), seq as u64 + 1);
        delta.nodes = chunk
            .iter()
            .enumerate()
            .map(|(j, (row, f))| {
                let i = first + j;
                Node {
                    id: i as cograph_core::graph::NodeId,
                    position: [(i % side) as f32, (i / side) as f32, 0.5],
                    size: [0.4, 0.4, 0.4],
                    label: table.classes[table.rows[*row].class].name.clone(),
                    feature: Feature::Dense(f.clone()),
                }
            })
            .collect();
        let bytes = encode_delta(&delta, &vocabulary)?;
        // The service's view of these nodes: the quantized wire features
        // through its accept path, in id order, normalised as it does.
        let mut held = accept_delta(DeltaBody::Protobuf(&bytes), Some(robot.as_str()), &rules)?;
        held.nodes.sort_by_key(|n| n.id);
        for n in &mut held.nodes {
            n.feature.normalize();
            if let Some(f) = n.feature.dense() {
                for x in f.iter() {
                    base.write_all(&x.to_le_bytes())?;
                }
            }
        }
        client
            .push_protobuf(robot.as_str(), bytes)
            .await
            .with_context(|| format!("delta {}", seq + 1))?;
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    base.flush()?;
    Ok((started.elapsed().as_secs_f64(), rules.dim))
}

/// Latencies (ms) and answers of one way of querying.
#[derive(Default)]
struct Timed {
    ms: Vec<f64>,
    results: Vec<Vec<cograph_core::graph::NodeId>>,
}

impl Timed {
    fn push(&mut self, ms: f64, ids: Vec<cograph_core::graph::NodeId>) {
        self.ms.push(ms);
        self.results.push(ids);
    }

    fn percentile(&self, q: f64) -> f64 {
        let mut ms = self.ms.clone();
        ms.sort_by(f64::total_cmp);
        percentile(&ms, q)
    }
}

// Waits until the service's ANN index holds `nodes` nodes (its
// `cograph_ann_nodes` gauge); the seconds waited.
async fn wait_for_ann(
    client: &cograph_client::Client,
    nodes: usize,
    limit: u64,
) -> anyhow::Result<f64> {
    let started = Instant::now();
    let spinner = indicatif::ProgressBar::new_spinner();
    loop {
        let metrics = client.metrics().await?;
        let held = metrics
            .lines()
            .find_map(|l| l.strip_prefix("cograph_ann_nodes "))
            .and_then(|v| v.trim().parse::<f64>().ok())
            .unwrap_or(0.0) as usize;
        spinner.set_message(format!(
            "the service's ANN index holds {held} of {nodes} nodes"
        ));
        spinner.tick();
        if held >= nodes {
            spinner.finish_and_clear();
            return Ok(started.elapsed().as_secs_f64());
        }
        if started.elapsed().as_secs() >= limit {
            bail!("the service's ANN index holds {held} of {nodes} nodes after {limit} s");
        }
        tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    }
}

// base.f32 as a `QueryIndex`, row i = id i.
fn load_rows(a: &QueryBenchArgs, dim: usize) -> anyhow::Result<QueryIndex> {
    let base = std::fs::read(a.out.join("base.f32"))?;
    let mut index = QueryIndex::default();
    for (i, row) in base.chunks_exact(dim * 4).enumerate() {
        let f: Vec<f32> = row
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        index.upsert(i as u64, &f);
    }
    Ok(index)
}

// The queries' latencies (sorted, ms) on the rows: the service's scan
// without the transport.
fn engine_ms(index: &QueryIndex, k: usize, queries: &[(usize, Vec<f32>)]) -> Vec<f64> {
    let rows = index.snapshot();
    let mut ms: Vec<f64> = queries
        .iter()
        .map(|(_, q)| {
            let started = Instant::now();
            std::hint::black_box(rows.top_k(q, k, None, ScanMode::default()));
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    ms
}

// An ANN index of the rows with the service's default parameters, and the
// queries as the service runs them over it (its candidates, then the
// exact ranking of those); and the seconds its build took.
fn engine_ann(index: &QueryIndex, k: usize, queries: &[(usize, Vec<f32>)]) -> (Timed, f64) {
    let rows = index.snapshot();
    let ann = AnnIndex::new(AnnParams::default());
    let started = Instant::now();
    ann.follow(&rows);
    let build = started.elapsed().as_secs_f64();
    let mut timed = Timed::default();
    for (_, q) in queries {
        let started = Instant::now();
        let slots: Vec<usize> = ann
            .candidates(q, k)
            .into_iter()
            .filter_map(|id| index.slot(id))
            .collect();
        let hits = rows.top_k(q, k, Some(&slots), ScanMode::default());
        let ms = started.elapsed().as_secs_f64() * 1e3;
        timed.push(
            ms,
            hits.iter()
                .map(|h| h.id as cograph_core::graph::NodeId)
                .collect(),
        );
    }
    (timed, build)
}

// A `/proc/{pid}/status` line's figure (`VmRSS:`, `VmHWM:`) in bytes.
fn status_bytes(pid: u32, field: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// Readings a second apart that must agree for the RSS to count as settled.
const SETTLED_READINGS: usize = 5;
/// Longest wait for it, in readings.
const MAX_READINGS: usize = 120;

/// VmRSS of process `pid` once it is steady: the last of
/// [`SETTLED_READINGS`] readings a second apart within 1% of each other, or
/// the last reading after [`MAX_READINGS`]. After a fill the server saves
/// the map once it is idle, a copy of about 0.7 KB a node held for seconds:
/// a reading at one moment measured that copy or not by chance.
fn settled_rss(pid: u32) -> Option<u64> {
    let mut readings: Vec<u64> = Vec::new();
    for _ in 0..MAX_READINGS {
        readings.push(status_bytes(pid, "VmRSS:")?);
        let recent = &readings[readings.len().saturating_sub(SETTLED_READINGS)..];
        if is_settled(recent) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_secs(1));
    }
    readings.last().copied()
}

// Whether `recent` holds SETTLED_READINGS readings within 1% of each other.
fn is_settled(recent: &[u64]) -> bool {
    let (Some(lo), Some(hi)) = (recent.iter().min(), recent.iter().max()) else {
        return false;
    };
    recent.len() >= SETTLED_READINGS && (hi - lo) * 100 <= *lo
}

fn write_rows<'a>(
    path: &std::path::Path,
    rows: impl Iterator<Item = &'a [f32]>,
) -> anyhow::Result<()> {
    let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
    for r in rows {
        for x in r {
            w.write_all(&x.to_le_bytes())?;
        }
    }
    w.flush()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_is_settled_only_after_enough_readings_that_agree() {
        let steady = [1000, 1005, 1002, 1009, 1001];
        assert!(is_settled(&steady));
        // Too few readings, or a save's copy still being freed.
        assert!(!is_settled(&steady[1..]));
        assert!(!is_settled(&[1400, 1200, 1000, 1000, 1000]));
        assert!(!is_settled(&[]));
    }
}

//! `cogctl bench query`: fills a server's map with `--nodes` clustered
//! nodes (one robot, raw features, 1 m apart so none fuse), then asks
//! `--queries` top-k queries over REST one at a time. It writes, for the
//! anchors to run on the very same vectors:
//!
//! - `base.f32`: the nodes' features as the service holds them (each delta's
//!   bytes through the service's own accept path, then normalised as the
//!   team map does), row i = node i, little-endian f32;
//! - `queries.f32`: the queries;
//! - `cograph.json`: the answers (node ids per query), latency p50/p99 and
//!   the fill rate.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use cograph_core::graph::{Feature, GraphDelta, Node, RobotName};
use cograph_core::merge::{QueryIndex, ScanMode};
use cograph_core::shipped;
use cograph_core::wire::api::QueryRequest;
use cograph_core::wire::{AcceptRules, DeltaBody, accept_delta, encode_delta};
use serde::Serialize;

use super::vectors::clustered;
use crate::service::ServerArg;
use crate::stress::load::percentile;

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
    /// Query latency over REST, median, ms.
    pub p50_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// The same queries on the service's query engine in this process, over
    /// the same rows (no HTTP, no JSON), median, ms.
    pub engine_p50_ms: f64,
    /// 99th percentile, ms.
    pub engine_p99_ms: f64,
    /// The server's resident memory after the queries (with --server-pid).
    pub server_rss_bytes: Option<u64>,
    /// Each timed query's answer: node ids (= rows of base.f32), best first.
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
    let mut ms = Vec::with_capacity(a.queries);
    let mut results = Vec::with_capacity(a.queries);
    let bar = crate::robot::bar(queries.len(), "queries")?;
    for (i, (_, q)) in queries.iter().enumerate() {
        let req = QueryRequest {
            embedding: q.clone(),
            text: None,
            k: a.k,
            robot: None,
            near: None,
            at: None,
        };
        let started = Instant::now();
        let answer = rt.block_on(client.query(&req))?;
        let took = started.elapsed().as_secs_f64() * 1e3;
        bar.inc(1);
        if i < WARMUP {
            continue;
        }
        ms.push(took);
        results.push(
            answer
                .results
                .iter()
                .filter_map(|r| r.members.first().map(|m| m.node))
                .collect(),
        );
    }
    bar.finish_and_clear();
    ms.sort_by(f64::total_cmp);
    let engine = engine_ms(&a, dim, &queries[WARMUP..])?;
    let report = QueryBenchReport {
        nodes: a.nodes,
        dim,
        k: a.k,
        fill_seconds,
        fill_nodes_per_second: a.nodes as f64 / fill_seconds,
        p50_ms: percentile(&ms, 0.5),
        p99_ms: percentile(&ms, 0.99),
        engine_p50_ms: percentile(&engine, 0.5),
        engine_p99_ms: percentile(&engine, 0.99),
        server_rss_bytes: a.server_pid.and_then(rss_bytes),
        results,
    };
    println!(
        "{} nodes: filled in {:.1} s ({:.0} nodes/s); query p50 {:.2} ms, p99 {:.2} ms over \
         REST, {:.2} ms, {:.2} ms in-process",
        report.nodes,
        report.fill_seconds,
        report.fill_nodes_per_second,
        report.p50_ms,
        report.p99_ms,
        report.engine_p50_ms,
        report.engine_p99_ms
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
            if let Feature::Dense(f) = &mut n.feature {
                cograph_core::vector::normalize(f);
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

// The queries' latencies (sorted, ms) on a `QueryIndex` of base.f32 built
// in this process: the service's scan without the transport.
fn engine_ms(
    a: &QueryBenchArgs,
    dim: usize,
    queries: &[(usize, Vec<f32>)],
) -> anyhow::Result<Vec<f64>> {
    let base = std::fs::read(a.out.join("base.f32"))?;
    let mut index = QueryIndex::default();
    for (i, row) in base.chunks_exact(dim * 4).enumerate() {
        let f: Vec<f32> = row
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        index.upsert(i as u64, &f);
    }
    let rows = index.snapshot();
    let mut ms: Vec<f64> = queries
        .iter()
        .map(|(_, q)| {
            let started = Instant::now();
            std::hint::black_box(rows.top_k(q, a.k, None, ScanMode::default()));
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    ms.sort_by(f64::total_cmp);
    Ok(ms)
}

// VmRSS of process `pid`, from /proc.
fn rss_bytes(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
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

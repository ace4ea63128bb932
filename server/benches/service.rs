//! Ingest and query cost of the service, in process, over a real SQLite file.
//!
//! `cargo bench -p cograph-server --bench service` prints, for global maps of
//! 1k and 10k nodes, deltas per second and p50/p99 latency of 50-node coded
//! deltas from an aligned robot (decode, merge, one transaction with
//! `synchronous = FULL`), and query latency (k = 5) at 1k, 10k and 100k nodes.
//! `BENCH_QUICK=1` stops at 10k.

use std::time::{Duration, Instant};

use cograph_core::codec::FeatureCodec;
use cograph_core::graph::{Feature, GraphDelta, Node, RobotName};
use cograph_core::shipped;
use cograph_core::table::EmbeddingTable;
use cograph_core::wire::api::QueryRequest;
use cograph_core::wire::encode_delta;
use cograph_server::ServiceConfig;
use cograph_server::service::DeltaBody;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const ROWS: &str = include_str!("../../data/embeddings/rows.tsv");
const EMB: &[u8] = include_bytes!("../../data/embeddings/embeddings.f32");

struct World {
    table: EmbeddingTable,
    codec: FeatureCodec,
    rng: ChaCha8Rng,
}

impl World {
    // A coded delta of `n` nodes at random places in a 1 km square, ids from `first`.
    fn delta(&mut self, robot: &str, seq: u64, first: u32, n: usize, heading: f32) -> Vec<u8> {
        let mut d = GraphDelta::new(RobotName::new(robot).unwrap(), seq);
        d.heading = Some(heading);
        d.codec = Some(self.codec.tag().clone());
        for i in 0..n {
            let row = self.rng.random_range(0..self.table.rows.len());
            let code = self.codec.encode(self.table.embedding(row)).unwrap();
            d.nodes.push(Node {
                id: first + i as u32,
                position: [
                    self.rng.random_range(0.0..1000.0),
                    self.rng.random_range(0.0..1000.0),
                    self.rng.random_range(0.0..2.0),
                ],
                size: [0.5; 3],
                label: self.table.classes[self.table.rows[row].class].name.clone(),
                feature: Feature::Code(code),
            });
        }
        encode_delta(&d, &shipped::vocabulary()).unwrap()
    }
}

fn pct(v: &mut [Duration], q: f64) -> f64 {
    v.sort();
    v[((v.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e3
}

// Grows the map to `to` nodes; `next` is the next free node id.
async fn grow(
    service: &cograph_server::MapService,
    w: &mut World,
    seq: &mut u64,
    next: &mut u32,
    to: usize,
) {
    let mut have = service.map(false).await.nodes.len();
    while have < to {
        let n = (to - have).min(2000);
        *seq += 1;
        let body = w.delta("anchor", *seq, *next, n, 0.0);
        service
            .upload(None, DeltaBody::Protobuf(&body))
            .await
            .unwrap();
        have += n;
        *next += n as u32;
    }
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let quick = std::env::var("BENCH_QUICK").is_ok();
    let mut w = World {
        table: EmbeddingTable::parse(ROWS, shipped::VOCAB_JSON, EMB).unwrap(),
        codec: shipped::codec(shipped::DEFAULT_CODEC).unwrap().unwrap(),
        rng: ChaCha8Rng::seed_from_u64(7),
    };
    let dir = tempfile::tempdir().unwrap();
    // The bench measures the service's own speed: no per-robot rate limit.
    let config = ServiceConfig {
        max_deltas_per_second: 0,
        ..ServiceConfig::default()
    };
    let service = cograph_server::open(&dir.path().join("bench.db"), config)
        .await
        .unwrap();
    let mut seq = 0;
    let mut next = 1;
    let sizes: &[usize] = if quick {
        &[1000, 10_000]
    } else {
        &[1000, 10_000, 100_000]
    };
    println!(
        "machine: {} cores; {}",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        std::env::consts::ARCH
    );
    for &size in sizes {
        grow(&service, &mut w, &mut seq, &mut next, size).await;
        let nodes = service.map(false).await.nodes.len();
        if size <= 10_000 {
            // Ingest: 50-node coded deltas of the aligned robot (decode, fuse
            // against the nodes within d_merge, store).
            let mut lat = Vec::new();
            let start = Instant::now();
            let deltas = 100;
            for _ in 0..deltas {
                seq += 1;
                let body = w.delta("anchor", seq, next, 50, 0.0);
                next += 50;
                let t = Instant::now();
                service
                    .upload(None, DeltaBody::Protobuf(&body))
                    .await
                    .unwrap();
                lat.push(t.elapsed());
            }
            let rate = deltas as f64 / start.elapsed().as_secs_f64();
            println!(
                "ingest, map of {nodes:>6} nodes: {rate:7.1} deltas/s  p50 {:6.2} ms  p99 {:6.2} ms",
                pct(&mut lat, 0.5),
                pct(&mut lat, 0.99)
            );
        }
        let mut lat = Vec::new();
        for i in 0..200 {
            let row = (i * 37) % w.table.rows.len();
            let q = QueryRequest {
                embedding: w.table.embedding(row).to_vec(),
                text: None,
                k: 5,
                robot: None,
                near: None,
                at: None,
                exact: false,
            };
            let t = Instant::now();
            service.query(q).await.unwrap();
            lat.push(t.elapsed());
        }
        println!(
            "query,  map of {nodes:>6} nodes:                 p50 {:6.2} ms  p99 {:6.2} ms",
            pct(&mut lat, 0.5),
            pct(&mut lat, 0.99)
        );
    }
    service.close().await;
}

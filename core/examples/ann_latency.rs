//! Times the ANN index in this process, with no server beside it: an
//! `AnnIndex` over N clustered float rows (the shipped table's rows plus
//! noise, `simulation::clustered`, as `cogctl bench query` draws them),
//! then top-10 queries drawn the same way, each its candidates and the
//! exact ranking of those, as the service runs them. Three rounds of
//! 200 queries, each round's p50, then the answers' recall@10 against the
//! exact scan of every row (untimed); a quick A/B of the index's code from
//! one commit to another (`cogctl bench query` times the same while the
//! server it filled may still be saving).
//!
//! `cargo run --release -p cograph-core --example ann_latency -- [ROWS]`
//! (default 100000)

use std::time::Instant;

use cograph_core::merge::query_index::{QueryIndex, ScanMode};
use cograph_core::merge::{AnnIndex, AnnParams};
use cograph_core::simulation::clustered;

fn main() {
    let arg = std::env::args().nth(1);
    let n = match arg.as_deref().map(str::parse::<usize>) {
        None => 100_000,
        Some(Ok(n)) if n > 0 => n,
        _ => {
            eprintln!("usage: ann_latency [ROWS] (a positive number; default 100000)");
            std::process::exit(2);
        }
    };
    let table = cograph_core::shipped::table();
    let mut index = QueryIndex::default();
    for (i, (_, f)) in clustered(&table, n, 1).iter().enumerate() {
        index.upsert(i as u64, f);
    }
    let rows = index.snapshot();
    let ann = AnnIndex::new(AnnParams::default());
    let started = Instant::now();
    ann.follow(&rows);
    println!(
        "{n} rows: {} lists, built in {:.2} s",
        ann.lists(),
        started.elapsed().as_secs_f64()
    );
    let queries = clustered(&table, 600, 9);
    let answer = |q: &[f32]| {
        let slots: Vec<usize> = ann
            .candidates(q, 10)
            .into_iter()
            .filter_map(|id| index.slot(id))
            .collect();
        rows.top_k(q, 10, Some(&slots), ScanMode::default())
    };
    for (round, qs) in queries.chunks(200).enumerate() {
        let mut ms: Vec<f64> = qs
            .iter()
            .map(|(_, q)| {
                let started = Instant::now();
                std::hint::black_box(answer(q));
                started.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        ms.sort_by(f64::total_cmp);
        println!("round {round}: p50 {:.3} ms", ms[ms.len() / 2]);
    }
    let (mut found, mut wanted) = (0, 0);
    for (_, q) in &queries {
        let exact = rows.top_k(q, 10, None, ScanMode::Exact);
        let got = answer(q);
        found += got
            .iter()
            .filter(|g| exact.iter().any(|e| e.id == g.id))
            .count();
        wanted += exact.len();
    }
    println!("recall@10 {:.4}", found as f64 / wanted.max(1) as f64);
}

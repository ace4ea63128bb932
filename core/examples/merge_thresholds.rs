//! Measures what τ_sim has to separate: the cosine between two views
//! (description rows) of the same indoor class, and between views of
//! different indoor classes, raw and after the default codec.
//!
//! `cargo run --release -p cograph-core --example merge_thresholds`

use cograph_core::codec::FeatureCodec;
use cograph_core::shipped;
use cograph_core::table::{Domain, EmbeddingTable, RowKind};
use cograph_core::vector::dot;

const ROWS: &str = include_str!("../../data/embeddings/rows.tsv");
const VOCAB: &str = include_str!("../../data/embeddings/vocab.json");
const EMB: &[u8] = include_bytes!("../../data/embeddings/embeddings.f32");

fn percentiles(name: &str, v: &mut [f32]) {
    v.sort_by(f32::total_cmp);
    let p = |q: f32| v[((v.len() - 1) as f32 * q) as usize];
    println!(
        "{name:<34} n={:>7}  p1 {:.3}  p5 {:.3}  p10 {:.3}  p50 {:.3}  p90 {:.3}  p95 {:.3}  p99 {:.3}",
        v.len(),
        p(0.01),
        p(0.05),
        p(0.10),
        p(0.5),
        p(0.9),
        p(0.95),
        p(0.99)
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let t = EmbeddingTable::parse(ROWS, VOCAB, EMB)?;
    let codec: FeatureCodec = shipped::codec(shipped::DEFAULT_CODEC).ok_or("codec")??;
    let rows: Vec<usize> = (0..t.rows.len())
        .filter(|&i| {
            t.rows[i].kind == RowKind::Description
                && t.classes[t.rows[i].class].domain == Domain::Indoor
        })
        .collect();
    let raw: Vec<&[f32]> = rows.iter().map(|&i| t.embedding(i)).collect();
    let flat: Vec<f32> = raw.iter().flat_map(|r| r.iter().copied()).collect();
    let codes = codec.encode_batch(&flat, rows.len())?;
    let dec = codec.decode_batch(codec.tag(), &codes, rows.len())?;
    let decoded: Vec<&[f32]> = dec.chunks_exact(t.dim).collect();
    for (name, f) in [("raw", &raw), ("decoded", &decoded)] {
        let (mut same, mut diff) = (Vec::new(), Vec::new());
        for a in 0..rows.len() {
            for b in a + 1..rows.len() {
                let c = dot(f[a], f[b]);
                if t.rows[rows[a]].class == t.rows[rows[b]].class {
                    same.push(c);
                } else {
                    diff.push(c);
                }
            }
        }
        percentiles(&format!("{name}: same class, two views"), &mut same);
        percentiles(&format!("{name}: different classes"), &mut diff);
    }
    let (mut same, mut diff) = (Vec::new(), Vec::new());
    for a in 0..rows.len() {
        for b in 0..rows.len() {
            if a == b {
                continue;
            }
            let c = dot(raw[a], decoded[b]);
            if t.rows[rows[a]].class == t.rows[rows[b]].class {
                same.push(c);
            } else {
                diff.push(c);
            }
        }
    }
    percentiles("raw × decoded: same class", &mut same);
    percentiles("raw × decoded: different classes", &mut diff);
    Ok(())
}

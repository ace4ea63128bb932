//! Codec speed: encode and decode per node, one at a time and batched; the
//! validation of the 3-number code alone; and the default ladder's encode,
//! validation and tier choice over description rows (what a robot observes).

use std::hint::black_box;

use cograph_core::codec::{CodecLadder, CompressionPolicy, Compressor, FeatureCodec};
use cograph_core::table::{EmbeddingTable, RowKind};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

const CODEC: &[u8] = include_bytes!("../../data/codecs/minilm-indoor-k3.safetensors");

fn table() -> EmbeddingTable {
    EmbeddingTable::parse(
        include_str!("../../data/embeddings/rows.tsv"),
        include_str!("../../data/embeddings/vocab.json"),
        include_bytes!("../../data/embeddings/embeddings.f32"),
    )
    .expect("shipped table")
}

fn features(n: usize) -> Vec<f32> {
    let t = table();
    (0..n)
        .flat_map(|i| t.embedding(i % t.rows.len()).to_vec())
        .collect()
}

// `n` description rows, cycling: captions of views, the hardest rows.
fn descriptions(n: usize) -> Vec<f32> {
    let t = table();
    let rows: Vec<usize> = (0..t.rows.len())
        .filter(|&i| t.rows[i].kind == RowKind::Description)
        .collect();
    (0..n)
        .flat_map(|i| t.embedding(rows[i % rows.len()]).to_vec())
        .collect()
}

fn bench(c: &mut Criterion) {
    let codec = FeatureCodec::from_bytes(CODEC).expect("shipped codec");
    let one = features(1);
    let mut g = c.benchmark_group("codec/single");
    g.throughput(Throughput::Elements(1));
    g.bench_function("encode", |b| {
        b.iter(|| codec.encode(black_box(&one)).unwrap())
    });
    let code = codec.encode(&one).unwrap();
    g.bench_function("decode", |b| {
        b.iter(|| codec.decode(codec.tag(), black_box(&code)).unwrap())
    });
    // A code not seen before: the decoder runs (the one above is looked up).
    g.bench_function("decode (new code)", |b| {
        b.iter(|| {
            codec.forget_decoded();
            codec.decode(codec.tag(), black_box(&code)).unwrap()
        })
    });
    g.finish();

    let mut g = c.benchmark_group("codec/batched");
    for n in [50usize, 1000] {
        let x = features(n);
        let codes = codec.encode_batch(&x, n).unwrap();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("encode", n), &n, |b, &n| {
            b.iter(|| codec.encode_batch(black_box(&x), n).unwrap())
        });
        g.bench_with_input(BenchmarkId::new("decode", n), &n, |b, &n| {
            b.iter(|| {
                codec
                    .decode_batch(codec.tag(), black_box(&codes), n)
                    .unwrap()
            })
        });
        g.bench_with_input(BenchmarkId::new("decode (new codes)", n), &n, |b, &n| {
            b.iter(|| {
                codec.forget_decoded();
                codec
                    .decode_batch(codec.tag(), black_box(&codes), n)
                    .unwrap()
            })
        });
        g.bench_with_input(BenchmarkId::new("encode+decode", n), &n, |b, &n| {
            b.iter(|| {
                let c = codec.encode_batch(black_box(&x), n).unwrap();
                codec.decode_batch(codec.tag(), &c, n).unwrap()
            })
        });
        let alone = CodecLadder::from(codec.clone());
        let compressor = Compressor::new(&alone, CompressionPolicy::default());
        g.bench_with_input(BenchmarkId::new("encode+validate", n), &n, |b, &n| {
            b.iter(|| compressor.encode_checked(black_box(&x), n).unwrap())
        });
    }
    g.finish();

    let ladder = cograph_core::shipped::ladder(cograph_core::shipped::DEFAULT_LADDER)
        .expect("shipped")
        .expect("the default ladder loads");
    let compressor = Compressor::new(&ladder, CompressionPolicy::default());
    let mut g = c.benchmark_group("codec/ladder");
    for n in [50usize, 1000] {
        let x = descriptions(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(BenchmarkId::new("encode+validate+tier", n), &n, |b, &n| {
            b.iter(|| compressor.encode_checked(black_box(&x), n).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

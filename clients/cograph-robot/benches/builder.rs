//! Time per frame of the graph builder (the paper's TPF) on rendered 640×480
//! frames: back-projection, association and the node and edge read-out,
//! sampling every second pixel (the default) and every pixel.
//!
//! `cargo bench -p cograph-robot --bench builder`

use std::hint::black_box;

use cograph_core::shipped;
use cograph_robot::builder::{BuilderConfig, GraphBuilder};
use cograph_robot::frames::FrameSet;
use cograph_robot::render::{RenderConfig, render};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let table = shipped::table();
    let dir = tempfile::tempdir().expect("temporary folder");
    let config = RenderConfig {
        rooms_per_robot: 2,
        ..RenderConfig::default()
    };
    render(&table, &config, dir.path(), |_, _| {}).expect("renders");
    let set = FrameSet::open(dir.path()).expect("opens");
    let frames: Vec<_> = (0..set.len())
        .map(|i| set.frame(i, table.dim).expect("frame"))
        .collect();
    let labels = shipped::vocabulary().names().to_vec();
    let mut g = c.benchmark_group("builder");
    g.sample_size(10)
        .throughput(Throughput::Elements(frames.len() as u64));
    for stride in [2usize, 1] {
        let config = BuilderConfig {
            pixel_stride: stride,
            ..BuilderConfig::default()
        };
        let name = format!("{} frames of 640x480, pixel stride {stride}", frames.len());
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut builder = GraphBuilder::new(
                    config.clone(),
                    set.camera,
                    table.dim,
                    labels.clone(),
                    set.grid.clone(),
                );
                for f in &frames {
                    builder.add_frame(black_box(f)).expect("frame builds");
                }
                builder.consolidate();
                let nodes = builder.nodes();
                black_box(builder.edges(&nodes))
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

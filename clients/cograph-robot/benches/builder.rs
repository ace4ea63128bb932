//! Time per frame of the graph builder (the paper's TPF) on rendered 640×480
//! frames, clean and under the noisy segmenter: back-projection, clusters,
//! association, contradiction and the node and edge read-out. The builder
//! sampling every second pixel (the default), every pixel, and the builder
//! of before (`BuilderConfig::label_only`) run on the same frames.
//!
//! `cargo bench -p cograph-robot --bench builder`

use std::hint::black_box;

use cograph_core::shipped;
use cograph_robot::builder::{BuilderConfig, GraphBuilder};
use cograph_robot::frames::{Frame, FrameSet};
use cograph_robot::render::{NoiseModel, RenderConfig, render};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let table = shipped::table();
    let labels = shipped::vocabulary().names().to_vec();
    for (setting, noise) in [
        ("clean", NoiseModel::clean()),
        ("noisy", NoiseModel::noisy()),
    ] {
        let dir = tempfile::tempdir().expect("temporary folder");
        let config = RenderConfig {
            rooms_per_robot: 2,
            noise,
            ..RenderConfig::default()
        };
        render(&table, &config, dir.path(), |_, _| {}).expect("renders");
        let set = FrameSet::open(dir.path()).expect("opens");
        let frames: Vec<Frame> = (0..set.len())
            .map(|i| set.frame(i, table.dim).expect("frame"))
            .collect();
        let mut g = c.benchmark_group(format!("builder {setting}"));
        g.sample_size(10)
            .throughput(Throughput::Elements(frames.len() as u64));
        let builders = [
            ("pixel stride 2", BuilderConfig::default()),
            (
                "pixel stride 1",
                BuilderConfig {
                    pixel_stride: 1,
                    ..BuilderConfig::default()
                },
            ),
            ("before (label only), stride 2", BuilderConfig::label_only()),
        ];
        for (name, config) in builders {
            let name = format!("{} frames of 640x480, {name}", frames.len());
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
}

criterion_group!(benches, bench);
criterion_main!(benches);

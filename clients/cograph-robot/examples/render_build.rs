//! Renders one run, builds its graph and prints the scores: a quick loop
//! for tuning the builder (the measured evaluation is `cogctl build eval`).
//!
//! `cargo run --release -p cograph-robot --example render_build -- SEED [WIDTH HEIGHT] [noisy]`
//! (`MISSED=1`: the objects missed; `ERRORS=1`: each object's error;
//! `VOXELS=1`: each object's voxels; `NOISE=name=value,...`: the noisy
//! model's parameters; `MAXD=M`: the builder's depth limit)

use std::time::Instant;

use cograph_core::shipped;
use cograph_robot::builder::{BuilderConfig, GraphBuilder};
use cograph_robot::eval::score;
use cograph_robot::frames::FrameSet;
use cograph_robot::render::{NoiseModel, RenderConfig, render};

fn main() {
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let seed = args.first().copied().unwrap_or(1);
    let (w, h) = (
        args.get(1).copied().unwrap_or(640) as u32,
        args.get(2).copied().unwrap_or(480) as u32,
    );
    let table = shipped::table();
    let dir = tempfile::tempdir().unwrap();
    let t = Instant::now();
    let config = RenderConfig {
        seed,
        width: w,
        height: h,
        noise: {
            let mut m = if std::env::args().any(|a| a == "noisy") {
                NoiseModel::noisy()
            } else {
                NoiseModel::clean()
            };
            // NOISE="name=value,name=value" sets parameters of the model.
            for kv in std::env::var("NOISE").unwrap_or_default().split(',') {
                if let Some((k, v)) = kv.split_once('=') {
                    m.set(k, v).unwrap();
                }
            }
            m
        },
        ..RenderConfig::default()
    };
    let truth = render(&table, &config, dir.path(), |_, _| {}).unwrap();
    println!("rendered {} frames in {:?}", truth.frames, t.elapsed());
    let set = FrameSet::open(dir.path()).unwrap();
    let mut config = BuilderConfig::default();
    if let Some(d) = std::env::var("MAXD").ok().and_then(|v| v.parse().ok()) {
        config.max_depth = d;
    }
    let mut b = GraphBuilder::new(
        config.clone(),
        set.camera,
        table.dim,
        shipped::vocabulary().names().to_vec(),
        set.grid.clone(),
    );
    let mut spent = std::time::Duration::ZERO;
    for i in 0..set.len() {
        let f = set.frame(i, table.dim).unwrap();
        let t = Instant::now();
        b.add_frame(&f).unwrap();
        spent += t.elapsed();
    }
    b.consolidate();
    if std::env::var("VOXELS").is_ok() {
        for (id, o) in b.objects() {
            let total = o.voxels.len();
            let solid = o
                .voxels
                .values()
                .filter(|v| v.solid(config.voxel_views))
                .count();
            let free: u32 = o.voxels.values().map(|v| v.free).sum();
            let hits: Vec<u32> = o.voxels.values().map(|v| v.hit).collect();
            let one = hits.iter().filter(|&&h| h == 1).count();
            println!(
                "object {id}: {total} voxels, {solid} solid, {free} free views, {one} hit once, frames {}, extent {:?}..{:?}",
                o.frames, o.min, o.max
            );
        }
    }
    let nodes = b.nodes();
    let edges = b.edges(&nodes);
    let s = score(&truth, &nodes, &edges, config.edge_distance);
    if std::env::var("WALLS").is_ok() {
        // Each edge whose true segment crosses a wall, with its nodes'
        // world positions and the grid's verdict.
        for e in &edges {
            let a = nodes.iter().find(|n| n.id == e.low()).unwrap();
            let b = nodes.iter().find(|n| n.id == e.high()).unwrap();
            let one = std::collections::BTreeSet::from([*e]);
            let pair = [a.clone(), b.clone()];
            if score(&truth, &pair, &one, config.edge_distance).edges_through_walls > 0 {
                println!(
                    "edge {} {} – {} {}: world {:?} – {:?}",
                    a.id,
                    a.label,
                    b.id,
                    b.label,
                    truth.frame.apply(a.position),
                    truth.frame.apply(b.position)
                );
            }
        }
    }
    if std::env::var("MISSED").is_ok() {
        for o in &truth.objects {
            if o.frames_seen < 5 {
                continue;
            }
            let near = nodes
                .iter()
                .filter(|n| n.label == o.object.label)
                .map(|n| {
                    let d: f32 = (0..3)
                        .map(|j| (n.position[j] - o.local_position[j]).powi(2))
                        .sum::<f32>()
                        .sqrt();
                    (d, n.size)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if std::env::var("ERRORS").is_ok()
                && let Some(n) =
                    nodes
                        .iter()
                        .filter(|n| n.label == o.object.label)
                        .min_by(|a, b| {
                            let d = |n: &&cograph_core::graph::Node| {
                                cograph_core::vector::distance(n.position, o.local_position)
                            };
                            d(a).total_cmp(&d(b))
                        })
            {
                let e: Vec<String> = (0..3)
                    .map(|j| format!("{:+.3}", n.position[j] - o.local_position[j]))
                    .collect();
                println!(
                    "{:>16} seen {:>3} err {} size {:?} true {:?}",
                    o.object.label,
                    o.frames_seen,
                    e.join(" "),
                    n.size.map(|x| (x * 100.0).round() / 100.0),
                    o.object.size.map(|x| (x * 100.0).round() / 100.0)
                );
            }
            if near.is_none_or(|(d, _)| d > 0.3) {
                println!(
                    "missed {} room {} seen {} size {:?} nearest {:?}",
                    o.object.label, o.object.room, o.frames_seen, o.object.size, near
                );
            }
        }
    }
    let mean_size: Vec<f32> = (0..3)
        .map(|j| nodes.iter().map(|n| n.size[j]).sum::<f32>() / nodes.len().max(1) as f32)
        .collect();
    println!("mean node size {mean_size:.3?}");
    println!(
        "found {}/{} median err {:?} dup {} nodes {} edges {} walls {} adj {}/{} | {:.2} ms/frame",
        s.found,
        s.eligible,
        s.median_centre_error(),
        s.duplicates,
        s.nodes,
        s.edges,
        s.edges_through_walls,
        s.adjacent_joined,
        s.adjacent_pairs,
        spent.as_secs_f64() * 1e3 / set.len() as f64
    );
}

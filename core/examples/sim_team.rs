//! Runs simulated scenes through an in-process [`TeamMap`] (no server) and
//! prints each scene's scores: a quick loop for tuning the merge. The
//! measured evaluation is `cogctl sim eval`, against a real server.
//!
//! `cargo run --release -p cograph-core --example sim_team -- SEEDS [unknown]
//! [layout=house|symmetric|twins|grid] [order=interleaved|…] [drift=X] [noise=X] [no-cells] [ROBOTS]`

use cograph_core::graph::{Feature, RobotName};
use cograph_core::merge::{AlignMode, MapQuery, MergeConfig, TeamMap};
use cograph_core::shipped;
use cograph_core::simulation::{Layout, MapNodeTruth, Order, SimConfig, Simulation};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seeds: u64 = args.first().and_then(|s| s.parse().ok()).unwrap_or(10);
    let unknown = args.iter().any(|a| a == "unknown");
    // Robots that send no explored cells (older clients, the frame builder).
    let no_cells = args.iter().any(|a| a == "no-cells");
    let value = |key: &str| {
        args.iter()
            .find_map(|a| a.strip_prefix(key).map(str::to_owned))
    };
    let layout = match value("layout=").as_deref() {
        Some("symmetric") => Layout::Symmetric,
        Some("twins") => Layout::Twins,
        Some("grid") => Layout::Grid,
        _ => Layout::House,
    };
    let order = value("order=")
        .and_then(|o| Order::ALL.into_iter().find(|x| x.as_str() == o))
        .unwrap_or_default();
    let drift: f32 = value("drift=").and_then(|x| x.parse().ok()).unwrap_or(0.0);
    let noise: f32 = value("noise=")
        .and_then(|x| x.parse().ok())
        .unwrap_or(SimConfig::default().noise);
    let robots: usize = args
        .get(1..)
        .into_iter()
        .flatten()
        .find_map(|a| a.parse().ok())
        .unwrap_or(2);
    let table = shipped::table();
    let codec = shipped::codec(shipped::DEFAULT_CODEC).unwrap().unwrap();
    for coded in [true, false] {
        let mut wrong = 0;
        let mut pending = 0;
        let mut terr = Vec::new();
        let mut yerr = Vec::new();
        let (mut dup, mut obs, mut found) = (0, 0, 0);
        let mut r5 = [0usize; 3];
        let mut nq = [0usize; 3];
        for seed in 1..=seeds {
            let sim = Simulation::generate(
                &table,
                &SimConfig {
                    seed,
                    robots,
                    heading_known: !unknown,
                    layout,
                    drift,
                    noise,
                    ..SimConfig::default()
                },
            );
            let config = MergeConfig {
                reference_robot: Some(sim.robots[0].robot.clone()),
                ..MergeConfig::default()
            };
            let mut team = TeamMap::with_matching_codec(config, codec.clone());
            // Deltas during which each robot was aligned more than 1 m off.
            let mut transient = vec![0usize; sim.robots.len()];
            for (_, d) in sim.arrivals(order) {
                let mut d = d;
                if no_cells {
                    d.explored.clear();
                }
                if coded {
                    for n in &mut d.nodes {
                        if let Feature::Dense(f) = &n.feature {
                            let c = codec.encode(f).unwrap();
                            n.feature = Feature::Dense(codec.decode(codec.tag(), &c).unwrap());
                        }
                    }
                }
                let out = team.apply(&d, AlignMode::Search).unwrap();
                if std::env::var("SIM_DEBUG").is_ok() {
                    for dec in &out.decisions {
                        println!("  delta {}#{}: {:?}", d.robot, d.seq, dec);
                    }
                }
                for (r, robot) in sim.robots.iter().enumerate() {
                    let Some(a) = team.robot(&robot.robot).and_then(|s| s.alignment()) else {
                        continue;
                    };
                    let want = sim.true_alignment(r);
                    let p = [0.0, 0.0, 0.0];
                    if cograph_core::vector::distance(a.transform.apply(p), want.apply(p)) > 1.0 {
                        transient[r] += 1;
                    }
                }
            }
            let nodes = MapNodeTruth::of_map(team.map());
            let alignments: Vec<_> = sim
                .robots
                .iter()
                .map(|r| {
                    team.robot(&r.robot)
                        .and_then(|s| s.alignment())
                        .map(|a| a.transform)
                })
                .collect();
            let queries: Vec<_> = sim
                .queries(&table)
                .into_iter()
                .map(|q| {
                    let hits = team.query(&MapQuery {
                        embedding: table.embedding(q.row).to_vec(),
                        k: 5,
                        robot: None,
                        near: None,
                        scan: Default::default(),
                        only: None,
                    });
                    let pos = hits
                        .iter()
                        .filter_map(|h| team.map().node(h.node).map(|n| n.position))
                        .collect();
                    (q, pos)
                })
                .collect();
            let s = sim.score(&nodes, &alignments, &queries);
            obs += s.observed;
            found += s.found;
            dup += s.duplicates;
            for (i, (_, v)) in s.retrieval.iter().enumerate() {
                nq[i] += v.0;
                r5[i] += v.2;
            }
            let mut line = format!(
                "seed {seed:>3} found {}/{} dup {} conf {}",
                s.found, s.observed, s.duplicates, s.conflated
            );
            for a in &s.alignments {
                match (a.translation, a.yaw_degrees) {
                    (Some(t), Some(y)) => {
                        if t > 1.0 {
                            wrong += 1;
                        }
                        terr.push(t);
                        yerr.push(y);
                        line += &format!("  {} t {:.3} yaw {:.2}", a.robot, t, y);
                    }
                    _ => {
                        pending += 1;
                        let st = team
                            .robot(&RobotName::new(a.robot.clone()).unwrap())
                            .unwrap();
                        line += &format!("  {} pending {:?}", a.robot, st.last_attempt());
                    }
                }
            }
            if transient.iter().any(|&t| t > 0) {
                line += &format!("  wrong-for-deltas {transient:?}");
            }
            println!("{line}");
        }
        terr.sort_by(f32::total_cmp);
        yerr.sort_by(f32::total_cmp);
        let med = |v: &[f32]| {
            if v.is_empty() {
                f32::NAN
            } else {
                v[v.len() / 2]
            }
        };
        println!(
            "coded={coded}: wrong {wrong} pending {pending} median t {:.3} yaw {:.2} | found {:.3} dup {:.3} | R@5 {:?}",
            med(&terr),
            med(&yerr),
            found as f32 / obs as f32,
            dup as f32 / obs as f32,
            (0..3)
                .map(|i| format!("{:.3}", r5[i] as f32 / nq[i] as f32))
                .collect::<Vec<_>>()
        );
    }
}

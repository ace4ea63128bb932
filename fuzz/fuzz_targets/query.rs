//! The query, as the service takes it: parsed, checked into a map query,
//! and ranked against a small global map. Never a panic, never more than k
//! results.
#![no_main]

use std::sync::OnceLock;

use cograph_core::graph::{Feature, GraphDelta, Node, RobotName};
use cograph_core::merge::{AlignMode, MergeConfig, TeamMap};
use cograph_core::shipped;
use cograph_core::wire::api::QueryRequest;
use cograph_core::wire::map_query;
use libfuzzer_sys::fuzz_target;

fn team() -> &'static TeamMap {
    static TEAM: OnceLock<TeamMap> = OnceLock::new();
    TEAM.get_or_init(|| {
        let table = shipped::table();
        let mut d = GraphDelta::new(RobotName::new("robot_a").expect("a valid name"), 1);
        d.heading = Some(0.0);
        for id in 1..=40u32 {
            let row = id as usize * 7;
            d.nodes.push(Node {
                id,
                position: [id as f32 * 0.7, (id % 5) as f32, 0.5],
                size: [0.4, 0.4, 0.4],
                label: table.classes[table.rows[row].class].name.clone(),
                feature: Feature::Dense(table.embedding(row).to_vec()),
            });
        }
        let codec = shipped::codec(shipped::DEFAULT_CODEC)
            .expect("shipped")
            .expect("loads");
        let mut team = TeamMap::with_matching_codec(MergeConfig::default(), codec);
        team.apply(&d, AlignMode::Search)
            .expect("a valid delta applies");
        team
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(q) = serde_json::from_slice::<QueryRequest>(data) else {
        return;
    };
    if let Ok(mq) = map_query(&q, 384, 1000) {
        assert!(team().map().query(&mq).len() <= mq.k);
    }
});

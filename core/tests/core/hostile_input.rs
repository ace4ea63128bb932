//! Hostile input, as property tests (CI runs these; the coverage-guided
//! fuzz targets in `fuzz/` drive the same calls for as long as asked):
//! JSON and protobuf deltas (through the service's accept path,
//! `accept_delta`) and query requests of any shape are refused or accepted,
//! never a panic, and nothing from the input sizes an allocation unchecked.

use std::sync::OnceLock;

use cograph_core::graph::{CoGraph, Feature, GraphDelta, Node};
use cograph_core::merge::{AlignMode, GlobalMap, MergeConfig, TeamMap};
use cograph_core::wire::api::QueryRequest;
use cograph_core::wire::{AcceptRules, DeltaBody, accept_delta, encode_delta, map_query};
use proptest::prelude::*;
use serde_json::{Value, json};

use super::fixtures::{default_codec, house_delta, rng, robot, unit, vocabulary};

const DIM: usize = 384;

// What the service does with a delta body, short of storing it: its own
// accept path, then the check against the robot's (here empty) graph.
fn take_delta(body: DeltaBody<'_>) {
    static RULES: OnceLock<AcceptRules> = OnceLock::new();
    let rules = RULES.get_or_init(AcceptRules::shipped);
    if let Ok(delta) = accept_delta(body, None, rules) {
        assert!(delta.nodes.len() <= rules.limits.max_nodes);
        let _ = CoGraph::new(delta.robot.clone()).check(&delta);
    }
}

// A valid coded delta of 30 nodes with edges, encoded.
fn good_protobuf() -> &'static [u8] {
    static BYTES: OnceLock<Vec<u8>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let d = house_delta(&mut rng(11), 30, 1, 3, true);
        let bytes = encode_delta(&d, &vocabulary()).expect("encodes");
        // The uncorrupted bytes are accepted: the corruption is what is tested.
        accept_delta(DeltaBody::Protobuf(&bytes), None, &AcceptRules::shipped())
            .expect("the good delta is accepted");
        bytes
    })
}

fn take_json_delta(bytes: &[u8]) {
    take_delta(DeltaBody::Json(bytes));
}

// A small global map to rank against.
fn map() -> &'static GlobalMap {
    static MAP: OnceLock<TeamMap> = OnceLock::new();
    MAP.get_or_init(|| {
        let mut r = rng(3);
        let mut d = GraphDelta::new(robot("robot_a"), 1);
        d.heading = Some(0.0);
        for id in 1..=40u32 {
            d.nodes.push(Node {
                id,
                position: [id as f32 * 0.7, (id % 5) as f32, 0.5],
                size: [0.4, 0.4, 0.4],
                label: "chair".into(),
                feature: Feature::Dense(unit(&mut r, DIM)),
            });
        }
        let mut team = TeamMap::with_matching_codec(MergeConfig::default(), default_codec());
        team.apply(&d, AlignMode::Search)
            .expect("a valid delta applies");
        team
    })
    .map()
}

// What the service does with a query, once its text is embedded.
fn take_query(q: &QueryRequest) {
    if let Ok(mq) = map_query(q, DIM, 1000) {
        let hits = map().query(&mq);
        assert!(hits.len() <= mq.k);
    }
}

fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<i64>().prop_map(Value::from),
        any::<f64>()
            .prop_filter("JSON numbers are finite", |x| x.is_finite())
            .prop_map(Value::from),
        Just(Value::from(u64::MAX)),
        Just(Value::from(1e300)),
        Just(Value::Null),
        ".{0,4}".prop_map(Value::from),
    ]
}

fn numbers(max: usize) -> impl Strategy<Value = Value> {
    proptest::collection::vec(number(), 0..max).prop_map(Value::from)
}

fn node() -> impl Strategy<Value = Value> {
    (
        number(),
        numbers(5),
        numbers(5),
        ".{0,80}",
        prop_oneof![numbers(400), numbers(5)],
        any::<bool>(),
    )
        .prop_map(|(id, position, size, label, values, coded)| {
            let mut n = json!({"id": id, "position": position, "size": size, "label": label});
            n[if coded { "code" } else { "feature" }] = values;
            n
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1500))]

    #[test]
    fn any_bytes_as_a_json_delta_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        take_json_delta(&bytes);
    }

    #[test]
    fn any_bytes_as_a_protobuf_delta_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        take_delta(DeltaBody::Protobuf(&bytes));
    }

    #[test]
    fn corrupted_protobuf_deltas_never_panic(
        flips in proptest::collection::vec((any::<proptest::sample::Index>(), 1..=255u8), 1..8),
        cut in any::<proptest::sample::Index>(),
    ) {
        // A real coded delta with bytes flipped and its tail cut: near
        // misses reach deeper into the decoder than random bytes do.
        let mut bytes = good_protobuf().to_vec();
        for (at, mask) in flips {
            let i = at.index(bytes.len());
            bytes[i] ^= mask;
        }
        bytes.truncate(cut.index(bytes.len() + 1).max(1));
        take_delta(DeltaBody::Protobuf(&bytes));
    }

    #[test]
    fn json_deltas_of_any_shape_never_panic(
        seq in number(),
        heading in number(),
        codec in prop_oneof![Just(json!("minilm-indoor-k3")), Just(json!({"id": "minilm-indoor-k3", "fingerprint": 1})), number()],
        nodes in proptest::collection::vec(node(), 0..6),
        edges in proptest::collection::vec(numbers(3), 0..6),
        removed in numbers(6),
    ) {
        let body = json!({
            "robot": "robot_a", "seq": seq, "heading": heading, "codec": codec,
            "nodes": nodes, "edges": edges, "removed_nodes": removed,
        });
        take_json_delta(&serde_json::to_vec(&body).unwrap());
    }

    #[test]
    fn any_bytes_as_a_query_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        if let Ok(q) = serde_json::from_slice::<QueryRequest>(&bytes) {
            take_query(&q);
        }
    }

    #[test]
    fn queries_of_any_values_never_panic(
        embedding in prop_oneof![
            proptest::collection::vec(any::<f32>(), 0..400),
            proptest::collection::vec(-1.0f32..1.0, DIM..=DIM),
        ],
        k in prop_oneof![any::<usize>(), 0usize..50],
        robot in proptest::option::of(".{0,70}"),
        near in proptest::option::of((proptest::array::uniform3(any::<f32>()), any::<f32>())),
        near_sane in proptest::option::of((proptest::array::uniform3(-30.0f32..30.0), 0.0f32..20.0)),
    ) {
        let near = near_sane.or(near).map(|(center, radius)| cograph_core::wire::api::Near { center, radius });
        take_query(&QueryRequest { embedding, text: None, k, robot, near, at: None, exact: false });
    }
}

#[test]
fn a_good_query_ranks_the_map_within_k() {
    let target = map().nodes().next().expect("the map has nodes");
    let q = QueryRequest {
        embedding: map().feature(target.id).expect("a feature").to_vec(),
        text: None,
        k: 3,
        robot: Some("robot_a".into()),
        near: None,
        at: None,
        exact: false,
    };
    let mq = map_query(&q, DIM, 1000).unwrap();
    let hits = map().query(&mq);
    assert_eq!(hits.len(), 3);
    assert_eq!(hits[0].node, target.id);
}

//! The wire format: round trips, byte count, and typed errors on bad input.

use cograph_core::codec_eval::{TIER_BLOCK_FRAMING_BYTES, TYPICAL_NODE_OVERHEAD_BYTES};
use cograph_core::graph::{CodecTag, Edge, Feature, GraphDelta, GraphError, Node};
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::{DecodeLimits, WireError, decode_delta, encode_delta};
use cograph_proto::v1 as pb;
use prost::Message;
use rand::Rng;

use super::fixtures::*;

fn round_trip(d: &GraphDelta) -> GraphDelta {
    let v = vocabulary();
    let bytes = encode_delta(d, &v).expect("encodes");
    decode_delta(&bytes, &v, &DecodeLimits::default()).expect("decodes")
}

/// Compares a decoded delta with the original within the documented
/// quantization errors (0.5 cm position, 1 cm size, int8 raw features).
fn assert_close(orig: &GraphDelta, got: &GraphDelta) {
    assert_eq!(orig.robot, got.robot);
    assert_eq!(orig.seq, got.seq);
    assert_eq!(orig.codec, got.codec);
    assert_eq!(orig.heading, got.heading);
    let mut nodes = orig.nodes.clone();
    nodes.sort_by_key(|n| n.id);
    let mut got_nodes = got.nodes.clone();
    got_nodes.sort_by_key(|n| n.id);
    assert_eq!(nodes.len(), got_nodes.len());
    for (a, b) in nodes.iter().zip(&got_nodes) {
        assert_eq!(a.id, b.id);
        assert_eq!(a.label, b.label);
        for i in 0..3 {
            // 0.5 cm of rounding plus f32 resolution far from the origin.
            let tol = 0.005 + a.position[i].abs() * f32::EPSILON;
            assert!(
                (a.position[i] - b.position[i]).abs() <= tol,
                "position {a:?} {b:?}"
            );
            assert!(
                (a.size[i] - b.size[i]).abs() <= 0.010 + 1e-6,
                "size {a:?} {b:?}"
            );
        }
        // A raw feature comes off the wire as the bytes it travelled as.
        match (&a.feature, &b.feature) {
            (Feature::Code(x), Feature::Code(y)) => assert_eq!(x, y),
            (Feature::Dense(x), Feature::Quantized(q)) => {
                let y = q.values();
                assert_eq!(x.len(), y.len());
                assert!(cograph_core::vector::cosine(x, &y) > 0.999);
            }
            _ => panic!("feature kind changed"),
        }
    }
    let sorted = |v: &[u32]| {
        let mut v = v.to_vec();
        v.sort_unstable();
        v.dedup();
        v
    };
    assert_eq!(sorted(&orig.removed_nodes), got.removed_nodes);
    let sorted_edges = |v: &[Edge]| {
        let mut v = v.to_vec();
        v.sort_unstable();
        v.dedup();
        v
    };
    assert_eq!(sorted_edges(&orig.added_edges), got.added_edges);
    assert_eq!(sorted_edges(&orig.removed_edges), got.removed_edges);
}

#[test]
fn every_field_round_trips() {
    let mut r = rng(1);
    let mut d = house_delta(&mut r, 20, 100, 3, true);
    d.seq = 42;
    d.heading = Some(-3.1);
    d.nodes[3].feature = Feature::Dense(unit(&mut r, 384));
    d.nodes[7].feature = Feature::Dense(unit(&mut r, 384));
    d.nodes[5].label = "a robot charging dock, not in the vocabulary".into();
    d.removed_nodes = vec![7_000, 3, 99, 3];
    d.removed_edges = vec![Edge::new(1, 2).unwrap(), Edge::new(9, 4).unwrap()];
    let got = round_trip(&d);
    assert_close(&d, &got);
}

#[test]
fn empty_delta_round_trips() {
    let d = GraphDelta::new(robot("r"), 1);
    let got = round_trip(&d);
    assert_eq!(got, d);
}

#[test]
fn extreme_ids_and_coordinates_round_trip() {
    let mut r = rng(2);
    let mut d = house_delta(&mut r, 4, 0, 3, false);
    d.nodes[0].id = 0;
    d.nodes[1].id = u32::MAX;
    d.nodes[2].id = u32::MAX - 1;
    d.nodes[0].position = [-81.92, -0.004, 99_999.0];
    d.nodes[1].position = [-99_999.99, 12_345.678, -0.5];
    d.nodes[2].size = [0.0, 9_999.0, 0.011];
    d.added_edges = vec![
        Edge::new(0, u32::MAX).unwrap(),
        Edge::new(u32::MAX - 1, u32::MAX).unwrap(),
    ];
    d.removed_nodes = vec![u32::MAX];
    assert_close(&d, &round_trip(&d));
}

#[test]
fn coordinates_beyond_the_wire_range_are_refused() {
    let mut r = rng(3);
    let mut d = house_delta(&mut r, 2, 0, 3, false);
    d.nodes[1].position[0] = 1.0e6;
    let err = encode_delta(&d, &vocabulary()).unwrap_err();
    assert!(
        matches!(
            err,
            WireError::OutOfRange {
                node: 1,
                field: "position",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_label_outside_the_vocabulary_travels_once_as_text() {
    let mut r = rng(4);
    let mut d = house_delta(&mut r, 10, 0, 3, false);
    for i in [1, 4, 8] {
        d.nodes[i].label = "forklift charger".into();
    }
    d.nodes[2].label = "teapot cosy".into();
    let bytes = encode_delta(&d, &vocabulary()).unwrap();
    let msg = pb::GraphDelta::decode(bytes.as_slice()).unwrap();
    assert_eq!(
        msg.extra_labels,
        vec!["forklift charger".to_owned(), "teapot cosy".to_owned()]
    );
    assert_close(&d, &round_trip(&d));
}

/// The headline number: bytes per coded node of a 50-node delta, protobuf
/// framing included (README, "Wire format").
#[test]
fn a_coded_node_costs_at_most_16_bytes_in_a_50_node_delta() {
    let v = vocabulary();
    let mut per_node = Vec::new();
    let mut per_node_edges = Vec::new();
    for seed in 0..20 {
        let mut r = rng(100 + seed);
        // Named as robots name it: the default ladder, whose id is longer.
        let ladder = Some(default_ladder().tag().clone());
        let mut d = house_delta(&mut r, 50, 1000 * seed as u32, 3, false);
        d.codec = ladder.clone();
        per_node.push(encode_delta(&d, &v).unwrap().len() as f64 / 50.0);
        let mut d = house_delta(&mut r, 50, 1000 * seed as u32, 3, true);
        d.codec = ladder;
        per_node_edges.push(encode_delta(&d, &v).unwrap().len() as f64 / 50.0);
    }
    let mean = per_node.iter().sum::<f64>() / per_node.len() as f64;
    let mean_edges = per_node_edges.iter().sum::<f64>() / per_node_edges.len() as f64;
    let max = per_node.iter().cloned().fold(0.0, f64::max);
    println!(
        "bytes per coded node, 50-node delta: mean {mean:.2}, max {max:.2}; with 49 edges: mean {mean_edges:.2}"
    );
    assert!(max <= 16.0, "max {max} bytes per node");
    // The codec evaluation turns fallback rates into bytes with this constant:
    // it must stay the measured cost of everything but the code.
    assert!(
        (mean - 3.0 - TYPICAL_NODE_OVERHEAD_BYTES).abs() < 1.0,
        "overhead constant stale: {mean}"
    );
}

#[test]
fn nodes_of_several_tiers_travel_in_one_block_per_code_length() {
    let v = vocabulary();
    let mut framing = Vec::new();
    for seed in 0..10 {
        let mut r = rng(300 + seed);
        let mut d = house_delta(&mut r, 50, 0, 3, false);
        d.codec = Some(default_ladder().tag().clone());
        let one_block = encode_delta(&d, &v).unwrap().len() as f64;
        // Every fifth node at 16 bytes, every seventh at 32.
        let mut grown = 0.0;
        for (i, n) in d.nodes.iter_mut().enumerate() {
            let width = match i {
                _ if i % 5 == 1 => 16,
                _ if i % 7 == 2 => 32,
                _ => continue,
            };
            n.feature = Feature::Code((0..width).map(|_| r.random_range(-127i8..=127)).collect());
            grown += (width - 3) as f64;
        }
        let tiered = encode_delta(&d, &v).unwrap();
        framing.push((tiered.len() as f64 - one_block - grown) / 2.0);
        let msg = pb::GraphDelta::decode(tiered.as_slice()).unwrap();
        let widths: Vec<usize> = msg
            .tier_blocks
            .iter()
            .map(|b| b.features.len() / b.id_deltas.len())
            .collect();
        assert_eq!(widths, [16, 32], "blocks by ascending code length");
        // With a raw node too, every node comes back with its own code.
        d.nodes[3].feature = Feature::Dense(unit(&mut r, 384));
        let got = round_trip(&d);
        assert_close(&d, &got);
        for n in &d.nodes {
            let g = got.nodes.iter().find(|g| g.id == n.id).unwrap();
            if let Feature::Code(c) = &n.feature {
                assert_eq!(g.feature, Feature::Code(c.clone()), "node {}", n.id);
            }
        }
    }
    let mean = framing.iter().sum::<f64>() / framing.len() as f64;
    println!("framing per extra tier block of a 50-node delta: mean {mean:.1} bytes");
    // The codec evaluation charges each extra block this constant.
    assert!(
        (mean - TIER_BLOCK_FRAMING_BYTES).abs() < 4.0,
        "tier block framing constant stale: {mean:.1}"
    );
}

#[test]
fn tier_blocks_must_grow_and_follow_a_coded_block() {
    let v = vocabulary();
    let mut r = rng(8);
    let mut d = house_delta(&mut r, 6, 0, 3, false);
    d.codec = Some(default_ladder().tag().clone());
    d.nodes[4].feature = Feature::Code(vec![1; 16]);
    d.nodes[5].feature = Feature::Code(vec![2; 32]);
    let bytes = encode_delta(&d, &v).unwrap();
    let mut msg = pb::GraphDelta::decode(bytes.as_slice()).unwrap();
    let limits = DecodeLimits::default();
    msg.tier_blocks.swap(0, 1);
    assert!(matches!(
        decode_delta(&msg.encode_to_vec(), &v, &limits),
        Err(WireError::TierBlockOrder {
            previous: 32,
            got: 16
        })
    ));
    msg.tier_blocks.swap(0, 1);
    msg.coded = None;
    assert!(matches!(
        decode_delta(&msg.encode_to_vec(), &v, &limits),
        Err(WireError::MissingCodedBlock)
    ));
}

#[test]
fn truncated_and_corrupted_bytes_give_errors_not_panics() {
    let v = vocabulary();
    let mut r = rng(5);
    let mut d = house_delta(&mut r, 30, 0, 3, true);
    d.nodes[0].feature = Feature::Dense(unit(&mut r, 384));
    let bytes = encode_delta(&d, &v).unwrap();
    let mut errors = 0;
    for cut in 0..bytes.len() {
        if decode_delta(&bytes[..cut], &v, &DecodeLimits::default()).is_err() {
            errors += 1;
        }
    }
    // Cuts at a field boundary can be valid shorter messages; most are not.
    assert!(
        errors > bytes.len() * 9 / 10,
        "{errors} of {} truncations rejected",
        bytes.len()
    );
    for i in 0..bytes.len() {
        let mut b = bytes.clone();
        b[i] ^= 0xA5;
        let _ = decode_delta(&b, &v, &DecodeLimits::default());
    }
}

#[test]
fn a_delta_made_against_another_vocabulary_is_refused() {
    let mut r = rng(6);
    let d = house_delta(&mut r, 3, 0, 3, false);
    let bytes = encode_delta(&d, &vocabulary()).unwrap();
    let other = LabelVocabulary::new(vec!["chair".into()]);
    let err = decode_delta(&bytes, &other, &DecodeLimits::default()).unwrap_err();
    assert!(matches!(err, WireError::VocabularyMismatch { .. }));
}

fn base_message() -> pb::GraphDelta {
    let mut r = rng(7);
    let d = house_delta(&mut r, 3, 10, 3, false);
    pb::GraphDelta::decode(encode_delta(&d, &vocabulary()).unwrap().as_slice()).unwrap()
}

fn decode_msg(m: &pb::GraphDelta) -> Result<GraphDelta, WireError> {
    decode_delta(&m.encode_to_vec(), &vocabulary(), &DecodeLimits::default())
}

#[test]
fn duplicate_node_ids_are_refused_both_ways() {
    let mut r = rng(8);
    let mut d = house_delta(&mut r, 3, 0, 3, false);
    d.nodes[2].id = d.nodes[0].id;
    assert!(matches!(
        encode_delta(&d, &vocabulary()),
        Err(WireError::Graph(GraphError::DuplicateNode(0)))
    ));

    let mut m = base_message();
    m.coded.as_mut().unwrap().id_deltas[1] = 0;
    assert!(matches!(decode_msg(&m), Err(WireError::RepeatedId { .. })));

    // The same id once coded and once raw.
    let mut m = base_message();
    let coded = m.coded.clone().unwrap();
    m.raw = Some(pb::NodeColumns {
        id_deltas: vec![coded.id_deltas[0]],
        position_cm: vec![0, 0, 0],
        size_2cm: vec![1, 1, 1],
        label: vec![0],
        features: vec![1; 384],
        raw_scale: vec![0.1],
    });
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::Graph(GraphError::DuplicateNode(10)))
    ));
}

#[test]
fn nan_and_infinity_are_refused_everywhere() {
    let v = vocabulary();
    let mut r = rng(9);
    let base = house_delta(&mut r, 3, 0, 3, false);
    let mut cases: Vec<GraphDelta> = Vec::new();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut d = base.clone();
        d.nodes[1].position[2] = bad;
        cases.push(d);
        let mut d = base.clone();
        d.nodes[0].size[0] = bad;
        cases.push(d);
        let mut d = base.clone();
        d.heading = Some(bad);
        cases.push(d);
        let mut d = base.clone();
        let mut f = unit(&mut r, 384);
        f[17] = bad;
        d.nodes[2].feature = Feature::Dense(f);
        cases.push(d);
    }
    for d in &cases {
        assert!(encode_delta(d, &v).is_err(), "accepted {:?}", d.heading);
    }
    let mut m = base_message();
    m.raw = Some(pb::NodeColumns {
        id_deltas: vec![500],
        position_cm: vec![0, 0, 0],
        size_2cm: vec![1, 1, 1],
        label: vec![0],
        features: vec![1; 384],
        raw_scale: vec![f32::NAN],
    });
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::Graph(GraphError::NotFinite {
            field: "feature",
            ..
        }))
    ));
    let mut m = base_message();
    m.heading = Some(f32::INFINITY);
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::Graph(GraphError::HeadingNotFinite))
    ));
}

#[test]
fn malformed_columns_are_refused_with_the_column_named() {
    let mut m = base_message();
    m.coded.as_mut().unwrap().position_cm.pop();
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::ColumnLength {
            column: "coded.position_cm",
            ..
        })
    ));
    let mut m = base_message();
    m.coded.as_mut().unwrap().features.push(0);
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::ColumnLength {
            column: "coded.features",
            ..
        })
    ));
    let mut m = base_message();
    m.coded.as_mut().unwrap().label[0] = 10_000;
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::LabelIndex { index: 10_000, .. })
    ));
    let mut m = base_message();
    m.codec.clear();
    assert!(matches!(decode_msg(&m), Err(WireError::MissingCodec)));
    let mut m = base_message();
    m.coded.as_mut().unwrap().id_deltas[1] = u32::MAX;
    assert!(matches!(decode_msg(&m), Err(WireError::IdOverflow(_))));
    let mut m = base_message();
    m.added_edges = Some(pb::EdgeList {
        low_deltas: vec![3],
        spans: vec![0],
    });
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::Graph(GraphError::SelfLoop(3)))
    ));
    let mut m = base_message();
    m.robot = "no spaces allowed".into();
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::Graph(GraphError::BadRobotName(_)))
    ));
    let limits = DecodeLimits {
        max_nodes: 2,
        ..Default::default()
    };
    let bytes = base_message().encode_to_vec();
    assert!(matches!(
        decode_delta(&bytes, &vocabulary(), &limits),
        Err(WireError::TooLarge {
            what: "nodes",
            got: 3,
            limit: 2
        })
    ));
}

#[test]
fn a_raw_feature_of_the_wrong_dimension_is_caught_by_the_team_check() {
    let mut r = rng(10);
    let mut d = house_delta(&mut r, 2, 0, 3, false);
    d.nodes[0].feature = Feature::Dense(unit(&mut r, 100));
    let got = round_trip(&d);
    let err = got.validate(Some(384), Some(&[3])).unwrap_err();
    assert_eq!(
        err,
        GraphError::FeatureDimension {
            node: 0,
            expected: 384,
            got: 100
        }
    );
}

#[test]
fn codes_keep_the_codec_that_made_them() {
    let mut r = rng(11);
    let mut d = house_delta(&mut r, 2, 0, 3, false);
    d.codec = Some(CodecTag {
        id: "someone-elses-codec".into(),
        fingerprint: 0xdead_beef,
    });
    let got = round_trip(&d);
    assert_eq!(got.codec, d.codec);
    let Feature::Code(code) = &got.nodes[0].feature else {
        panic!("coded node came back raw")
    };
    let codec = default_codec();
    let err = codec.decode(got.codec.as_ref().unwrap(), code).unwrap_err();
    assert!(
        matches!(err, cograph_core::codec::CodecError::WrongCodec { .. }),
        "{err}"
    );
}

#[test]
fn json_deltas_convert_with_their_errors_named() {
    use cograph_core::wire::JsonDelta;
    let ok = r#"{"seq": 1, "nodes": [{"id": 1, "position": [0,0,0], "size": [1,1,1], "label": "sofa", "code": [0.6, 0.8, 0.0]}], "codec": {"id": "c", "fingerprint": 1}, "edges": []}"#;
    let j: JsonDelta = serde_json::from_str(ok).unwrap();
    let d = j.into_delta(Some(robot("r"))).unwrap();
    assert_eq!(d.nodes[0].feature, Feature::Code(vec![76, 102, 0]));
    let both = r#"{"seq": 1, "nodes": [{"id": 1, "position": [0,0,0], "size": [1,1,1], "label": "sofa"}]}"#;
    let j: JsonDelta = serde_json::from_str(both).unwrap();
    assert_eq!(
        j.into_delta(Some(robot("r"))),
        Err(GraphError::FeatureOrCode(1))
    );
    let no_codec = r#"{"seq": 1, "nodes": [{"id": 1, "position": [0,0,0], "size": [1,1,1], "label": "sofa", "code": [1,0,0]}]}"#;
    let j: JsonDelta = serde_json::from_str(no_codec).unwrap();
    assert_eq!(
        j.into_delta(Some(robot("r"))),
        Err(GraphError::MissingCodec(1))
    );
    let neg = r#"{"seq": 1, "nodes": [{"id": 1, "position": [0,0,0], "size": [1,-1,1], "label": "sofa", "feature": [1,0]}]}"#;
    let j: JsonDelta = serde_json::from_str(neg).unwrap();
    assert_eq!(
        j.into_delta(Some(robot("r"))),
        Err(GraphError::NegativeSize(1))
    );
    let long = format!(
        r#"{{"seq": 1, "nodes": [{{"id": 1, "position": [0,0,0], "size": [1,1,1], "label": "{}", "feature": [1,0]}}]}}"#,
        "x".repeat(129)
    );
    let j: JsonDelta = serde_json::from_str(&long).unwrap();
    assert!(matches!(
        j.into_delta(Some(robot("r"))),
        Err(GraphError::LabelTooLong { len: 129, .. })
    ));
    let zero = r#"{"seq": 1, "nodes": [{"id": 1, "position": [0,0,0], "size": [1,1,1], "label": "sofa", "feature": [0,0]}]}"#;
    let j: JsonDelta = serde_json::from_str(zero).unwrap();
    assert_eq!(
        j.into_delta(Some(robot("r"))),
        Err(GraphError::ZeroFeature(1))
    );
    let self_loop = r#"{"seq": 1, "edges": [[4, 4]]}"#;
    let j: JsonDelta = serde_json::from_str(self_loop).unwrap();
    assert_eq!(j.into_delta(Some(robot("r"))), Err(GraphError::SelfLoop(4)));
}

#[test]
fn node_validation_names_the_field() {
    let n = Node {
        id: 9,
        position: [0.0, f32::NAN, 0.0],
        size: [1.0; 3],
        label: "sofa".into(),
        feature: Feature::Code(vec![1, 2, 3]),
    };
    assert_eq!(
        n.validate(None),
        Err(GraphError::NotFinite {
            node: 9,
            field: "position"
        })
    );
}

#[test]
fn explored_cells_round_trip_on_both_wires_and_cost_little() {
    let mut d = GraphDelta::new(robot("robot_a"), 1);
    d.explored = vec![[-3, 4], [0, 0], [7, -2], [100_000, -100_000]];
    let back = round_trip(&d);
    let mut want = d.explored.clone();
    want.sort_unstable();
    assert_eq!(back.explored, want);
    // JSON carries them as [i, j] pairs, and leaves the key out when empty.
    let json = cograph_core::wire::JsonDelta::from_delta(&d);
    let text = serde_json::to_string(&json).unwrap();
    assert!(text.contains("\"explored\":[[-3,4]"), "{text}");
    let again: cograph_core::wire::JsonDelta = serde_json::from_str(&text).unwrap();
    assert_eq!(
        again.into_delta(Some(robot("robot_a"))).unwrap().explored,
        d.explored
    );
    let empty = serde_json::to_string(&cograph_core::wire::JsonDelta::from_delta(
        &GraphDelta::new(robot("robot_a"), 1),
    ))
    .unwrap();
    assert!(!empty.contains("explored"), "{empty}");
    // A room's 20 cells near the origin: a few dozen bytes.
    let mut room = GraphDelta::new(robot("robot_a"), 1);
    let bare = encode_delta(&room, &vocabulary()).unwrap().len();
    room.explored = (0..5).flat_map(|i| (0..4).map(move |j| [i, j])).collect();
    let with = encode_delta(&room, &vocabulary()).unwrap().len();
    assert!(with - bare <= 45, "{} bytes for 20 cells", with - bare);
}

#[test]
fn explored_cells_out_of_range_or_unpaired_are_refused() {
    let mut far = GraphDelta::new(robot("robot_a"), 1);
    far.explored = vec![[100_001, 0]];
    assert_eq!(
        far.validate(None, None),
        Err(GraphError::ExploredCell([100_001, 0]))
    );
    let mut m = base_message();
    m.explored_cells = vec![1, 2, 3];
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::ColumnLength {
            column: "explored_cells",
            ..
        })
    ));
    let mut m = base_message();
    m.explored_cells = vec![0, 200_000];
    assert!(matches!(
        decode_msg(&m),
        Err(WireError::Graph(GraphError::ExploredCell(_)))
    ));
}

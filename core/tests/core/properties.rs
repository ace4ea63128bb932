//! Property tests: the accept path (and so the decoder) survives any bytes
//! and any columns, and random deltas round-trip.

use std::sync::OnceLock;

use cograph_core::graph::{Edge, Feature, GraphDelta, Node};
use cograph_core::wire::{
    AcceptRules, DecodeLimits, DeltaBody, accept_delta, decode_delta, encode_delta,
};
use cograph_proto::v1 as pb;
use proptest::prelude::*;
use prost::Message;

use super::fixtures::{robot, vocabulary};

// The service's accept path with the shipped rules, as the fuzz targets take it.
fn accept(bytes: &[u8]) {
    static RULES: OnceLock<AcceptRules> = OnceLock::new();
    let _ = accept_delta(
        DeltaBody::Protobuf(bytes),
        None,
        RULES.get_or_init(AcceptRules::shipped),
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn random_bytes_never_panic_the_decoder(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        accept(&bytes);
    }

    #[test]
    fn random_columns_never_panic_the_decoder(
        ids in proptest::collection::vec(any::<u32>(), 0..8),
        pos in proptest::collection::vec(any::<i32>(), 0..30),
        sizes in proptest::collection::vec(any::<u32>(), 0..30),
        labels in proptest::collection::vec(0u32..400, 0..8),
        features in proptest::collection::vec(any::<u8>(), 0..64),
        scales in proptest::collection::vec(any::<f32>(), 0..8),
        raw in any::<bool>(),
    ) {
        let v = vocabulary();
        let cols = pb::NodeColumns { id_deltas: ids, position_cm: pos, size_2cm: sizes, label: labels, features, raw_scale: scales };
        let msg = pb::GraphDelta {
            robot: "r".into(),
            seq: 1,
            codec: if raw { String::new() } else { "minilm-indoor-k3".into() },
            vocabulary_fingerprint: v.fingerprint(),
            coded: (!raw).then(|| cols.clone()),
            raw: raw.then_some(cols),
            ..Default::default()
        };
        accept(&msg.encode_to_vec());
    }

    #[test]
    fn random_deltas_round_trip(
        nodes in proptest::collection::btree_map(any::<u32>(), (
            proptest::array::uniform3(-1000.0f32..1000.0),
            proptest::array::uniform3(0.0f32..50.0),
            0u32..355,
            proptest::array::uniform3(any::<i8>()),
        ), 0..60),
        removed in proptest::collection::vec(any::<u32>(), 0..10),
        heading in proptest::option::of(-3.2f32..3.2),
        seq in 1u64..u64::MAX,
    ) {
        let v = vocabulary();
        let mut d = GraphDelta::new(robot("prop"), seq);
        d.heading = heading;
        d.codec = Some(cograph_core::graph::CodecTag { id: "c".into(), fingerprint: 7 });
        let ids: Vec<u32> = nodes.keys().copied().collect();
        for (id, (p, s, l, c)) in nodes {
            d.nodes.push(Node { id, position: p, size: s, label: v.name(l).unwrap().to_owned(), feature: Feature::Code(c.to_vec()) });
        }
        for w in ids.windows(2) {
            d.added_edges.push(Edge::new(w[0], w[1]).unwrap());
        }
        d.removed_nodes = removed;
        let got = decode_delta(&encode_delta(&d, &v).unwrap(), &v, &DecodeLimits::default()).unwrap();
        prop_assert_eq!(got.nodes.len(), d.nodes.len());
        for (a, b) in d.nodes.iter().zip(&got.nodes) {
            prop_assert_eq!(a.id, b.id);
            prop_assert_eq!(&a.label, &b.label);
            prop_assert_eq!(&a.feature, &b.feature);
            for i in 0..3 {
                prop_assert!((a.position[i] - b.position[i]).abs() <= 0.0051);
                prop_assert!((a.size[i] - b.size[i]).abs() <= 0.0101);
            }
        }
        prop_assert_eq!(got.added_edges, d.added_edges);
        prop_assert_eq!(got.heading, d.heading);
        prop_assert_eq!(got.seq, d.seq);
    }
}

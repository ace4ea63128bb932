//! Shared test data: the shipped vocabulary, table and codecs, and generators
//! of deltas.

use cograph_core::codec::{
    BatchNormWeights, CodecLadder, CodecWeights, FeatureCodec, LinearWeights,
};
use cograph_core::graph::{Edge, Feature, GraphDelta, Node, RobotName};
use cograph_core::table::EmbeddingTable;
use cograph_core::vocabulary::LabelVocabulary;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const VOCAB_JSON: &str = include_str!("../../../data/embeddings/vocab.json");
pub const ROWS_TSV: &str = include_str!("../../../data/embeddings/rows.tsv");
pub const EMBEDDINGS: &[u8] = include_bytes!("../../../data/embeddings/embeddings.f32");
pub const DEFAULT_CODEC: &[u8] =
    include_bytes!("../../../data/codecs/minilm-indoor-k3.safetensors");
pub const GENERAL_CODEC: &[u8] =
    include_bytes!("../../../data/codecs/minilm-general-k3.safetensors");

pub fn table() -> EmbeddingTable {
    EmbeddingTable::parse(ROWS_TSV, VOCAB_JSON, EMBEDDINGS).expect("shipped table parses")
}

pub fn vocabulary() -> LabelVocabulary {
    LabelVocabulary::from_vocab_json(VOCAB_JSON).expect("shipped vocab.json")
}

pub fn default_codec() -> FeatureCodec {
    FeatureCodec::from_bytes(DEFAULT_CODEC).expect("shipped codec loads")
}

/// The default codec alone, as a ladder of one tier.
pub fn default_codec_ladder() -> CodecLadder {
    default_codec().into()
}

/// The shipped default ladder robots send with.
pub fn default_ladder() -> CodecLadder {
    cograph_core::shipped::ladder(cograph_core::shipped::DEFAULT_LADDER)
        .expect("shipped")
        .expect("the default ladder loads")
}

pub fn robot(name: &str) -> RobotName {
    RobotName::new(name).unwrap()
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A random unit vector of dimension `d`.
pub fn unit(rng: &mut ChaCha8Rng, d: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    cograph_core::vector::normalize(&mut v);
    v
}

/// A delta as a robot mapping a house sends it: `n` nodes with ids from
/// `first_id`, positions within ±10 m, sizes 5 cm to 2.5 m, indoor labels,
/// codes of length `k`, and about one edge per node.
pub fn house_delta(
    rng: &mut ChaCha8Rng,
    n: usize,
    first_id: u32,
    k: usize,
    with_edges: bool,
) -> GraphDelta {
    let vocab = vocabulary();
    let mut d = GraphDelta::new(robot("robot_a"), 1);
    d.codec = Some(default_codec().tag().clone());
    d.heading = Some(0.7);
    for i in 0..n as u32 {
        let code: Vec<i8> = (0..k).map(|_| rng.random_range(-127i8..=127)).collect();
        d.nodes.push(Node {
            id: first_id + i,
            position: [
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
                rng.random_range(0.0..2.5),
            ],
            size: [
                rng.random_range(0.05..2.5),
                rng.random_range(0.05..2.5),
                rng.random_range(0.05..2.0),
            ],
            label: vocab.name(rng.random_range(0..155)).unwrap().to_owned(),
            feature: Feature::Code(code),
        });
    }
    if with_edges {
        for i in 1..n as u32 {
            let j = rng.random_range(0..i);
            d.added_edges
                .push(Edge::new(first_id + i, first_id + j).unwrap());
        }
    }
    d
}

/// A small codec with random weights (D = 12, k = 3) for testing mechanics.
pub fn random_weights(seed: u64) -> CodecWeights {
    let mut r = rng(seed);
    let mut lin = |i: usize, o: usize| LinearWeights {
        inputs: i,
        outputs: o,
        weight: (0..i * o).map(|_| r.random_range(-0.5..0.5)).collect(),
        bias: (0..o).map(|_| r.random_range(-0.1..0.1)).collect(),
    };
    let enc_widths = [12, 8, 6, 3];
    let mut encoder = Vec::new();
    for w in enc_widths.windows(2) {
        encoder.push((lin(w[0], w[1]), None));
    }
    let dec_widths = [3, 6, 8, 12];
    let decoder = dec_widths.windows(2).map(|w| lin(w[0], w[1])).collect();
    let mut r2 = rng(seed + 1);
    for (l, bn) in encoder.iter_mut().take(enc_widths.len() - 2) {
        let o = l.outputs;
        *bn = Some(BatchNormWeights {
            gamma: (0..o).map(|_| r2.random_range(0.5..1.5)).collect(),
            beta: (0..o).map(|_| r2.random_range(-0.2..0.2)).collect(),
            mean: (0..o).map(|_| r2.random_range(-0.2..0.2)).collect(),
            var: (0..o).map(|_| r2.random_range(0.5..2.0)).collect(),
        });
    }
    let vocabulary_labels: Vec<String> = (0..5).map(|i| format!("label{i}")).collect();
    let vocabulary = (0..5).flat_map(|_| unit(&mut r2, 12)).collect();
    CodecWeights {
        id: format!("random-{seed}"),
        training: serde_json::json!({"test": true}),
        bn_eps: 1e-5,
        encoder,
        decoder,
        vocabulary_labels,
        vocabulary,
    }
}

/// The global map's nodes in id order, each with its query feature: what
/// "the same map" means in the replay tests (the feature lives in the map's
/// query index, not in the node).
pub fn map_nodes(
    t: &cograph_core::merge::TeamMap,
) -> Vec<(cograph_core::merge::GlobalNode, Option<Vec<f32>>)> {
    t.map()
        .nodes()
        .map(|n| (n.clone(), t.map().feature(n.id).map(|f| f.to_vec())))
        .collect()
}

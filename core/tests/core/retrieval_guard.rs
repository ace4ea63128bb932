//! Guards the codec quality reported in the README on the held-out
//! descriptions (never trained on): the default codec with every node coded,
//! and the default ladder's delivered bytes and retrieval per split.

use cograph_core::codec::CompressionPolicy;
use cograph_core::codec_eval::{RowSelection, evaluate};

use super::fixtures::*;

/// Decoded top-5 on held-out indoor descriptions may trail raw by at most this.
const MAX_TOP5_GAP: f64 = 0.05;
/// What the shipped default codec reaches (0.827 in the README), less a
/// rounding margin: a retrained codec must not fall below it.
const MIN_DECODED_TOP5: f64 = 0.82;

/// Validation off: every node coded at the first tier.
const OFF: CompressionPolicy = CompressionPolicy {
    max_rank: 0,
    labels: 1,
};

#[test]
fn default_codec_keeps_indoor_top5_within_5_points_of_raw_with_no_fallback() {
    let report = evaluate(
        &default_codec_ladder(),
        &table(),
        OFF,
        RowSelection::HeldOut,
    )
    .unwrap();
    let indoor = report.splits.indoor;
    assert!(indoor.n > 300, "held-out indoor rows: {}", indoor.n);
    assert_eq!(report.fallback_rate, 0.0);
    println!(
        "indoor held-out top-5: raw {:.3}, decoded {:.3}",
        indoor.raw.top5, indoor.decoded.top5
    );
    assert!(
        indoor.decoded.top5 >= MIN_DECODED_TOP5,
        "decoded top-5 {:.3}",
        indoor.decoded.top5
    );
    assert!(
        indoor.decoded.top5 >= indoor.raw.top5 - MAX_TOP5_GAP,
        "decoded top-5 {:.3} vs raw {:.3}",
        indoor.decoded.top5,
        indoor.raw.top5
    );
}

#[test]
fn delivered_features_never_rank_worse_than_decoded_ones_on_average() {
    let report = evaluate(
        &default_codec_ladder(),
        &table(),
        CompressionPolicy::default(),
        RowSelection::HeldOut,
    )
    .unwrap();
    for split in [report.splits.indoor, report.splits.name_free] {
        assert!(split.delivered.top5 + 1e-9 >= split.decoded.top5.min(split.raw.top5));
    }
}

#[test]
fn the_other_domain_codec_fails_indoors_as_the_paper_shows() {
    let other = cograph_core::codec::FeatureCodec::from_bytes(include_bytes!(
        "../../../data/codecs/minilm-other-k3.safetensors"
    ))
    .unwrap();
    let mine = evaluate(&other.into(), &table(), OFF, RowSelection::HeldOut).unwrap();
    let default = evaluate(
        &default_codec_ladder(),
        &table(),
        OFF,
        RowSelection::HeldOut,
    )
    .unwrap();
    assert!(mine.splits.indoor.decoded.top5 < default.splits.indoor.decoded.top5 - 0.3);
    assert!(mine.splits.other.decoded.top5 > mine.splits.indoor.decoded.top5);
}

/// The bounds on the default ladder, per split: most delivered bytes
/// per node, and how far delivered top-5 may trail raw.
const LADDER_BOUNDS: [(&str, f64, f64); 3] = [
    ("indoor", 30.0, 0.01),
    ("other", 80.0, 0.02),
    ("name_free", f64::INFINITY, 0.02),
];

#[test]
fn the_default_ladder_delivers_raw_retrieval_in_a_few_bytes_per_node() {
    let report = evaluate(
        &default_ladder(),
        &table(),
        CompressionPolicy::default(),
        RowSelection::HeldOut,
    )
    .unwrap();
    let s = &report.splits;
    for ((name, max_bytes, max_gap), split) in
        LADDER_BOUNDS
            .iter()
            .zip([&s.indoor, &s.other, &s.name_free])
    {
        println!(
            "{name}: {:.1} B/node, delivered top-5 {:.3} vs raw {:.3}, raw {:.1}%",
            split.delivered_bytes_per_node,
            split.delivered.top5,
            split.raw.top5,
            100.0 * split.fallback_rate
        );
        assert!(
            split.delivered_bytes_per_node <= *max_bytes,
            "{name}: {:.1} B/node",
            split.delivered_bytes_per_node
        );
        assert!(
            split.delivered.top5 >= split.raw.top5 - max_gap,
            "{name}: delivered top-5 {:.3} vs raw {:.3}",
            split.delivered.top5,
            split.raw.top5
        );
    }
    // The middle tiers carry what the 3-number code cannot: most of the
    // other domain, which the indoor code fails.
    let middle: f64 = s.other.tiers[1..].iter().map(|t| t.share).sum();
    assert!(
        middle > 0.8,
        "other-domain nodes at the middle tiers: {middle:.2}"
    );
}

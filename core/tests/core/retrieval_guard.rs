//! Guards the codec quality reported in the README: the default codec on the
//! held-out indoor descriptions (never trained on), every node coded.

use cograph_core::codec::CompressionPolicy;
use cograph_core::codec_eval::{RowSelection, evaluate};

use super::fixtures::*;

/// Decoded top-5 on held-out indoor descriptions may trail raw by at most this.
const MAX_TOP5_GAP: f64 = 0.05;
/// What the shipped default codec reaches (0.827 in the README), less a
/// rounding margin: a retrained codec must not fall below it.
const MIN_DECODED_TOP5: f64 = 0.82;

#[test]
fn default_codec_keeps_indoor_top5_within_5_points_of_raw_with_no_fallback() {
    let report = evaluate(
        &default_codec(),
        &table(),
        CompressionPolicy { max_rank: 0 },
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
        &default_codec(),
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
    let mine = evaluate(
        &other,
        &table(),
        CompressionPolicy { max_rank: 0 },
        RowSelection::HeldOut,
    )
    .unwrap();
    let default = evaluate(
        &default_codec(),
        &table(),
        CompressionPolicy { max_rank: 0 },
        RowSelection::HeldOut,
    )
    .unwrap();
    assert!(mine.splits.indoor.decoded.top5 < default.splits.indoor.decoded.top5 - 0.3);
    assert!(mine.splits.other.decoded.top5 > mine.splits.indoor.decoded.top5);
}

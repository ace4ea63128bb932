//! The codec: inference equals the unfolded network, the file round-trips,
//! bad input gets typed errors, and the ladder picks each node's tier.

use cograph_core::codec::{
    CodecError, CodecLadder, CodecWeights, CompressionPolicy, Compressor, FeatureCodec,
    LinearWeights, Tier, TransformBasis,
};
use cograph_core::graph::{Feature, GraphDelta};
use cograph_core::vector::{cosine, normalize};

use super::fixtures::*;

/// `W h + b`, the slow way.
fn linear(l: &LinearWeights, h: &[f32]) -> Vec<f32> {
    (0..l.outputs)
        .map(|j| {
            l.bias[j]
                + (0..l.inputs)
                    .map(|k| l.weight[j * l.inputs + k] * h[k])
                    .sum::<f32>()
        })
        .collect()
}

/// The encoder and decoder computed the slow way, BatchNorm unfolded.
fn reference(w: &CodecWeights, x: &[f32]) -> (Vec<i8>, Vec<f32>) {
    let mut h = x.to_vec();
    normalize(&mut h);
    let n = w.encoder.len();
    for (i, (l, bn)) in w.encoder.iter().enumerate() {
        let mut y = linear(l, &h);
        if let Some(bn) = bn {
            for (j, v) in y.iter_mut().enumerate() {
                *v = (*v - bn.mean[j]) / (bn.var[j] + w.bn_eps).sqrt() * bn.gamma[j] + bn.beta[j];
            }
        }
        if i + 1 < n {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        h = y;
    }
    normalize(&mut h);
    let code: Vec<i8> = h.iter().map(|c| (c * 127.0).round() as i8).collect();
    let mut h: Vec<f32> = code.iter().map(|&c| c as f32 / 127.0).collect();
    let n = w.decoder.len();
    for (i, l) in w.decoder.iter().enumerate() {
        let mut y = linear(l, &h);
        if i + 1 < n {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        h = y;
    }
    normalize(&mut h);
    (code, h)
}

#[test]
fn folded_inference_matches_the_unfolded_network() {
    let w = random_weights(1);
    let codec = FeatureCodec::from_weights(&w).unwrap();
    let mut r = rng(2);
    let xs: Vec<Vec<f32>> = (0..16).map(|_| unit(&mut r, 12)).collect();
    let batch: Vec<f32> = xs.concat();
    let codes = codec.encode_batch(&batch, xs.len()).unwrap();
    let decoded = codec.decode_batch(codec.tag(), &codes, xs.len()).unwrap();
    let mut mismatched_codes = 0;
    for (i, x) in xs.iter().enumerate() {
        let (code, dec) = reference(&w, x);
        let got = &codes[3 * i..3 * i + 3];
        // Rounding may differ by one step where a component sits on a boundary.
        assert!(
            code.iter()
                .zip(got)
                .all(|(a, b)| (*a as i32 - *b as i32).abs() <= 1)
        );
        if code != got {
            mismatched_codes += 1;
            continue;
        }
        assert!(cosine(&dec, &decoded[12 * i..12 * i + 12]) > 0.9999);
        // One at a time gives what the batch gives.
        assert_eq!(codec.encode(x).unwrap(), got);
    }
    assert!(mismatched_codes <= 1);
}

/// A code decodes to one feature bit for bit: alone, in a batch of any size
/// (the GEMM's threshold included), looked up or decoded afresh. What the
/// decoded-codes memo and replay's equality with live ingest rest on.
#[test]
fn a_code_decodes_to_the_same_bits_in_any_batch() {
    let codec = default_codec();
    let mut r = rng(7);
    let xs: Vec<f32> = (0..40).flat_map(|_| unit(&mut r, codec.dim())).collect();
    let codes = codec.encode_batch(&xs, 40).unwrap();
    let k = codec.code_len();
    let bits = |f: &[f32]| f.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
    let alone: Vec<Vec<u32>> = codes
        .chunks_exact(k)
        .map(|c| {
            codec.forget_decoded();
            bits(&codec.decode(codec.tag(), c).unwrap())
        })
        .collect();
    for rows in [1usize, 5, 16, 40] {
        for cold in [true, false] {
            if cold {
                codec.forget_decoded();
            }
            let got = codec
                .decode_batch(codec.tag(), &codes[..rows * k], rows)
                .unwrap();
            for (i, f) in got.chunks_exact(codec.dim()).enumerate() {
                assert_eq!(bits(f), alone[i], "row {i} of {rows}, cold {cold}");
            }
        }
    }
}

#[test]
fn the_codec_file_round_trips_and_fingerprints_its_weights() {
    let w = random_weights(3);
    let bytes = w.to_bytes().unwrap();
    let back = CodecWeights::from_bytes(&bytes).unwrap();
    assert_eq!(back, w);
    let a = FeatureCodec::from_weights(&w).unwrap();
    let mut w2 = w.clone();
    w2.decoder[1].weight[0] += 1e-3;
    let b = FeatureCodec::from_weights(&w2).unwrap();
    assert_eq!(a.id(), b.id());
    assert_ne!(a.fingerprint(), b.fingerprint());
    // A code of `a` is refused by `b` although the ids agree.
    let code = a.encode(&[1.0; 12]).unwrap();
    assert!(matches!(
        b.decode(a.tag(), &code),
        Err(CodecError::WrongCodec { .. })
    ));
}

#[test]
fn damaged_codec_files_are_errors() {
    let bytes = random_weights(4).to_bytes().unwrap();
    for cut in [0, 7, 100, bytes.len() / 2, bytes.len() - 1] {
        assert!(FeatureCodec::from_bytes(&bytes[..cut]).is_err());
    }
    let mut w = random_weights(4);
    w.decoder.pop();
    assert!(matches!(
        FeatureCodec::from_bytes(&w.to_bytes().unwrap()),
        Err(CodecError::Shape(_))
    ));
}

#[test]
fn bad_features_and_codes_are_typed_errors() {
    let codec = FeatureCodec::from_weights(&random_weights(5)).unwrap();
    assert_eq!(
        codec.encode(&[1.0; 11]),
        Err(CodecError::Dimension {
            expected: 12,
            got: 11
        })
    );
    let mut f = vec![0.5; 12];
    f[3] = f32::NAN;
    assert_eq!(codec.encode(&f), Err(CodecError::NotFinite));
    assert!(matches!(
        codec.decode(codec.tag(), &[1, 2]),
        Err(CodecError::CodeLength {
            expected: 3,
            got: 2
        })
    ));
}

#[test]
fn shipped_codecs_load_with_their_recorded_shape() {
    let c = default_codec();
    assert_eq!(
        (c.id(), c.dim(), c.code_len()),
        ("minilm-indoor-k3", 384, 3)
    );
    assert!(c.training()["config"]["epochs"].as_u64().is_some());
    let g = FeatureCodec::from_bytes(GENERAL_CODEC).unwrap();
    assert_ne!(g.fingerprint(), c.fingerprint());
}

#[test]
fn compression_codes_what_passes_and_keeps_the_rest_raw() {
    let codec = default_codec_ladder();
    let t = table();
    let mut r = rng(6);
    // Descriptions of classes mostly pass; random directions mostly fail.
    let mut features: Vec<Vec<f32>> = (0..t.rows.len())
        .step_by(7)
        .take(40)
        .map(|row| t.embedding(row).to_vec())
        .collect();
    features.extend((0..10).map(|_| unit(&mut r, 384)));
    let mut d = GraphDelta::new(robot("r"), 1);
    for (id, f) in features.iter().enumerate() {
        d.nodes.push(cograph_core::graph::Node {
            id: id as u32,
            position: [0.0; 3],
            size: [0.1; 3],
            label: "sofa".into(),
            feature: Feature::Dense(f.clone()),
        });
    }
    let mut off = d.clone();
    let off_policy = CompressionPolicy {
        max_rank: 0,
        ..CompressionPolicy::default()
    };
    let all = Compressor::new(&codec, off_policy)
        .compress(&mut off)
        .unwrap();
    assert_eq!((all.coded, all.raw), (50, 0));
    let policy = CompressionPolicy::default();
    let stats = Compressor::new(&codec, policy).compress(&mut d).unwrap();
    assert_eq!(stats.coded + stats.raw, 50);
    assert!(stats.raw > 0 && stats.coded > 0, "{stats:?}");
    assert_eq!(d.codec.as_ref(), Some(codec.tag()));
    // Every node kept raw really fails the rule, every coded one passes.
    let chosen = Compressor::new(&codec, policy)
        .encode_checked(&features.concat(), 50)
        .unwrap();
    for (n, k) in d.nodes.iter().zip(chosen) {
        assert_eq!(
            matches!(n.feature, Feature::Code(_)),
            k.is_some(),
            "node {}",
            n.id
        );
    }
    // Raw nodes keep their feature untouched.
    for (n, f) in d.nodes.iter().zip(&features) {
        if let Feature::Dense(g) = &n.feature {
            assert_eq!(g, f);
        }
    }
}

// Description rows of the shipped table: captions of views, what robots see.
fn description_features(n: usize) -> Vec<f32> {
    let t = table();
    (0..t.rows.len())
        .filter(|&i| t.rows[i].kind == cograph_core::table::RowKind::Description)
        .step_by(3)
        .take(n)
        .flat_map(|i| t.embedding(i).to_vec())
        .collect()
}

#[test]
fn the_ladder_sends_each_node_at_the_cheapest_tier_that_passes() {
    let ladder = default_ladder();
    let policy = CompressionPolicy::default();
    let n = 200;
    let x = description_features(n);
    let chosen = Compressor::new(&ladder, policy)
        .encode_checked(&x, n)
        .unwrap();
    // Each tier alone, to ask whether it would pass a node.
    let alone: Vec<CodecLadder> = ladder
        .tiers()
        .iter()
        .map(|t| CodecLadder::new("alone", vec![t.clone()], false).unwrap())
        .collect();
    let passes = |tier: usize, row: usize| {
        Compressor::new(&alone[tier], policy)
            .encode_checked(&x[row * 384..(row + 1) * 384], 1)
            .unwrap()[0]
            .is_some()
    };
    let mut used = vec![0; ladder.tiers().len()];
    for (row, c) in chosen.iter().enumerate() {
        let Some((tier, code)) = c else {
            assert!((0..ladder.tiers().len()).all(|t| !passes(t, row)));
            continue;
        };
        used[*tier] += 1;
        assert_eq!(code.len(), ladder.code_len(*tier));
        assert!(passes(*tier, row), "row {row} at tier {tier} fails it");
        assert!(
            (0..*tier).all(|t| !passes(t, row)),
            "row {row} at tier {tier}, a cheaper one passes"
        );
    }
    assert!(used[0] > 0 && used[1] > 0, "tier use {used:?}");
}

#[test]
fn a_coded_delta_decodes_to_what_each_tier_makes_of_its_nodes() {
    let ladder = default_ladder();
    let n = 60;
    let x = description_features(n);
    let mut d = GraphDelta::new(robot("r"), 1);
    for i in 0..n {
        d.nodes.push(cograph_core::graph::Node {
            id: i as u32,
            position: [0.0; 3],
            size: [0.1; 3],
            label: "sofa".into(),
            feature: Feature::Dense(x[i * 384..(i + 1) * 384].to_vec()),
        });
    }
    let stats = Compressor::new(&ladder, CompressionPolicy::default())
        .compress(&mut d)
        .unwrap();
    assert_eq!(stats.coded, stats.tiers.iter().sum::<usize>());
    assert_eq!(stats.coded + stats.raw, n);
    assert_eq!(d.codec.as_ref(), Some(ladder.tag()));
    let v = vocabulary();
    let wire = cograph_core::wire::encode_delta(&d, &v).unwrap();
    let back =
        cograph_core::wire::decode_delta(&wire, &v, &cograph_core::wire::DecodeLimits::default())
            .unwrap();
    let codes: Vec<&[i8]> = back.nodes.iter().filter_map(|n| n.feature.code()).collect();
    assert_eq!(codes.len(), stats.coded);
    let decoded = ladder.decode_codes(ladder.tag(), &codes).unwrap();
    let mut coded = back
        .nodes
        .iter()
        .filter(|n| matches!(n.feature, Feature::Code(_)));
    for f in &decoded {
        let node = coded.next().unwrap();
        let Feature::Code(code) = &node.feature else {
            unreachable!()
        };
        let tier = ladder.tier_of_len(code.len()).unwrap();
        let i = node.id as usize;
        let expected = ladder.round_trip(tier, &x[i * 384..(i + 1) * 384]).unwrap();
        assert!(cosine(f, &expected) > 0.9999, "node {i} at tier {tier}");
    }
    // A code of a length no tier makes, or under another ladder, is refused.
    assert!(matches!(
        ladder.decode_codes(ladder.tag(), &[&[0i8; 5][..]]),
        Err(CodecError::CodeLength { got: 5, .. })
    ));
    let single: CodecLadder = default_codec().into();
    assert!(matches!(
        single.decode_codes(ladder.tag(), &codes),
        Err(CodecError::WrongCodec { .. })
    ));
}

#[test]
fn a_transform_file_round_trips_and_keeps_its_tiers() {
    let t = table();
    let rows: Vec<usize> = (0..t.rows.len()).step_by(2).collect();
    let x: Vec<f32> = rows.iter().flat_map(|&i| t.embedding(i).to_vec()).collect();
    let names: Vec<usize> = t.name_rows().into_iter().flatten().collect();
    let labels = names
        .iter()
        .map(|&r| t.classes[t.rows[r].class].name.clone())
        .collect();
    let vocab = names
        .iter()
        .flat_map(|&r| t.embedding(r).to_vec())
        .collect();
    let basis =
        TransformBasis::fit("test-wpca", &x, rows.len(), labels, vocab, 2.0, vec![8, 24]).unwrap();
    let back = TransformBasis::from_bytes(&basis.to_bytes().unwrap()).unwrap();
    assert_eq!(back, basis);
    let tiers = back.codecs().unwrap();
    assert_eq!(
        tiers
            .iter()
            .map(|c| (c.tag().id.as_str(), c.code_len()))
            .collect::<Vec<_>>(),
        [("test-wpca-8", 8), ("test-wpca-24", 24)]
    );
    for c in &tiers {
        assert!(c.bits().iter().sum::<u32>() as usize <= 8 * c.code_len());
        // One tier built alone is the same codec.
        let alone = back.codec(&c.tag().id).unwrap().unwrap();
        assert_eq!(alone.tag(), c.tag());
    }
    for other in ["test-wpca-16", "test-wpca-08", "test-wpca", "other-8"] {
        assert!(back.codec(other).is_none(), "{other}");
    }
    // More bytes, closer to the feature.
    let ladder = CodecLadder::new(
        "test",
        tiers
            .into_iter()
            .map(|c| Tier::Transform(Box::new(c)))
            .collect(),
        false,
    )
    .unwrap();
    let f = t.embedding(1);
    let near = |tier| cosine(&ladder.round_trip(tier, f).unwrap(), f);
    assert!(
        near(1) > near(0) && near(0) > 0.8,
        "{} {}",
        near(0),
        near(1)
    );
    // A damaged file is an error, not a panic.
    let mut bytes = basis.to_bytes().unwrap();
    bytes.truncate(bytes.len() / 2);
    assert!(TransformBasis::from_bytes(&bytes).is_err());
}

//! The codec: inference equals the unfolded network, the file round-trips,
//! and bad input gets typed errors.

use cograph_core::codec::{
    CodecError, CodecWeights, CompressionPolicy, Compressor, FeatureCodec, LinearWeights,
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
    let codec = default_codec();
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
    let all = Compressor::new(&codec, CompressionPolicy { max_rank: 0 })
        .compress(&mut off)
        .unwrap();
    assert_eq!((all.coded, all.raw), (50, 0));
    let policy = CompressionPolicy::default();
    let stats = Compressor::new(&codec, policy).compress(&mut d).unwrap();
    assert_eq!(stats.coded + stats.raw, 50);
    assert!(stats.raw > 0 && stats.coded > 0, "{stats:?}");
    assert_eq!(d.codec.as_ref(), Some(codec.tag()));
    // Every node kept raw really fails the rule, every coded one passes.
    let (_, keep) = Compressor::new(&codec, policy)
        .encode_checked(&features.concat(), 50)
        .unwrap();
    for (n, k) in d.nodes.iter().zip(keep) {
        assert_eq!(matches!(n.feature, Feature::Code(_)), k, "node {}", n.id);
    }
    // Raw nodes keep their feature untouched.
    for (n, f) in d.nodes.iter().zip(&features) {
        if let Feature::Dense(g) = &n.feature {
            assert_eq!(g, f);
        }
    }
}

//! Codec evaluation, the analog of the paper's Fig. 4a: for each description
//! row of an embedding table, the rank of its true class among all class-name
//! rows, for raw features, decoded features (every node coded), and as
//! delivered (validation on: nodes that fail it go raw).

use serde::{Deserialize, Serialize};

use crate::codec::dense::matmul_transposed;
use crate::codec::{CodecError, CompressionPolicy, Compressor, FeatureCodec};
use crate::retrieval::RetrievalScores;
use crate::table::{Domain, EmbeddingTable, RowKind};
use crate::vector::rank_of;

/// Which description rows are held out of training: a fixed hash of the text,
/// so the rule needs no list and holds on any table (a row seen in training
/// is recognised by its text).
pub fn is_held_out(text: &str) -> bool {
    crc32fast::hash(text.as_bytes()).is_multiple_of(4)
}

/// Which rows an evaluation covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowSelection {
    /// Every description row.
    All,
    /// Only description rows that [`is_held_out`] (never trained on).
    HeldOut,
}

/// Scores of one split.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SplitReport {
    /// Rows in the split.
    pub n: usize,
    /// Fraction of the split's rows that validation sends raw.
    pub fallback_rate: f64,
    /// Mean bytes per node of a typical delta of this split's nodes as
    /// delivered (see [`delivered_bytes_per_node`]).
    pub delivered_bytes_per_node: f64,
    /// Ranking by the raw features.
    pub raw: RetrievalScores,
    /// Ranking by the decoded features, every row coded.
    pub decoded: RetrievalScores,
    /// Ranking as delivered: decoded where validation passed, raw elsewhere.
    pub delivered: RetrievalScores,
}

/// The three splits of the report.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    /// Descriptions of indoor classes.
    pub indoor: SplitReport,
    /// Descriptions of other-domain classes.
    pub other: SplitReport,
    /// Descriptions that mention neither the name nor a synonym (both domains).
    pub name_free: SplitReport,
}

/// A codec's evaluation on one table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodecReport {
    /// The codec's id.
    pub codec: String,
    /// Fraction of evaluated rows that validation sends raw.
    pub fallback_rate: f64,
    /// Mean bytes per node of the node columns as delivered (see
    /// [`delivered_bytes_per_node`]).
    pub delivered_bytes_per_node: f64,
    /// Scores per split.
    pub splits: Splits,
}

/// Bytes per node of a coded node and of a raw one on the wire, counting the
/// feature only: a code is k bytes, a raw feature D bytes plus a 4-byte scale
/// (the other columns cost the same either way; see the wire tests).
pub fn feature_bytes(codec: &FeatureCodec) -> (f64, f64) {
    (codec.code_len() as f64, codec.dim() as f64 + 4.0)
}

/// Mean bytes per node when `fallback_rate` of nodes go raw, with `base`
/// bytes of non-feature columns per node.
pub fn delivered_bytes_per_node(codec: &FeatureCodec, fallback_rate: f64, base: f64) -> f64 {
    let (coded, raw) = feature_bytes(codec);
    base + (1.0 - fallback_rate) * coded + fallback_rate * raw
}

/// Bytes per node of the non-feature columns of a typical 50-node delta
/// (id, position, size, label, framing), as measured by the wire's byte-count
/// test; used to turn the fallback rate into delivered bytes.
pub const TYPICAL_NODE_OVERHEAD_BYTES: f64 = 11.75;

/// Evaluates `codec` on `table` under `policy`.
pub fn evaluate(
    codec: &FeatureCodec,
    table: &EmbeddingTable,
    policy: CompressionPolicy,
    selection: RowSelection,
) -> Result<CodecReport, CodecError> {
    let d = table.dim;
    if d != codec.dim() {
        return Err(CodecError::Dimension {
            expected: codec.dim(),
            got: d,
        });
    }
    // Candidates: one name row per class (the class's own name text).
    let name_rows: Vec<usize> = table.name_rows().into_iter().flatten().collect();
    let mut candidate_class = Vec::with_capacity(name_rows.len());
    let mut names = Vec::with_capacity(name_rows.len() * d);
    for &r in &name_rows {
        candidate_class.push(table.rows[r].class);
        names.extend_from_slice(table.embedding(r));
    }
    let c = name_rows.len();

    let rows: Vec<usize> = (0..table.rows.len())
        .filter(|&i| {
            let r = &table.rows[i];
            r.kind == RowKind::Description
                && (selection == RowSelection::All || is_held_out(&r.text))
        })
        .collect();
    let mut features = Vec::with_capacity(rows.len() * d);
    for &r in &rows {
        features.extend_from_slice(table.embedding(r));
    }
    let n = rows.len();
    let compressor = Compressor::new(codec, policy);
    let (codes, keep) = compressor.encode_checked(&features, n)?;
    let decoded = codec.decode_batch(codec.tag(), &codes, n)?;
    let raw_scores = matmul_transposed(&features, n, &names, c, d);
    let dec_scores = matmul_transposed(&decoded, n, &names, c, d);

    let mut ranks: [Vec<[usize; 4]>; 3] = Default::default();
    for (j, &r) in rows.iter().enumerate() {
        let row = &table.rows[r];
        let Some(target) = candidate_class.iter().position(|&k| k == row.class) else {
            continue;
        };
        let raw = rank_of(&raw_scores[j * c..(j + 1) * c], target);
        let dec = rank_of(&dec_scores[j * c..(j + 1) * c], target);
        let delivered = if keep[j] { dec } else { raw };
        let entry = [raw, dec, delivered, usize::from(!keep[j])];
        match table.classes[row.class].domain {
            Domain::Indoor => ranks[0].push(entry),
            Domain::Other => ranks[1].push(entry),
        }
        if row.name_free {
            ranks[2].push(entry);
        }
    }
    let split = |rs: &[[usize; 4]]| {
        let col = |i: usize| rs.iter().map(|e| e[i]).collect::<Vec<_>>();
        let raw_count: usize = col(3).iter().sum();
        let fallback_rate = if rs.is_empty() {
            0.0
        } else {
            raw_count as f64 / rs.len() as f64
        };
        SplitReport {
            n: rs.len(),
            fallback_rate,
            delivered_bytes_per_node: delivered_bytes_per_node(
                codec,
                fallback_rate,
                TYPICAL_NODE_OVERHEAD_BYTES,
            ),
            raw: RetrievalScores::from_ranks(&col(0), c),
            decoded: RetrievalScores::from_ranks(&col(1), c),
            delivered: RetrievalScores::from_ranks(&col(2), c),
        }
    };
    let fallback_rate = if n == 0 {
        0.0
    } else {
        keep.iter().filter(|&&k| !k).count() as f64 / n as f64
    };
    Ok(CodecReport {
        codec: codec.id().to_owned(),
        fallback_rate,
        delivered_bytes_per_node: delivered_bytes_per_node(
            codec,
            fallback_rate,
            TYPICAL_NODE_OVERHEAD_BYTES,
        ),
        splits: Splits {
            indoor: split(&ranks[0]),
            other: split(&ranks[1]),
            name_free: split(&ranks[2]),
        },
    })
}

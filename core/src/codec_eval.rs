//! Codec evaluation, the analog of the paper's Fig. 4a: for each description
//! row of an embedding table, the rank of its true class among all class-name
//! rows, for raw features, decoded features (every node coded at one tier),
//! and as delivered (validation on: each node at the cheapest tier that
//! passes, raw where none does).

use serde::{Deserialize, Serialize};

use crate::codec::dense::matmul_transposed;
use crate::codec::{CodecError, CodecLadder, CompressionPolicy, Compressor};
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

/// One tier on one split.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TierSplit {
    /// The tier's id.
    pub id: String,
    /// Bytes per code.
    pub code_len: usize,
    /// Fraction of the split's rows sent at this tier.
    pub share: f64,
    /// Ranking by this tier's decoded features, every row coded at it.
    pub decoded: RetrievalScores,
    /// Ranking of the rows sent at this tier, as delivered.
    pub delivered: RetrievalScores,
}

/// Scores of one split.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SplitReport {
    /// Rows in the split.
    pub n: usize,
    /// Fraction of the split's rows that no tier passes (sent raw).
    pub fallback_rate: f64,
    /// Mean bytes per node of a typical delta of this split's nodes as
    /// delivered (see [`delivered_bytes_per_node`]).
    pub delivered_bytes_per_node: f64,
    /// Ranking by the raw features.
    pub raw: RetrievalScores,
    /// Ranking by the first tier's decoded features, every row coded.
    pub decoded: RetrievalScores,
    /// Ranking as delivered: each row at its tier, raw where none passed.
    pub delivered: RetrievalScores,
    /// Each tier, cheapest first.
    pub tiers: Vec<TierSplit>,
}

/// The three splits of the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Splits {
    /// Descriptions of indoor classes.
    pub indoor: SplitReport,
    /// Descriptions of other-domain classes.
    pub other: SplitReport,
    /// Descriptions that mention neither the name nor a synonym (both domains).
    pub name_free: SplitReport,
}

/// A ladder's evaluation on one table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodecReport {
    /// The ladder's id.
    pub codec: String,
    /// The rule validation used.
    pub policy: CompressionPolicy,
    /// Feature bytes of a node sent raw.
    pub raw_bytes: usize,
    /// Fraction of evaluated rows that no tier passes.
    pub fallback_rate: f64,
    /// Mean bytes per node of the node columns as delivered (see
    /// [`delivered_bytes_per_node`]).
    pub delivered_bytes_per_node: f64,
    /// Scores per split.
    pub splits: Splits,
}

/// Feature bytes of a raw node on the wire: D int8 bytes plus a 4-byte scale.
pub fn raw_feature_bytes(dim: usize) -> f64 {
    dim as f64 + 4.0
}

/// Mean bytes per node of a delta whose nodes went at the tiers of `ladder`
/// with the shares `tier_share` (the rest raw), with `base` bytes of
/// non-feature columns per node. Each block of a tier other than the first
/// costs its framing (see [`TIER_BLOCK_FRAMING_BYTES`]) over a 50-node delta.
pub fn delivered_bytes_per_node(ladder: &CodecLadder, tier_share: &[f64], base: f64) -> f64 {
    let coded: f64 = tier_share.iter().sum();
    let features: f64 = tier_share
        .iter()
        .enumerate()
        .map(|(t, &s)| s * ladder.code_len(t) as f64)
        .sum();
    let extra_blocks = tier_share.iter().skip(1).filter(|&&s| s > 0.0).count() as f64;
    base + features
        + (1.0 - coded).max(0.0) * raw_feature_bytes(ladder.dim())
        + extra_blocks * TIER_BLOCK_FRAMING_BYTES / 50.0
}

/// Bytes per node of the non-feature columns of a typical 50-node delta
/// (id, position, size, label, framing), as measured by the wire's byte-count
/// test; used to turn the tier mix into delivered bytes.
pub const TYPICAL_NODE_OVERHEAD_BYTES: f64 = 11.75;

/// Framing of one more block of coded nodes in a delta (its field tags and
/// lengths), as measured by the wire's byte-count test.
pub const TIER_BLOCK_FRAMING_BYTES: f64 = 13.0;

/// Evaluates `ladder` on `table` under `policy`.
pub fn evaluate(
    ladder: &CodecLadder,
    table: &EmbeddingTable,
    policy: CompressionPolicy,
    selection: RowSelection,
) -> Result<CodecReport, CodecError> {
    let d = table.dim;
    if d != ladder.dim() {
        return Err(CodecError::Dimension {
            expected: ladder.dim(),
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
    let chosen = Compressor::new(ladder, policy).encode_checked(&features, n)?;
    let rank_rows = |f: &[f32]| -> Vec<usize> {
        let scores = matmul_transposed(f, n, &names, c, d);
        rows.iter()
            .enumerate()
            .map(|(j, &r)| {
                let target = candidate_class
                    .iter()
                    .position(|&k| k == table.rows[r].class);
                target.map_or(usize::MAX, |t| rank_of(&scores[j * c..(j + 1) * c], t))
            })
            .collect()
    };
    let raw = rank_rows(&features);
    // Per tier: every row coded at it, decoded as the service would.
    let mut decoded = Vec::with_capacity(ladder.tiers().len());
    for t in ladder.tiers() {
        let codes = t.encode(&features, n)?;
        decoded.push(rank_rows(&t.decode_trusted(&codes, n)));
    }
    let tier_of: Vec<Option<usize>> = chosen.iter().map(|c| c.as_ref().map(|(t, _)| *t)).collect();
    let delivered: Vec<usize> = (0..n)
        .map(|j| tier_of[j].map_or(raw[j], |t| decoded[t][j]))
        .collect();

    let mut members: [Vec<usize>; 3] = Default::default();
    for (j, &r) in rows.iter().enumerate() {
        let row = &table.rows[r];
        if raw[j] == usize::MAX {
            continue;
        }
        match table.classes[row.class].domain {
            Domain::Indoor => members[0].push(j),
            Domain::Other => members[1].push(j),
        }
        if row.name_free {
            members[2].push(j);
        }
    }
    let split = |js: &[usize]| -> SplitReport {
        let pick = |ranks: &[usize], js: &[usize]| -> RetrievalScores {
            RetrievalScores::from_ranks(&js.iter().map(|&j| ranks[j]).collect::<Vec<_>>(), c)
        };
        let share = |count: usize| {
            if js.is_empty() {
                0.0
            } else {
                count as f64 / js.len() as f64
            }
        };
        let tiers: Vec<TierSplit> = ladder
            .tiers()
            .iter()
            .enumerate()
            .map(|(t, tier)| {
                let at: Vec<usize> = js
                    .iter()
                    .copied()
                    .filter(|&j| tier_of[j] == Some(t))
                    .collect();
                TierSplit {
                    id: tier.tag().id.clone(),
                    code_len: ladder.code_len(t),
                    share: share(at.len()),
                    decoded: pick(&decoded[t], js),
                    delivered: pick(&delivered, &at),
                }
            })
            .collect();
        let shares: Vec<f64> = tiers.iter().map(|t| t.share).collect();
        SplitReport {
            n: js.len(),
            fallback_rate: share(js.iter().filter(|&&j| tier_of[j].is_none()).count()),
            delivered_bytes_per_node: delivered_bytes_per_node(
                ladder,
                &shares,
                TYPICAL_NODE_OVERHEAD_BYTES,
            ),
            raw: pick(&raw, js),
            decoded: pick(&decoded[0], js),
            delivered: pick(&delivered, js),
            tiers,
        }
    };
    let all: Vec<usize> = (0..n).filter(|&j| raw[j] != usize::MAX).collect();
    let whole = split(&all);
    Ok(CodecReport {
        codec: ladder.id().to_owned(),
        policy,
        raw_bytes: raw_feature_bytes(d) as usize,
        fallback_rate: whole.fallback_rate,
        delivered_bytes_per_node: whole.delivered_bytes_per_node,
        splits: Splits {
            indoor: split(&members[0]),
            other: split(&members[1]),
            name_free: split(&members[2]),
        },
    })
}

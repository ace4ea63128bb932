//! Values as the database's columns keep them, and back (the same in both
//! dialects; `sql/rows.rs` reads them off a row).

use cograph_core::graph::{Feature, NodeId, QuantizedFeature, RobotName};
use cograph_core::merge::AlignmentDecision;

use super::StoreError;

/// A node row.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredNode {
    /// Id.
    pub id: NodeId,
    /// Centre, robot frame.
    pub position: [f32; 3],
    /// Size.
    pub size: [f32; 3],
    /// Label.
    pub label: String,
    /// The code as sent, if coded.
    pub code: Option<Vec<i8>>,
    /// The feature as kept: the code alone when only it was (decoded again
    /// on replay), else the floats, or the wire's raw bytes and scale.
    pub feature: Feature,
}

/// A delta's tier counts as the `deltas.tier_counts` column holds them.
pub(super) fn tier_counts_json(counts: &cograph_core::codec::TierCounts) -> String {
    let map: serde_json::Map<String, serde_json::Value> = counts
        .iter()
        .map(|(len, n)| (len.to_string(), (*n).into()))
        .collect();
    serde_json::Value::Object(map).to_string()
}

/// The `deltas.tier_counts` column read back.
pub(super) fn tier_counts_from_json(
    json: &str,
) -> Result<cograph_core::codec::TierCounts, StoreError> {
    let bad = || StoreError::Corrupt(format!("tier counts {json:?}"));
    let map: serde_json::Map<String, serde_json::Value> =
        serde_json::from_str(json).map_err(|_| bad())?;
    map.iter()
        .map(|(len, n)| Ok((len.parse().map_err(|_| bad())?, n.as_u64().ok_or_else(bad)?)))
        .collect()
}

/// A full feature as its row keeps it: the `feature` blob and the
/// `raw_scale` column (the wire's raw bytes and their scale, or
/// little-endian f32s and NULL). None for a code.
pub(super) fn feature_blob(f: &Feature) -> Option<(Vec<u8>, Option<f64>)> {
    let floats = |f: &[f32]| f.iter().flat_map(|x| x.to_le_bytes()).collect();
    match f {
        Feature::Dense(f) => Some((floats(f), None)),
        Feature::Quantized(q) if q.norm == 1.0 => Some((
            q.bytes.iter().map(|&b| b as u8).collect(),
            Some(q.scale as f64),
        )),
        Feature::Quantized(q) => Some((floats(&q.values()), None)),
        Feature::Code(_) => None,
    }
}

/// What [`feature_blob`] wrote, back: the code when only it was kept.
pub(super) fn stored_feature(
    code: Option<&[i8]>,
    blob: Vec<u8>,
    raw_scale: Option<f64>,
) -> Result<Feature, StoreError> {
    Ok(match (code, raw_scale) {
        (Some(code), _) if blob.is_empty() => Feature::Code(code.to_vec()),
        (_, Some(scale)) => Feature::Quantized(QuantizedFeature::from_wire(
            scale as f32,
            blob.into_iter().map(|b| b as i8).collect(),
        )),
        (_, None) => Feature::Dense(
            floats_from_blob(&blob).ok_or_else(|| StoreError::Corrupt("feature".into()))?,
        ),
    })
}

/// Little-endian f32 bytes back to floats.
fn floats_from_blob(b: &[u8]) -> Option<Vec<f32>> {
    if !b.len().is_multiple_of(4) {
        return None;
    }
    Some(
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    )
}

/// An alignment decision as stored, with when it was taken.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredDecision {
    /// Order of the delta during which it was taken.
    pub ingest_order: i64,
    /// The decision.
    pub decision: AlignmentDecision,
    /// RFC 3339 time of the decision.
    pub decided_at: String,
}

/// Explored cells as stored: little-endian i32 pairs.
pub(super) fn pack_cells(cells: &[[i32; 2]]) -> Option<Vec<u8>> {
    (!cells.is_empty()).then(|| {
        cells
            .iter()
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect()
    })
}

/// [`pack_cells`] read back.
pub(super) fn unpack_cells(blob: Option<Vec<u8>>) -> Result<Vec<[i32; 2]>, StoreError> {
    let Some(b) = blob else {
        return Ok(Vec::new());
    };
    if b.len() % 8 != 0 {
        return Err(StoreError::Corrupt(format!("explored: {} bytes", b.len())));
    }
    Ok(b.chunks_exact(8)
        .map(|c| {
            let x = |k: usize| i32::from_le_bytes([c[k], c[k + 1], c[k + 2], c[k + 3]]);
            [x(0), x(4)]
        })
        .collect())
}

/// A stored robot name, checked.
pub(super) fn robot_name(s: String) -> Result<RobotName, StoreError> {
    RobotName::new(s).map_err(|_| StoreError::Corrupt("robot name".into()))
}

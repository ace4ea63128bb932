//! Fixed-point steps of the node columns.

use super::WireError;
use crate::graph::NodeId;

/// Position step: 1 cm, so the rounding error is at most 0.5 cm.
pub const POSITION_STEP_M: f32 = 0.01;
/// Size step: 2 cm, so the rounding error is at most 1 cm.
pub const SIZE_STEP_M: f32 = 0.02;
// Steps per metre, in f64 so that whole steps convert exactly.
const POSITIONS_PER_M: f64 = 100.0;
const SIZES_PER_M: f64 = 50.0;

/// Largest |coordinate| the wire carries (100 km; far beyond any indoor map,
/// well inside i32 centimetres).
pub const MAX_COORDINATE_M: f32 = 100_000.0;
/// Largest box side the wire carries.
pub const MAX_SIZE_M: f32 = 10_000.0;

/// `x` in whole steps of `1 / per_m` metres, when it lies in `range`.
fn to_steps(
    node: NodeId,
    field: &'static str,
    x: f32,
    range: std::ops::RangeInclusive<f32>,
    per_m: f64,
) -> Result<f64, WireError> {
    if !x.is_finite() || !range.contains(&x) {
        return Err(WireError::OutOfRange {
            node,
            field,
            value: x,
        });
    }
    Ok((x as f64 * per_m).round())
}

pub(super) fn position_to_cm(node: NodeId, x: f32) -> Result<i32, WireError> {
    let range = -MAX_COORDINATE_M..=MAX_COORDINATE_M;
    Ok(to_steps(node, "position", x, range, POSITIONS_PER_M)? as i32)
}

pub(super) fn cm_to_position(cm: i32) -> f32 {
    // Through f64: i32 centimetres far from the origin lose a step in f32 arithmetic.
    (cm as f64 / POSITIONS_PER_M) as f32
}

pub(super) fn size_to_steps(node: NodeId, s: f32) -> Result<u32, WireError> {
    Ok(to_steps(node, "size", s, 0.0..=MAX_SIZE_M, SIZES_PER_M)? as u32)
}

pub(super) fn steps_to_size(steps: u32) -> f32 {
    (steps as f64 / SIZES_PER_M) as f32
}

/// Quantizes a raw feature to int8 against its largest |component|.
pub(super) fn quantize_raw(f: &[f32]) -> (f32, impl Iterator<Item = u8> + '_) {
    let scale = f.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let inv = if scale > 0.0 { 127.0 / scale } else { 0.0 };
    (
        scale,
        f.iter()
            .map(move |x| ((x * inv).round().clamp(-127.0, 127.0) as i8) as u8),
    )
}

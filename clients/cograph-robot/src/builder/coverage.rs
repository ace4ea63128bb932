//! [`Coverage`]: which cells of the map frame the robot has observed, for
//! the merge's negative evidence ([`GraphDelta::explored`]).
//!
//! Every depth point within [`MAX_RANGE_M`] marks the quarter-metre square
//! of the floor plan it falls in; an explored cell (1 m, [`EXPLORED_CELL_M`]) is observed once
//! [`OBSERVED_SUBCELLS`] of its 16 squares have been seen. A cell that
//! reaches through a wall is seen on one side only, so it is not claimed.
//!
//! [`GraphDelta::explored`]: cograph_core::graph::GraphDelta::explored

use std::collections::{BTreeSet, HashMap};

use cograph_core::graph::EXPLORED_CELL_M;

/// Squares of a cell (of 16) that must have been seen for the cell to count.
pub const OBSERVED_SUBCELLS: u32 = 12;

/// Depth points farther than this (metres) mark nothing.
pub const MAX_RANGE_M: f32 = 4.0;

/// Seen squares, per explored cell (a 16-bit mask each).
#[derive(Clone, Debug, Default)]
pub struct Coverage {
    seen: HashMap<[i32; 2], u16>,
}

impl Coverage {
    /// Marks the square under map-frame point (x, y).
    pub fn mark(&mut self, x: f32, y: f32) {
        let sub = |v: f32| (v / (EXPLORED_CELL_M / 4.0)).floor().clamp(-4e8, 4e8) as i32;
        let (sx, sy) = (sub(x), sub(y));
        let bit = sx.rem_euclid(4) + 4 * sy.rem_euclid(4);
        *self
            .seen
            .entry([sx.div_euclid(4), sy.div_euclid(4)])
            .or_default() |= 1 << bit;
    }

    /// Folds in another frame's marks.
    pub fn merge(&mut self, other: Coverage) {
        for (cell, mask) in other.seen {
            *self.seen.entry(cell).or_default() |= mask;
        }
    }

    /// The cells observed so far, sorted.
    pub fn observed(&self) -> BTreeSet<[i32; 2]> {
        self.seen
            .iter()
            .filter(|(_, m)| m.count_ones() >= OBSERVED_SUBCELLS)
            .map(|(c, _)| *c)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cell_counts_once_most_of_it_was_seen() {
        let mut c = Coverage::default();
        // 11 of the 16 squares of cell [0, 0], and all of cell [-1, 2].
        for k in 0..11 {
            c.mark(0.125 + 0.25 * (k % 4) as f32, 0.125 + 0.25 * (k / 4) as f32);
        }
        for k in 0..16 {
            c.mark(
                -0.875 + 0.25 * (k % 4) as f32,
                2.125 + 0.25 * (k / 4) as f32,
            );
        }
        assert_eq!(c.observed(), [[-1, 2]].into());
        c.mark(0.875, 0.875);
        assert_eq!(c.observed(), [[-1, 2], [0, 0]].into());
    }
}

//! [`Spatial`]: the R-trees of node centres (each robot's, for negative
//! evidence; the global map's, for fusion and `near` queries, which holds
//! each centre on a grid, `global_map::on_grid`), with nodes of up to 16
//! entries instead of rstar's default 6.
//!
//! An entry is a 48-byte tree node whatever it holds, plus its share of the
//! nodes above it and of the nodes' spare room, which fewer, fuller nodes
//! cut: on 1e6 inserted points the default tree took 92.6 bytes an entry,
//! this one 74.1, at the same look-up time and about 8% more insert time
//! (a counting allocator, one run).

use rstar::{RStarInsertionStrategy, RTree, RTreeParams};

/// The trees' node sizes (rstar's R*-tree insertion).
#[derive(Clone, Copy, Debug)]
pub struct SpatialParams;

impl RTreeParams for SpatialParams {
    const MIN_SIZE: usize = 6;
    const MAX_SIZE: usize = 16;
    const REINSERTION_COUNT: usize = 4;
    type DefaultInsertionStrategy = RStarInsertionStrategy;
}

/// An R-tree of `T` with [`SpatialParams`].
pub type Spatial<T> = RTree<T, SpatialParams>;

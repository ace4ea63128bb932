//! Clustered features for benchmarks: each a row of the shipped embedding
//! table (a caption's embedding) plus Gaussian noise, normalised. Maps of
//! real objects look like this (many views of few classes), and uniform
//! random 384-d vectors do not: an ANN index's recall on those means nothing.

use crate::table::EmbeddingTable;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// Noise per dimension: a noisy feature keeps a cosine of about 0.9 with
/// its row (‖noise‖ ≈ 0.45 at 384 dims).
pub const NOISE: f32 = 0.023;

/// `n` features drawn from `table` with `seed`: for each, the table row it
/// came from and the unit feature.
pub fn clustered(table: &EmbeddingTable, n: usize, seed: u64) -> Vec<(usize, Vec<f32>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0f32, NOISE).expect("a finite positive deviation");
    (0..n)
        .map(|_| {
            let row = rng.random_range(0..table.rows.len());
            let mut f: Vec<f32> = table
                .embedding(row)
                .iter()
                .map(|x| x + noise.sample(&mut rng))
                .collect();
            crate::vector::normalize(&mut f);
            (row, f)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn features_are_unit_and_near_their_row_and_repeatable() {
        let table = crate::shipped::table();
        let a = clustered(&table, 50, 3);
        assert_eq!(a, clustered(&table, 50, 3));
        for (row, f) in &a {
            let c = crate::vector::dot(f, table.embedding(*row));
            assert!((0.8..0.97).contains(&c), "cosine to its row {c}");
            assert!((crate::vector::norm(f) - 1.0).abs() < 1e-4);
        }
    }
}

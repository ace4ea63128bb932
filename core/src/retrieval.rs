//! Ranking metrics for open-vocabulary retrieval, as HOV-SG reports them.

use serde::{Deserialize, Serialize};

/// Top-k accuracies and the AUC over k of a set of ranks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RetrievalScores {
    /// Number of queries.
    pub n: usize,
    /// Fraction whose true class ranks first.
    pub top1: f64,
    /// Fraction within the first 5.
    pub top5: f64,
    /// Fraction within the first 10.
    pub top10: f64,
    /// Area under the top-k accuracy curve for k = 1..=C, normalised to [0, 1]
    /// (HOV-SG's AUC_top-k): the mean over k of the top-k accuracy.
    pub auc: f64,
}

impl RetrievalScores {
    /// Scores of 1-based `ranks` among `classes` candidates.
    pub fn from_ranks(ranks: &[usize], classes: usize) -> Self {
        let n = ranks.len();
        if n == 0 || classes == 0 {
            return Self::default();
        }
        let within = |k: usize| ranks.iter().filter(|&&r| r <= k).count() as f64 / n as f64;
        // Σ_k [rank ≤ k] over k = 1..=C is C − rank + 1 for each query.
        let auc = ranks
            .iter()
            .map(|&r| (classes + 1).saturating_sub(r) as f64 / classes as f64)
            .sum::<f64>()
            / n as f64;
        Self {
            n,
            top1: within(1),
            top5: within(5),
            top10: within(10),
            auc,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auc_is_the_mean_of_the_top_k_curve() {
        let ranks = [1, 3, 10];
        let s = RetrievalScores::from_ranks(&ranks, 10);
        let curve: f64 = (1..=10)
            .map(|k| ranks.iter().filter(|&&r| r <= k).count() as f64 / 3.0)
            .sum::<f64>()
            / 10.0;
        assert!((s.auc - curve).abs() < 1e-12);
        assert!((s.top1 - 1.0 / 3.0).abs() < 1e-12);
        assert!((s.top5 - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.top10, 1.0);
    }
}

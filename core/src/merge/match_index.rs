//! [`MatchIndex`]: the global map's matching features in one
//! [`FeatureIndex`] per label, so that a robot node is compared with the
//! buckets it can plausibly match — its own label's, and the few whose mean
//! feature is nearest its own (which catches a confused label) — instead of
//! the whole map. Labels travel as indices into the team's shared
//! vocabulary, so one class is one bucket on every robot.

use rustc_hash::FxHashMap as HashMap;

use serde::{Deserialize, Serialize};

use super::FeatureIndex;
use crate::vector::dot;

/// Matching features by id, bucketed by label.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct MatchIndex {
    buckets: HashMap<String, Bucket>,
    label_of: HashMap<u64, String>,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct Bucket {
    features: FeatureIndex,
    // Sum of the bucket's features: its direction is the bucket's centroid.
    #[serde(with = "crate::saved::f32s")]
    sum: Vec<f32>,
}

/// A robot node looking for matches: its label and matching feature.
#[derive(Clone, Copy, Debug)]
pub struct MatchQuery<'a> {
    /// The node's label.
    pub label: &'a str,
    /// Its unit feature in the matching space.
    pub feature: &'a [f32],
}

impl MatchIndex {
    /// Number of features held.
    pub fn len(&self) -> usize {
        self.label_of.len()
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.label_of.is_empty()
    }

    /// Inserts or replaces `id`'s feature under `label`.
    pub fn upsert(&mut self, id: u64, label: &str, feature: &[f32]) {
        // The same label, others in the bucket: replaced in its row, the sum
        // changed as a removal and an insertion would change it (a bucket of
        // one is dropped and made again, as before).
        if self.label_of.get(&id).is_some_and(|l| l == label)
            && let Some(bucket) = self.buckets.get_mut(label)
            && bucket.features.len() > 1
            && let Some(old) = bucket.features.get(id)
            && old.len() == feature.len()
        {
            bucket.sum.iter_mut().zip(old).for_each(|(a, b)| *a -= b);
            bucket
                .sum
                .iter_mut()
                .zip(feature)
                .for_each(|(a, b)| *a += b);
            bucket.features.upsert(id, feature);
            return;
        }
        self.remove(id);
        let bucket = self.buckets.entry(label.to_owned()).or_default();
        if bucket.features.upsert(id, feature) {
            if bucket.sum.is_empty() {
                bucket.sum = vec![0.0; feature.len()];
            }
            bucket
                .sum
                .iter_mut()
                .zip(feature)
                .for_each(|(a, b)| *a += b);
            self.label_of.insert(id, label.to_owned());
        }
    }

    /// Removes `id`'s feature.
    pub fn remove(&mut self, id: u64) {
        let Some(label) = self.label_of.remove(&id) else {
            return;
        };
        let Some(bucket) = self.buckets.get_mut(&label) else {
            return;
        };
        if let Some(f) = bucket.features.get(id) {
            bucket.sum.iter_mut().zip(f).for_each(|(a, b)| *a -= b);
        }
        bucket.features.remove(id);
        if bucket.features.is_empty() {
            self.buckets.remove(&label);
        }
    }

    /// Each bucket's label, ids row by row and feature sum (what
    /// [`Self::from_buckets`] builds it back from).
    pub(crate) fn buckets(&self) -> impl Iterator<Item = (&str, Vec<u64>, &[f32])> {
        self.buckets
            .iter()
            .map(|(l, b)| (l.as_str(), b.features.ids(), b.sum.as_slice()))
    }

    /// The index of these buckets (label, features in row order, sum).
    pub(crate) fn from_buckets(buckets: Vec<(String, FeatureIndex, Vec<f32>)>) -> Self {
        let mut out = Self::default();
        for (label, features, sum) in buckets {
            for id in features.ids() {
                out.label_of.insert(id, label.clone());
            }
            out.buckets.insert(label, Bucket { features, sum });
        }
        out
    }

    /// The feature of `id`.
    pub fn get(&self, id: u64) -> Option<&[f32]> {
        self.buckets.get(self.label_of.get(&id)?)?.features.get(id)
    }

    /// For each query, the ids whose cosine with it is at least `min_cos`,
    /// best first (ties by id), at most `k`, searched in its own label's
    /// bucket and the `probe` buckets whose centroid is nearest its feature;
    /// `probe == 0` searches every bucket (exact, and linear in the map).
    pub fn top_matches(
        &self,
        queries: &[MatchQuery<'_>],
        min_cos: f32,
        k: usize,
        probe: usize,
    ) -> Vec<Vec<(u64, f32)>> {
        let mut out = vec![Vec::new(); queries.len()];
        let centroids: Vec<(&str, &[f32], f32)> = self
            .buckets
            .iter()
            .map(|(label, b)| {
                let norm = dot(&b.sum, &b.sum).sqrt().max(f32::MIN_POSITIVE);
                (label.as_str(), b.sum.as_slice(), norm)
            })
            .collect();
        // Bucket → the queries that search it.
        let mut plan: HashMap<&str, Vec<usize>> = HashMap::default();
        for (qi, q) in queries.iter().enumerate() {
            let chosen: Vec<&str> = if probe == 0 {
                self.buckets.keys().map(String::as_str).collect()
            } else {
                let mut near: Vec<(f32, &str)> = centroids
                    .iter()
                    .filter(|(label, _, _)| *label != q.label)
                    .map(|&(label, sum, norm)| (dot(q.feature, sum) / norm, label))
                    .collect();
                let p = probe.min(near.len());
                if p > 0 && p < near.len() {
                    near.select_nth_unstable_by(p - 1, |a, b| b.0.total_cmp(&a.0));
                }
                near.truncate(p);
                let mut chosen: Vec<&str> = near.into_iter().map(|(_, l)| l).collect();
                if self.buckets.contains_key(q.label) {
                    chosen.push(q.label);
                }
                chosen
            };
            for label in chosen {
                plan.entry(label).or_default().push(qi);
            }
        }
        for (label, members) in plan {
            let Some(bucket) = self.buckets.get(label) else {
                continue;
            };
            let feats: Vec<&[f32]> = members.iter().map(|&q| queries[q].feature).collect();
            let mut part: Vec<Vec<(u64, f32)>> = members.iter().map(|&q| out[q].clone()).collect();
            bucket
                .features
                .top_matches_into(&feats, min_cos, k, &mut part);
            for (&q, hits) in members.iter().zip(part) {
                out[q] = hits;
            }
        }
        // Buckets merged in hash order: make ties deterministic.
        for hits in &mut out {
            hits.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probing_finds_a_confused_label_and_exact_mode_matches_everything() {
        let mut index = MatchIndex::default();
        let chair = [1.0f32, 0.0, 0.0];
        let table = [0.0f32, 1.0, 0.0];
        let lamp = [0.0f32, 0.0, 1.0];
        for i in 0..10u64 {
            index.upsert(i, "chair", &chair);
            index.upsert(100 + i, "table", &table);
            index.upsert(200 + i, "lamp", &lamp);
        }
        // A chair labelled "lamp": its feature still finds the chair bucket.
        let q = MatchQuery {
            label: "lamp",
            feature: &chair,
        };
        let hits = &index.top_matches(&[q], 0.5, 3, 1)[0];
        assert_eq!(hits.iter().map(|h| h.0).collect::<Vec<_>>(), vec![0, 1, 2]);
        // Relabelling moves a node between buckets.
        index.upsert(0, "table", &chair);
        assert_eq!(index.len(), 30);
        assert_eq!(index.get(0), Some(&chair[..]));
        let exact = &index.top_matches(&[q], 0.5, 20, 0)[0];
        assert_eq!(exact.len(), 10);
        index.remove(0);
        assert!(index.get(0).is_none());
        assert_eq!(index.top_matches(&[q], 0.5, 20, 0)[0].len(), 9);
    }
}

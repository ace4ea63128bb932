//! [`MatchIndex`]: the global map's matching features in one
//! [`FeatureIndex`] per label, so that a robot node is compared with the
//! buckets it can plausibly match — its own label's, and the few whose mean
//! feature is nearest its own (which catches a confused label) — instead of
//! the whole map. Labels travel as indices into the team's shared
//! vocabulary, so one class is one bucket on every robot.

use rustc_hash::FxHashMap as HashMap;
use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::FeatureIndex;
use super::feature_index::HeldRow;
use crate::vector::dot;

/// Matching features by id, bucketed by label.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(from = "Vec<Bucket>")]
pub struct MatchIndex {
    // The buckets in the order their labels first came; one that empties
    // keeps its place (skipped while empty) until its label comes back.
    buckets: Vec<Bucket>,
    slot_of: HashMap<String, usize>,
    // Id → its bucket's place: a number, not a copy of the label per id.
    label_of: HashMap<u64, u32>,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct Bucket {
    label: String,
    features: FeatureIndex,
    // Sum of the bucket's features: its direction is the bucket's centroid
    // (empty while the bucket is).
    #[serde(with = "crate::saved::f32s")]
    sum: Vec<f32>,
}

impl Serialize for MatchIndex {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.buckets.serialize(s)
    }
}

impl From<Vec<Bucket>> for MatchIndex {
    fn from(buckets: Vec<Bucket>) -> Self {
        let mut out = Self::default();
        for (slot, b) in buckets.iter().enumerate() {
            out.slot_of.insert(b.label.clone(), slot);
            for id in b.features.ids() {
                out.label_of.insert(id, slot as u32);
            }
        }
        out.buckets = buckets;
        out
    }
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

    // The bucket of `label`, made (or taken up again) if need be.
    fn bucket_for(&mut self, label: &str) -> usize {
        if let Some(&slot) = self.slot_of.get(label) {
            return slot;
        }
        let slot = self.buckets.len();
        self.buckets.push(Bucket {
            label: label.to_owned(),
            ..Bucket::default()
        });
        self.slot_of.insert(label.to_owned(), slot);
        slot
    }

    /// Inserts or replaces `id`'s feature under `label` (held as
    /// [`FeatureIndex::held_form`] gives it; the bucket's sum adds what is
    /// held, so a removal takes off just what was added).
    pub fn upsert(&mut self, id: u64, label: &str, feature: &[f32]) {
        // Rounded to its codes once: the row and the sum take the same.
        self.upsert_held(id, label, &HeldRow::of(feature));
    }

    /// The row `id`'s feature is held as.
    pub(crate) fn held(&self, id: u64) -> Option<HeldRow> {
        let &slot = self.label_of.get(&id)?;
        self.buckets.get(slot as usize)?.features.held(id)
    }

    /// [`Self::upsert`] of a row another index holds: held as that very row
    /// ([`FeatureIndex::upsert_held`]).
    pub(crate) fn upsert_held(&mut self, id: u64, label: &str, row: &HeldRow) {
        // The same label, others in the bucket: replaced in its row, the sum
        // changed as a removal and an insertion would change it, value by
        // value (a bucket of one is emptied and filled again, its sum from
        // zero, as before).
        if let Some(&slot) = self.label_of.get(&id)
            && let Some(bucket) = self.buckets.get_mut(slot as usize)
            && bucket.label == label
            && bucket.features.len() > 1
            && bucket.sum.len() == row.codes.len()
        {
            if let Some(old) = bucket.features.values(id) {
                bucket
                    .sum
                    .iter_mut()
                    .zip(old.zip(row.values()))
                    .for_each(|(a, (was, is))| *a = *a - was + is);
            }
            bucket.features.upsert_held(id, row);
            return;
        }
        self.remove(id);
        let slot = self.bucket_for(label);
        let bucket = &mut self.buckets[slot];
        if bucket.features.upsert_held(id, row) {
            if bucket.sum.is_empty() {
                bucket.sum = vec![0.0; row.codes.len()];
            }
            bucket
                .sum
                .iter_mut()
                .zip(row.values())
                .for_each(|(a, b)| *a += b);
            self.label_of.insert(id, slot as u32);
        }
    }

    /// Removes `id`'s feature.
    pub fn remove(&mut self, id: u64) {
        let Some(slot) = self.label_of.remove(&id) else {
            return;
        };
        let Some(bucket) = self.buckets.get_mut(slot as usize) else {
            return;
        };
        if let Some(f) = bucket.features.values(id) {
            bucket.sum.iter_mut().zip(f).for_each(|(a, b)| *a -= b);
        }
        bucket.features.remove(id);
        if bucket.features.is_empty() {
            bucket.sum = Vec::new();
        }
    }

    /// Each bucket's label, ids row by row and feature sum, empty ones too
    /// (what [`Self::from_buckets`] builds it back from, in its order).
    pub(crate) fn buckets(&self) -> impl Iterator<Item = (&str, Vec<u64>, &[f32])> {
        self.buckets
            .iter()
            .map(|b| (b.label.as_str(), b.features.ids(), b.sum.as_slice()))
    }

    /// The index of these buckets (label, features, sum), in this order.
    pub(crate) fn from_buckets(buckets: Vec<(String, FeatureIndex, Vec<f32>)>) -> Self {
        buckets
            .into_iter()
            .map(|(label, features, sum)| Bucket {
                label,
                features,
                sum,
            })
            .collect::<Vec<_>>()
            .into()
    }

    /// The feature of `id`, as held.
    pub fn get(&self, id: u64) -> Option<Vec<f32>> {
        let &slot = self.label_of.get(&id)?;
        self.buckets.get(slot as usize)?.features.get(id)
    }

    /// Whether `id` has a feature here.
    pub fn contains(&self, id: u64) -> bool {
        self.label_of.contains_key(&id)
    }

    /// The cosine of unit `query` with `id`'s feature ([`FeatureIndex::score`]).
    pub fn score(&self, id: u64, query: &[f32]) -> Option<f32> {
        let &slot = self.label_of.get(&id)?;
        self.buckets.get(slot as usize)?.features.score(id, query)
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
        let held = || {
            self.buckets
                .iter()
                .enumerate()
                .filter(|(_, b)| !b.features.is_empty())
        };
        let centroids: Vec<(usize, &str, &[f32], f32)> = held()
            .map(|(slot, b)| {
                let norm = dot(&b.sum, &b.sum).sqrt().max(f32::MIN_POSITIVE);
                (slot, b.label.as_str(), b.sum.as_slice(), norm)
            })
            .collect();
        // Bucket → the queries that search it.
        let mut plan: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (qi, q) in queries.iter().enumerate() {
            let chosen: Vec<usize> = if probe == 0 {
                held().map(|(slot, _)| slot).collect()
            } else {
                let mut near: Vec<(f32, usize)> = centroids
                    .iter()
                    .filter(|(_, label, _, _)| *label != q.label)
                    .map(|&(slot, _, sum, norm)| (dot(q.feature, sum) / norm, slot))
                    .collect();
                let p = probe.min(near.len());
                if p > 0 && p < near.len() {
                    near.select_nth_unstable_by(p - 1, |a, b| b.0.total_cmp(&a.0));
                }
                near.truncate(p);
                let mut chosen: Vec<usize> = near.into_iter().map(|(_, s)| s).collect();
                if let Some(&own) = self.slot_of.get(q.label)
                    && !self.buckets[own].features.is_empty()
                {
                    chosen.push(own);
                }
                chosen
            };
            for slot in chosen {
                plan.entry(slot).or_default().push(qi);
            }
        }
        for (slot, members) in plan {
            let bucket = &self.buckets[slot];
            let feats: Vec<&[f32]> = members.iter().map(|&q| queries[q].feature).collect();
            let mut part: Vec<Vec<(u64, f32)>> = members.iter().map(|&q| out[q].clone()).collect();
            bucket
                .features
                .top_matches_into(&feats, min_cos, k, &mut part);
            for (&q, hits) in members.iter().zip(part) {
                out[q] = hits;
            }
        }
        // Ties in one order, whichever bucket a hit came from.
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
        assert_eq!(index.get(0), Some(chair.to_vec()));
        let exact = &index.top_matches(&[q], 0.5, 20, 0)[0];
        assert_eq!(exact.len(), 10);
        index.remove(0);
        assert!(index.get(0).is_none());
        assert_eq!(index.top_matches(&[q], 0.5, 20, 0)[0].len(), 9);
        // A bucket emptied and filled again starts its sum from nothing, and
        // an empty one is searched by no one.
        for i in 0..10u64 {
            index.remove(200 + i);
        }
        let lamp_q = MatchQuery {
            label: "lamp",
            feature: &lamp,
        };
        assert!(index.top_matches(&[lamp_q], 0.5, 5, 0)[0].is_empty());
        index.upsert(300, "lamp", &table);
        let bucket = &index.buckets[index.slot_of["lamp"]];
        assert_eq!(bucket.sum, table.to_vec());
        // Saved and read back: the same buckets in the same places.
        let bytes = postcard::to_stdvec(&index).expect("saved");
        let back: MatchIndex = postcard::from_bytes(&bytes).expect("loaded");
        assert_eq!(back.len(), index.len());
        assert_eq!(back.slot_of, index.slot_of);
        for id in [1u64, 105, 300] {
            assert_eq!(back.get(id), index.get(id));
        }
        assert_eq!(
            back.top_matches(&[q], 0.5, 20, 1),
            index.top_matches(&[q], 0.5, 20, 1)
        );
    }
}

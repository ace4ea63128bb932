//! The global map's saved form ([`SavedMap`] out, [`LoadedMap`] in): its
//! nodes, spatial index and edges as they stand, the order of its query rows
//! and of its matching buckets' rows, and each node's two features told by
//! how they are had back ([`Derived`]): nearly always from the members (the
//! robots' features are saved anyway), so a saved map holds each feature
//! once instead of three times.

use std::collections::{BTreeMap, HashMap};

use rayon::prelude::*;
use rstar::RTree;
use serde::{Deserialize, Serialize};

use super::{GlobalMap, GlobalNode, GlobalNodeId, Point};
use crate::merge::{FeatureIndex, MatchIndex, QueryIndex};

/// Which of a global node's features.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Space {
    /// What queries rank by.
    Query,
    /// What fusion compares.
    Matching,
}

/// How a saved global node's feature is had back, bit for bit.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(crate) enum Derived {
    /// Its only member's feature (a node as fused first).
    Copy,
    /// The unit mean of its members' features (a node as refreshed).
    Mean,
    /// Neither: the feature itself.
    Explicit(#[serde(with = "crate::saved::f32s")] Vec<f32>),
}

#[derive(Serialize)]
struct SavedBucket<'a> {
    label: &'a str,
    ids: Vec<u64>,
    #[serde(serialize_with = "crate::saved::f32s::serialize")]
    sum: &'a [f32],
}

#[derive(Deserialize)]
struct LoadedBucket {
    label: String,
    ids: Vec<u64>,
    #[serde(with = "crate::saved::f32s")]
    sum: Vec<f32>,
}

/// The global map to save.
#[derive(Serialize)]
pub(crate) struct SavedMap<'a> {
    nodes: &'a BTreeMap<GlobalNodeId, GlobalNode>,
    next_id: GlobalNodeId,
    index: &'a RTree<Point>,
    edges: &'a BTreeMap<(GlobalNodeId, GlobalNodeId), u32>,
    // The query rows' ids in slot order.
    slots: Vec<u64>,
    // The matching buckets, each with its ids row by row.
    buckets: Vec<SavedBucket<'a>>,
    // Per node in id order: how each feature is had back.
    pub(crate) query: Vec<Derived>,
    pub(crate) matching: Vec<Derived>,
}

/// A saved global map read back, its features not yet had back.
#[derive(Deserialize)]
pub(crate) struct LoadedMap {
    nodes: BTreeMap<GlobalNodeId, GlobalNode>,
    next_id: GlobalNodeId,
    index: RTree<Point>,
    edges: BTreeMap<(GlobalNodeId, GlobalNodeId), u32>,
    slots: Vec<u64>,
    buckets: Vec<LoadedBucket>,
    query: Vec<Derived>,
    matching: Vec<Derived>,
}

impl GlobalMap {
    /// The saved form; `had_back(node, space, how, out)` puts in `out` the
    /// feature that `how` ([`Derived::Copy`] or [`Derived::Mean`]) gives
    /// back for `node` (false: none), and a feature neither gives exactly
    /// is saved as it is.
    pub(crate) fn saved<F>(&self, had_back: F) -> SavedMap<'_>
    where
        F: Fn(&GlobalNode, Space, &Derived, &mut Vec<f32>) -> bool + Sync,
    {
        let how = |n: &GlobalNode, space: Space, buf: &mut Vec<f32>| {
            let held = match space {
                Space::Query => self.features.get(n.id),
                Space::Matching => self.matching.get(n.id),
            }
            .unwrap_or_default();
            [Derived::Copy, Derived::Mean]
                .into_iter()
                .find(|d| had_back(n, space, d, buf) && crate::vector::same_bits(buf, held))
                .unwrap_or_else(|| Derived::Explicit(held.to_vec()))
        };
        // Every node's features are had back to be checked: on every core
        // (a large map's save spent most of its time here, on one).
        let (query, matching) = self
            .nodes
            .par_iter()
            .map_init(Vec::new, |buf, (_, n)| {
                (how(n, Space::Query, buf), how(n, Space::Matching, buf))
            })
            .unzip();
        SavedMap {
            nodes: &self.nodes,
            next_id: self.next_id,
            index: &self.index,
            edges: &self.edges,
            slots: self.features.ids_in_slot_order().collect(),
            buckets: self
                .matching
                .buckets()
                .map(|(label, ids, sum)| SavedBucket { label, ids, sum })
                .collect(),
            query,
            matching,
        }
    }

    /// The map `saved` gave, its features had back through `had_back` (as
    /// for [`Self::saved`]); Err names what does not fit together.
    pub(crate) fn from_saved<F>(l: LoadedMap, had_back: F) -> Result<Self, String>
    where
        F: Fn(&GlobalNode, Space, &Derived, &mut Vec<f32>) -> bool + Sync,
    {
        if l.query.len() != l.nodes.len() || l.matching.len() != l.nodes.len() {
            return Err("a feature rule per node".into());
        }
        // Node id → its place in id order (where its rules are), and the node.
        let place: HashMap<GlobalNodeId, (usize, &GlobalNode)> = l
            .nodes
            .iter()
            .enumerate()
            .map(|(i, (&id, n))| (id, (i, n)))
            .collect();
        // Node `id`'s feature in `space`, into `buf`.
        let back = |id: u64, space: Space, buf: &mut Vec<f32>| -> Result<(), String> {
            let &(i, n) = place.get(&id).ok_or("a row of no node")?;
            let rules = match space {
                Space::Query => &l.query,
                Space::Matching => &l.matching,
            };
            match &rules[i] {
                Derived::Explicit(f) => {
                    buf.clear();
                    buf.extend_from_slice(f);
                }
                how if had_back(n, space, how, buf) => {}
                _ => return Err(format!("the features of global node {id}")),
            }
            Ok(())
        };
        // The two indexes are built at once, each on a core (a large map
        // spends most of its load here).
        let query_rows = || {
            let mut features = QueryIndex::default();
            let mut buf = Vec::new();
            for &id in &l.slots {
                back(id, Space::Query, &mut buf)?;
                features.upsert(id, &buf);
            }
            Ok::<_, String>(features)
        };
        let matching_rows = || {
            let mut buckets = Vec::with_capacity(l.buckets.len());
            let mut buf = Vec::new();
            for b in &l.buckets {
                let mut rows = FeatureIndex::default();
                rows.reserve(b.ids.len(), b.sum.len());
                for &id in &b.ids {
                    back(id, Space::Matching, &mut buf)?;
                    rows.upsert(id, &buf);
                }
                buckets.push((b.label.clone(), rows, b.sum.clone()));
            }
            Ok::<_, String>(buckets)
        };
        let (features, buckets) = rayon::join(query_rows, matching_rows);
        let (features, buckets) = (features?, buckets?);
        Ok(Self {
            nodes: l.nodes,
            next_id: l.next_id,
            features,
            index: l.index,
            edges: l.edges,
            matching: MatchIndex::from_buckets(buckets),
        })
    }
}

//! The global map's saved form: a head ([`SavedHead`] out, [`LoadedHead`]
//! in) with the next id and the order of its query rows and of its matching
//! buckets' rows, then its nodes and edges chunk by chunk of ids
//! ([`SavedChunk`], [`LoadedChunk`]), each chunk with the edit stamp it took
//! when it last changed, so a save leaves out the chunks saved before. Each
//! node's two features are told by how they are had back ([`Derived`]):
//! nearly always from the members (the robots' features are saved anyway),
//! so a saved map holds each feature once instead of three times. The
//! spatial index is not saved: its shape is never seen, so a load builds it
//! again from the centres.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::sync::Mutex;

use crate::merge::spatial::Spatial;
use serde::{Deserialize, Serialize};

use super::{GlobalMap, GlobalNode, GlobalNodeId, point};
use crate::graph::{QuantizedFeature, RobotName};
use crate::merge::edit_stamp::next_edit;
use crate::merge::feature_index::HeldRow;
use crate::merge::{FeatureIndex, MatchIndex, QueryIndex, QueryRow};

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

/// Ids per chunk of the saved global map: a chunk is saved (and stored)
/// again only when one of its nodes or edges, or a robot with a member in
/// it, changed. Small enough that a fusion here and there leaves most of a
/// large map out; large enough that a map of a million nodes is a few
/// hundred pieces.
pub(crate) const CHUNK_IDS: u64 = 4096;

/// The global map's head to save: what spans the whole map (the next id,
/// the query rows' order and the matching buckets), small beside its
/// nodes.
#[derive(Serialize)]
pub(crate) struct SavedHead<'a> {
    next_id: GlobalNodeId,
    // The query rows' ids in slot order.
    slots: Vec<u64>,
    // The matching buckets, each with its ids row by row.
    buckets: Vec<SavedBucket<'a>>,
}

/// A saved head read back.
#[derive(Deserialize)]
pub(crate) struct LoadedHead {
    next_id: GlobalNodeId,
    slots: Vec<u64>,
    buckets: Vec<LoadedBucket>,
}

/// One chunk of ids to save: its nodes in id order, each with how its two
/// features are had back (query, matching), and the edges whose low end is
/// one of them.
#[derive(Serialize)]
pub(crate) struct SavedChunk<'a> {
    pub(crate) nodes: Vec<(&'a GlobalNode, Derived, Derived)>,
    edges: Vec<(&'a (GlobalNodeId, GlobalNodeId), &'a u32)>,
}

/// A saved chunk read back, its features not yet had back.
#[derive(Deserialize)]
pub(crate) struct LoadedChunk {
    nodes: Vec<(GlobalNode, Derived, Derived)>,
    edges: Vec<((GlobalNodeId, GlobalNodeId), u32)>,
}

/// Each chunk's robots with a member in it, as of the chunk's stamp: kept
/// between saves so that a chunk unchanged since is not walked again. A
/// copied map starts without (it fills again on the next save).
#[derive(Debug, Default)]
pub(crate) struct RobotsByChunk(Mutex<HashMap<u64, (u64, Vec<RobotName>)>>);

impl Clone for RobotsByChunk {
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// The chunk of ids `id` is in.
pub(super) fn chunk_of(id: GlobalNodeId) -> u64 {
    id / CHUNK_IDS
}

// The ids of `chunk`.
fn ids_of(chunk: u64) -> std::ops::Range<GlobalNodeId> {
    chunk * CHUNK_IDS..(chunk + 1).saturating_mul(CHUNK_IDS)
}

impl GlobalMap {
    /// The head of the saved form.
    pub(crate) fn saved_head(&self) -> SavedHead<'_> {
        SavedHead {
            next_id: self.next_id,
            slots: self.features.ids_in_slot_order().collect(),
            buckets: self
                .matching
                .buckets()
                .map(|(label, ids, sum)| SavedBucket { label, ids, sum })
                .collect(),
        }
    }

    /// The chunks that hold a node or an edge, in order, each with its edit
    /// stamp.
    pub(crate) fn chunks(&self) -> Vec<(u64, u64)> {
        self.stamps
            .iter()
            .filter(|&(&c, _)| {
                let ids = ids_of(c);
                self.nodes.range(ids.clone()).next().is_some()
                    || self
                        .edges
                        .range((ids.start, 0)..(ids.end, 0))
                        .next()
                        .is_some()
            })
            .map(|(&c, &stamp)| (c, stamp))
            .collect()
    }

    /// The stamp the head took when it last changed.
    pub(crate) fn head_stamp(&self) -> u64 {
        self.head_stamp
    }

    /// The robots with a member in `chunk`, each once, in order: what its
    /// features are had back from.
    pub(crate) fn chunk_robots(&self, chunk: u64) -> Vec<RobotName> {
        let stamp = self.stamps.get(&chunk).copied();
        let mut known = self
            .robots_by_chunk
            .0
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some((s, robots)) = known.get(&chunk)
            && Some(*s) == stamp
        {
            return robots.clone();
        }
        drop(known);
        let mut robots: Vec<&RobotName> = self
            .nodes
            .range(ids_of(chunk))
            .flat_map(|(_, n)| n.members.iter().map(|m| &m.robot))
            .collect();
        robots.sort_unstable();
        robots.dedup();
        let robots: Vec<RobotName> = robots.into_iter().cloned().collect();
        if let Some(stamp) = stamp {
            known = self
                .robots_by_chunk
                .0
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            known.insert(chunk, (stamp, robots.clone()));
        }
        robots
    }

    /// `chunk` to save; `had_back(node, space, how, out)` puts in `out` the
    /// feature that `how` ([`Derived::Copy`] or [`Derived::Mean`]) gives
    /// back for `node` (false: none), and a feature neither gives exactly
    /// is saved as it is.
    pub(crate) fn saved_chunk<F>(&self, chunk: u64, had_back: F) -> SavedChunk<'_>
    where
        F: Fn(&GlobalNode, Space, &Derived, &mut Vec<f32>) -> bool,
    {
        let mut buf = Vec::new();
        let mut how = |n: &GlobalNode, space: Space| {
            let held = match space {
                Space::Query => self.features.get(n.id),
                Space::Matching => self.matching.get(n.id).map(Cow::Owned),
            }
            .unwrap_or_default();
            // A matching feature is held rounded to its codes: what a rule
            // gives is compared as the index would hold it.
            let same = |buf: &[f32]| match space {
                Space::Query => crate::vector::same_bits(buf, &held),
                Space::Matching => crate::vector::same_bits(&FeatureIndex::held_form(buf), &held),
            };
            [Derived::Copy, Derived::Mean]
                .into_iter()
                .find(|d| had_back(n, space, d, &mut buf) && same(&buf))
                .unwrap_or_else(|| Derived::Explicit(held.to_vec()))
        };
        let ids = ids_of(chunk);
        SavedChunk {
            nodes: self
                .nodes
                .range(ids.clone())
                .map(|(_, n)| (&**n, how(n, Space::Query), how(n, Space::Matching)))
                .collect(),
            edges: self.edges.range((ids.start, 0)..(ids.end, 0)).collect(),
        }
    }

    /// The map whose head and chunks were saved, its features had back
    /// through `had_back` (as for [`Self::saved_chunk`]), a query row that
    /// [`Derived::Copy`] gives held as the raw feature `copied_wire` names
    /// (the very floats), a matching row it gives as the very row
    /// `copied_row` names; Err names what does not fit together.
    pub(crate) fn from_saved<'r, F, W, R>(
        head: LoadedHead,
        chunks: Vec<LoadedChunk>,
        had_back: F,
        copied_wire: W,
        copied_row: R,
    ) -> Result<Self, String>
    where
        F: Fn(&GlobalNode, Space, &Derived, &mut Vec<f32>) -> bool + Sync,
        W: Fn(&GlobalNode) -> Option<&'r QuantizedFeature> + Sync,
        R: Fn(&GlobalNode) -> Option<HeldRow> + Sync,
    {
        let l = head;
        // Node id → the node and its two rules.
        let place: HashMap<GlobalNodeId, (&GlobalNode, &Derived, &Derived)> = chunks
            .iter()
            .flat_map(|c| c.nodes.iter().map(|(n, q, m)| (n.id, (n, q, m))))
            .collect();
        if place.len() != chunks.iter().map(|c| c.nodes.len()).sum::<usize>() {
            return Err("a global node saved twice".into());
        }
        // Node `id`'s feature in `space`, into `buf`.
        let back = |id: u64, space: Space, buf: &mut Vec<f32>| -> Result<(), String> {
            let &(n, query, matching) = place.get(&id).ok_or("a row of no node")?;
            let rule = match space {
                Space::Query => query,
                Space::Matching => matching,
            };
            match rule {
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
                let wire = match place.get(&id) {
                    Some(&(n, Derived::Copy, _)) => copied_wire(n),
                    _ => None,
                };
                match wire {
                    Some(q) => features.upsert_row(id, QueryRow::Wire(q)),
                    None => {
                        back(id, Space::Query, &mut buf)?;
                        features.upsert(id, &buf)
                    }
                };
            }
            Ok::<_, String>(features)
        };
        let matching_rows = || {
            let mut buckets = Vec::with_capacity(l.buckets.len());
            let mut buf = Vec::new();
            for b in &l.buckets {
                let mut rows = FeatureIndex::default();
                rows.reserve(b.ids.len());
                for &id in &b.ids {
                    let row = match place.get(&id) {
                        Some(&(n, _, Derived::Copy)) => copied_row(n),
                        _ => None,
                    };
                    match row {
                        Some(row) => rows.upsert_held(id, &row),
                        None => {
                            back(id, Space::Matching, &mut buf)?;
                            rows.upsert(id, &buf)
                        }
                    };
                }
                buckets.push((b.label.clone(), rows, b.sum.clone()));
            }
            Ok::<_, String>(buckets)
        };
        let (features, buckets) = rayon::join(query_rows, matching_rows);
        let (features, buckets) = (features?, buckets?);
        drop(place);
        let (mut nodes, mut edges, mut stamps) =
            (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
        for c in chunks {
            for (n, _, _) in c.nodes {
                stamps.entry(chunk_of(n.id)).or_insert_with(next_edit);
                nodes.insert(n.id, Box::new(n));
            }
            for (e, count) in c.edges {
                stamps.entry(chunk_of(e.0)).or_insert_with(next_edit);
                edges.insert(e, count);
            }
        }
        let index = Spatial::bulk_load_with_params(
            nodes.values().map(|n| point(n.position, n.id)).collect(),
        );
        Ok(Self {
            nodes,
            next_id: l.next_id,
            features,
            index,
            edges,
            stamps,
            head_stamp: next_edit(),
            robots_by_chunk: RobotsByChunk::default(),
            matching: MatchIndex::from_buckets(buckets),
        })
    }
}

//! A team map as bytes and back ([`TeamMap::save`], [`TeamMap::load`]), so
//! that a restart or a look at the past starts from a saved state instead of
//! replaying every delta. The bytes come out in pieces (`saved_bytes.rs`):
//! the top, the global map's head, its chunks of ids and one per robot; a
//! piece saved before with the edit stamp it still has can be left out
//! ([`TeamMap::save_leaving_out`]).
//!
//! What is saved is the state the deltas built, every index as it stands
//! (bucket sums, row orders, tree shapes) but the global map's spatial
//! index, whose shape is never seen (a load builds it again), so a loaded
//! map goes on exactly as the saved one would have: the same global ids,
//! the same scores, the same decisions. A global node's features are saved
//! as the rule that gives them back from its members' bit for bit (its
//! only member's, or their unit mean; checked as it is saved), so each
//! feature is saved once. Two things are not saved: the thresholds and the
//! matching codec (the loader passes them, and [`TeamMap::basis`] says
//! whether they are the ones the bytes were made under), and the cache of
//! links (a function of the graphs; a replayed map starts without it too).

use std::collections::BTreeMap;
use std::hash::{Hash, Hasher};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::fusion::{copied_row, copied_wire, member_feature};
use super::saved_bytes::{PieceKey, SavedBytes, SavedPiece, Segments};
use super::{Alignment, AlignmentKind, Centres, RobotState, TeamMap};
use crate::codec::FeatureCodec;
use crate::graph::{CoGraph, NodeId, RobotName};
use crate::merge::global_map::{LoadedChunk, LoadedHead};
use crate::merge::{GlobalMap, GlobalNodeId, MatchIndex, MergeConfig};

/// Bumped whenever the saved form changes, or what the same deltas build
/// (4: coded nodes matched by their first-tier code, not projected; 5: the
/// global map and each robot's graph and matching index as parts of their
/// own; 6: a matching index's ids of one feature on one row and its buckets
/// by place, a raw feature as the wire's bytes; 7: the global map as a head
/// and chunks of ids, without its spatial index; 8: matching features held
/// as int8 codes and a scale per row, which also changes what the same
/// deltas build; 9: each robot's spatial tree with nodes of up to 16
/// entries, `merge::spatial`): older bytes are then refused, and the map is
/// replayed under the new rule.
const FORMAT: u32 = 9;

// The saved form, in postcard, piece by piece (`SavedBytes`):
// - the top: the form, the anchor, the number of chunks and the number of
//   robots;
// - the global map's head as bytes;
// - each chunk of the global map as bytes;
// - each robot: its name and state, its graph and matching index as bytes
//   of their own.
// Each large part is bytes of its own so that loading reads them on every
// core at once instead of one after another; `save` writes them as the
// segments they were made in, so that saving never copies them into one
// buffer.

// A robot's fields besides its graph and matching index, in the order
// `LoadedRobot` reads them after those two.
#[derive(Serialize)]
struct SavedFields<'a> {
    heading: Option<f32>,
    alignment: &'a Option<Alignment>,
    last_attempt: (usize, usize, usize),
    assigned: &'a BTreeMap<NodeId, GlobalNodeId>,
    spatial: &'a Centres,
    evidence_at: &'a BTreeMap<NodeId, (u64, [f32; 3])>,
    evidence: u64,
    last_decision: Option<AlignmentKind>,
}

#[derive(Deserialize)]
struct LoadedRobot<'a> {
    graph: &'a [u8],
    index: &'a [u8],
    heading: Option<f32>,
    alignment: Option<Alignment>,
    last_attempt: (usize, usize, usize),
    assigned: BTreeMap<NodeId, GlobalNodeId>,
    spatial: Centres,
    evidence_at: BTreeMap<NodeId, (u64, [f32; 3])>,
    evidence: u64,
    last_decision: Option<AlignmentKind>,
}

// A robot's part of the saved form, in order: its name and its graph's
// length, the graph, its index's length, the index, its other fields.
struct RobotPart {
    head: Vec<u8>,
    graph: Vec<u8>,
    between: Vec<u8>,
    index: Vec<u8>,
    fields: Vec<u8>,
}

impl RobotPart {
    fn of(name: &RobotName, r: &RobotState) -> Result<Self, postcard::Error> {
        let (graph, index) = rayon::join(
            || postcard::to_stdvec(&r.graph),
            || postcard::to_stdvec(&r.index),
        );
        let (graph, index) = (graph?, index?);
        let fields = SavedFields {
            heading: r.heading,
            alignment: &r.alignment,
            last_attempt: r.last_attempt,
            assigned: &r.assigned,
            spatial: &r.spatial,
            evidence_at: &r.evidence_at,
            evidence: r.evidence,
            last_decision: r.last_decision,
        };
        Ok(Self {
            head: postcard::to_stdvec(&(name, graph.len()))?,
            between: postcard::to_stdvec(&index.len())?,
            fields: postcard::to_stdvec(&fields)?,
            graph,
            index,
        })
    }

    fn segments(self) -> Segments {
        let mut out = Segments::default();
        out.push_small(&self.head);
        out.push_large(self.graph);
        out.push_small(&self.between);
        out.push_large(self.index);
        out.push_small(&self.fields);
        out
    }
}

impl LoadedRobot<'_> {
    fn state(self) -> Result<RobotState, postcard::Error> {
        let (graph, index) = rayon::join(
            || postcard::from_bytes::<CoGraph>(self.graph),
            || postcard::from_bytes::<MatchIndex>(self.index),
        );
        let graph = graph?;
        Ok(RobotState {
            reach: super::reach(graph.nodes().values(), 0.0),
            graph,
            index: index?,
            heading: self.heading,
            alignment: self.alignment,
            last_attempt: self.last_attempt,
            assigned: self.assigned,
            spatial: self.spatial,
            evidence_at: self.evidence_at,
            evidence: self.evidence,
            last_decision: self.last_decision,
            edit: 0,
        })
    }
}

/// Why saved bytes cannot be loaded.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// Made by another version of the saved form.
    #[error("saved in form {found}; this build reads form {FORMAT}")]
    Format {
        /// The form the bytes say.
        found: u32,
    },
    /// Not a saved team map (cut short or damaged).
    #[error("not a saved team map: {0}")]
    Decode(#[from] postcard::Error),
    /// Read back, but its parts do not fit together.
    #[error("a saved team map whose parts do not fit: {0}")]
    Inconsistent(String),
}

impl TeamMap {
    /// What saved bytes must have been made under to be loaded into this
    /// map: the saved form, this build's version, the thresholds and the
    /// matching codec. A map built under other ones would differ from a
    /// replay under these, so its bytes are not used.
    pub fn basis(&self) -> String {
        let codec = self.matching_codec.as_ref().map_or_else(
            || "none".to_owned(),
            |c| format!("{}:{:08x}", c.tag().id, c.tag().fingerprint),
        );
        let config = serde_json::to_string(&self.config).unwrap_or_default();
        format!(
            "form {FORMAT}; cograph {}; matching {codec}; merge {config}",
            env!("CARGO_PKG_VERSION")
        )
    }

    /// The map's state as bytes ([`Self::load`] reads them, joined).
    pub fn save(&self) -> Result<SavedBytes, SnapshotError> {
        self.save_leaving_out(|_, _| false)
    }

    /// As [`Self::save`], but each piece (a robot, the global map's head or
    /// one of its chunks) for which `saved_before(key, edit)` holds is left
    /// out (its bytes are the ones saved when it had that edit stamp): a
    /// large robot that sent nothing since, or the part of a large map
    /// nobody mapped into, is neither serialised nor stored again.
    pub fn save_leaving_out<F>(&self, saved_before: F) -> Result<SavedBytes, SnapshotError>
    where
        F: Fn(&PieceKey, u64) -> bool + Sync,
    {
        let robots = &self.robots;
        let head_edit = self.map.head_stamp().max(1);
        let ((head, chunks), robot_pieces) = rayon::join(
            || {
                rayon::join(
                    || -> postcard::Result<Option<Segments>> {
                        if saved_before(&PieceKey::Head, head_edit) {
                            return Ok(None);
                        }
                        let bytes = postcard::to_stdvec(&self.map.saved_head())?;
                        Segments::length_prefixed(bytes).map(Some)
                    },
                    || {
                        self.map
                            .chunks()
                            .into_par_iter()
                            .map(|(c, stamp)| self.chunk_piece(c, stamp, &saved_before))
                            .collect::<Result<Vec<_>, postcard::Error>>()
                    },
                )
            },
            || {
                robots
                    .par_iter()
                    .map(|(name, r)| {
                        let key = PieceKey::Robot(name.clone());
                        let bytes = if saved_before(&key, r.edit) {
                            None
                        } else {
                            Some(RobotPart::of(name, r)?.segments())
                        };
                        Ok(SavedPiece {
                            key: Some(key),
                            edit: r.edit,
                            bytes,
                        })
                    })
                    .collect::<Result<Vec<_>, postcard::Error>>()
            },
        );
        let (head, chunks) = (head?, chunks?);
        let top = (FORMAT, &self.anchor, chunks.len(), robots.len());
        let mut first = Segments::default();
        first.push_small(&postcard::to_stdvec(&top)?);
        let mut pieces = vec![
            SavedPiece {
                key: None,
                edit: 0,
                bytes: Some(first),
            },
            SavedPiece {
                key: Some(PieceKey::Head),
                edit: head_edit,
                bytes: head,
            },
        ];
        pieces.extend(chunks);
        pieces.extend(robot_pieces?);
        Ok(SavedBytes { pieces })
    }

    // The piece of the global map's `chunk` (which took edit stamp
    // `stamp`), left out if `saved_before`. Its features are had back from
    // its members' robots, so its edit is the chunk's stamp with theirs.
    fn chunk_piece<F>(
        &self,
        chunk: u64,
        stamp: u64,
        saved_before: &F,
    ) -> postcard::Result<SavedPiece>
    where
        F: Fn(&PieceKey, u64) -> bool,
    {
        let mut hasher = std::hash::DefaultHasher::new();
        (chunk, stamp).hash(&mut hasher);
        for robot in self.map.chunk_robots(chunk) {
            (&robot, self.robots.get(&robot).map(|r| r.edit)).hash(&mut hasher);
        }
        // Never 0, the top's.
        let edit = (hasher.finish() >> 1).max(1);
        let key = PieceKey::Chunk(chunk);
        let bytes = if saved_before(&key, edit) {
            None
        } else {
            let robots = &self.robots;
            let saved = self.map.saved_chunk(chunk, |n, space, how, out| {
                member_feature(robots, n, space, how, out)
            });
            Some(Segments::length_prefixed(postcard::to_stdvec(&saved)?)?)
        };
        Ok(SavedPiece {
            key: Some(key),
            edit,
            bytes,
        })
    }

    /// The map [`Self::save`] saved, under `config` and `matching` (which
    /// must give the same [`Self::basis`] as the saved map's; the caller
    /// keeps the basis beside the bytes and checks it).
    pub fn load(
        config: MergeConfig,
        matching: Option<FeatureCodec>,
        bytes: &[u8],
    ) -> Result<Self, SnapshotError> {
        let (found, rest): (u32, &[u8]) = postcard::take_from_bytes(bytes)?;
        if found != FORMAT {
            return Err(SnapshotError::Format { found });
        }
        let (anchor, head, chunks, robots) = split(rest)?;
        // The parts at once: the global map beside the robots, each chunk
        // on a core, and each robot's graph beside its matching index.
        let ((head, chunks), robots) = rayon::join(
            || {
                rayon::join(
                    || postcard::from_bytes::<LoadedHead>(head),
                    || {
                        chunks
                            .into_par_iter()
                            .map(postcard::from_bytes::<LoadedChunk>)
                            .collect::<Result<Vec<_>, _>>()
                    },
                )
            },
            || {
                robots
                    .into_par_iter()
                    .map(|(name, r)| Ok((name, r.state()?)))
                    .collect::<Result<BTreeMap<_, _>, postcard::Error>>()
            },
        );
        let robots = super::robots::Robots::loaded(robots?);
        let map = GlobalMap::from_saved(
            head?,
            chunks?,
            |n, space, how, out| member_feature(&robots, n, space, how, out),
            |n| copied_wire(&robots, n),
            |n| copied_row(&robots, n),
        )
        .map_err(SnapshotError::Inconsistent)?;
        Ok(Self {
            config,
            robots,
            map,
            anchor,
            matching_codec: matching,
            links: BTreeMap::new(),
            cache: Default::default(),
            query_stale: Default::default(),
        })
    }
}

// The saved form after the form's number, in its parts: the anchor, the
// global map's head, its chunks and the robots (their large parts still
// bytes), checking that nothing follows the last robot.
#[allow(clippy::type_complexity)]
fn split(
    bytes: &[u8],
) -> Result<
    (
        Option<RobotName>,
        &[u8],
        Vec<&[u8]>,
        Vec<(RobotName, LoadedRobot<'_>)>,
    ),
    SnapshotError,
> {
    let ((anchor, chunks, robots), rest): ((Option<RobotName>, usize, usize), _) =
        postcard::take_from_bytes(bytes)?;
    let (head, mut rest) = postcard::take_from_bytes::<&[u8]>(rest)?;
    // Counts from the bytes, so no more room than the bytes can fill.
    let mut chunk_bytes = Vec::with_capacity(chunks.min(rest.len()));
    for _ in 0..chunks {
        let (c, r) = postcard::take_from_bytes::<&[u8]>(rest)?;
        chunk_bytes.push(c);
        rest = r;
    }
    let mut robot_parts = Vec::with_capacity(robots.min(rest.len()));
    for _ in 0..robots {
        let (robot, r) = postcard::take_from_bytes::<(RobotName, LoadedRobot)>(rest)?;
        robot_parts.push(robot);
        rest = r;
    }
    if !rest.is_empty() {
        return Err(SnapshotError::Inconsistent(format!(
            "{} bytes after the last robot",
            rest.len()
        )));
    }
    Ok((anchor, head, chunk_bytes, robot_parts))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::merge::AlignMode;
    use crate::merge::global_map::{Derived, Space};
    use crate::simulation::{Order, SimConfig, Simulation};

    // Each node's (query, matching) rules, as the chunks save them.
    fn rules(team: &TeamMap) -> Vec<(GlobalNodeId, Derived, Derived)> {
        let robots = &team.robots;
        team.map
            .chunks()
            .into_iter()
            .flat_map(|(c, _)| {
                team.map
                    .saved_chunk(c, |n, space, how, out| {
                        member_feature(robots, n, space, how, out)
                    })
                    .nodes
                    .into_iter()
                    .map(|(n, q, m)| (n.id, q, m))
            })
            .collect()
    }

    #[test]
    fn every_global_feature_is_saved_as_the_rule_that_gives_it_back() {
        let codec = crate::shipped::codec(crate::shipped::DEFAULT_CODEC)
            .and_then(Result::ok)
            .expect("the shipped codec");
        let sim = Simulation::generate(
            &crate::shipped::table(),
            &SimConfig {
                robots: 3,
                ..SimConfig::default()
            },
        );
        let mut team = TeamMap::with_matching_codec(MergeConfig::default(), codec);
        for (_, d) in sim.arrivals(Order::Interleaved) {
            team.apply(&d, AlignMode::Search).unwrap();
            // After every delta, not only the last: a query feature left
            // behind by fusion would be saved as it is.
            assert!(
                !rules(&team)
                    .iter()
                    .any(|(_, q, _)| matches!(q, Derived::Explicit(_)))
            );
        }
        let saved = rules(&team);
        assert_eq!(saved.len(), team.map.len(), "every node in a chunk");
        let fused = team.map.nodes().filter(|n| n.members.len() > 1).count();
        assert!(fused > 5, "{fused} fused nodes");
        let all: Vec<&Derived> = saved.iter().flat_map(|(_, q, m)| [q, m]).collect();
        assert!(all.iter().any(|d| matches!(d, Derived::Mean)));
        assert!(all.iter().any(|d| matches!(d, Derived::Copy)));
        assert!(
            !all.iter().any(|d| matches!(d, Derived::Explicit(_))),
            "a feature saved as it is"
        );
        // And each rule gives the feature back bit for bit.
        let robots = &team.robots;
        for (id, q, _) in &saved {
            let n = team.map.node(*id).unwrap();
            let mut back = Vec::new();
            assert!(member_feature(robots, n, Space::Query, q, &mut back));
            let held = team.map.feature(n.id).unwrap();
            assert!(
                back.iter()
                    .zip(held.iter())
                    .all(|(a, b)| a.to_bits() == b.to_bits())
            );
        }
    }
}

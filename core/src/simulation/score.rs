//! Scoring a merged map against a [`Simulation`]'s truth, as the paper's
//! Tables I and II do: objects found (R_obj), duplicates, recall at 1 and 5
//! of three kinds of query, and each robot's alignment error.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use super::Simulation;
use super::robots::held_out_rows;
use crate::graph::{NodeId, RobotName};
use crate::merge::{GlobalMap, Transform};
use crate::table::{EmbeddingTable, RowKind};
use crate::vector::distance;

/// A found object or a query hit is within this distance (metres) of the
/// object's true centre; the paper's 0.5 m.
pub const HIT_RADIUS: f32 = 0.5;

/// The paper's three kinds of query.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryKind {
    /// The class name ("appeared").
    Appeared,
    /// A synonym ("similar").
    Similar,
    /// A description that names neither the class nor a synonym, never seen
    /// by a robot ("descriptive").
    Descriptive,
}

impl QueryKind {
    /// All kinds, in table order.
    pub const ALL: [Self; 3] = [Self::Appeared, Self::Similar, Self::Descriptive];
}

/// One query of a scene: a table row whose class is in the house.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimQuery {
    /// Its kind.
    pub kind: QueryKind,
    /// The class sought.
    pub class: usize,
    /// The table row whose embedding is the query.
    pub row: usize,
}

/// A node of the merged map, as the score needs it.
#[derive(Clone, Debug, PartialEq)]
pub struct MapNodeTruth {
    /// Centre, global frame.
    pub position: [f32; 3],
    /// The robot nodes fused into it.
    pub members: Vec<(RobotName, NodeId)>,
}

impl MapNodeTruth {
    /// Every node of an in-process global map.
    pub fn of_map(map: &GlobalMap) -> Vec<Self> {
        map.nodes()
            .map(|n| Self {
                position: n.position,
                members: n
                    .members
                    .iter()
                    .map(|m| (m.robot.clone(), m.node))
                    .collect(),
            })
            .collect()
    }
}

/// An alignment whose translation is off by more than this (metres) is wrong.
pub const WRONG_TRANSLATION_M: f32 = 1.0;
/// ... or whose yaw is off by more than this (degrees).
pub const WRONG_YAW_DEGREES: f32 = 10.0;

/// One robot's alignment against the truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AlignmentError {
    /// The robot.
    pub robot: String,
    /// Whether it ended aligned.
    pub aligned: bool,
    /// |t − t_true| (metres), when aligned.
    pub translation: Option<f32>,
    /// |yaw − yaw_true| (degrees), when aligned.
    pub yaw_degrees: Option<f32>,
}

impl AlignmentError {
    /// Aligned, and off by more than [`WRONG_TRANSLATION_M`] or [`WRONG_YAW_DEGREES`].
    pub fn is_wrong(&self) -> bool {
        self.translation.is_some_and(|t| t > WRONG_TRANSLATION_M)
            || self.yaw_degrees.is_some_and(|y| y > WRONG_YAW_DEGREES)
    }
}

impl Simulation {
    /// Robot `r`'s alignment (`None`: pending) against the truth. The
    /// translation error is measured where the robot's map is: how far the
    /// alignment puts the centre of its objects from their true centre (so
    /// odometry drift, which bends the map, does not count at the frame's
    /// origin, far from anything the robot saw).
    pub fn alignment_error(&self, r: usize, got: Option<Transform>) -> AlignmentError {
        let want = self.true_alignment(r);
        let (local, world) = self.object_centres(r);
        AlignmentError {
            robot: self.robots[r].robot.to_string(),
            aligned: got.is_some(),
            translation: got.map(|t| distance(t.apply(local), world)),
            yaw_degrees: got.map(|t| {
                crate::merge::transform::wrap_angle(t.yaw - want.yaw)
                    .abs()
                    .to_degrees()
            }),
        }
    }
}

impl Simulation {
    // The mean centre of robot `r`'s true detections in its own frame (as
    // it sent them) and in the global frame (the truth). Each is sent once
    // and never taken back (only false detections are).
    fn object_centres(&self, r: usize) -> ([f32; 3], [f32; 3]) {
        let robot = &self.robots[r];
        let object_of: BTreeMap<NodeId, usize> = robot
            .observed
            .iter()
            .filter_map(|o| Some((o.node, o.object?)))
            .collect();
        let mut local = [0.0f32; 3];
        let mut world = [0.0f32; 3];
        let mut n = 0.0f32;
        for node in robot.deltas.iter().flat_map(|d| &d.nodes) {
            let Some(&object) = object_of.get(&node.id) else {
                continue;
            };
            let g = self.global_position(object);
            for j in 0..3 {
                local[j] += node.position[j];
                world[j] += g[j];
            }
            n += 1.0;
        }
        if n == 0.0 {
            return ([0.0; 3], self.true_alignment(r).translation);
        }
        (local.map(|x| x / n), world.map(|x| x / n))
    }
}

/// A scene's scores.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SceneScore {
    /// Objects some robot detected.
    pub observed: usize,
    /// Of those, objects with a global node within [`HIT_RADIUS`].
    pub found: usize,
    /// Global nodes beyond the first of one object (by their members' truth).
    pub duplicates: usize,
    /// Global nodes that fused members of different objects.
    pub conflated: usize,
    /// Per robot but robot 0.
    pub alignments: Vec<AlignmentError>,
    /// Per query kind: (queries, hits in the top 1, hits in the top 5).
    pub retrieval: BTreeMap<QueryKind, (usize, usize, usize)>,
}

impl Simulation {
    /// The scene's queries: for each class of a detected object, its name
    /// row, its first synonym row, and its held-out description.
    pub fn queries(&self, table: &EmbeddingTable) -> Vec<SimQuery> {
        let held = held_out_rows(table);
        let classes: BTreeSet<usize> = self
            .observed_objects()
            .iter()
            .map(|&i| self.house.objects[i].class)
            .collect();
        let first_of = |class: usize, kind: RowKind| {
            table
                .rows
                .iter()
                .position(|r| r.class == class && r.kind == kind)
        };
        let mut out = Vec::new();
        for class in classes {
            let rows = [
                (QueryKind::Appeared, first_of(class, RowKind::Name)),
                (QueryKind::Similar, first_of(class, RowKind::Synonym)),
                (QueryKind::Descriptive, held[class]),
            ];
            for (kind, row) in rows {
                if let Some(row) = row {
                    out.push(SimQuery { kind, class, row });
                }
            }
        }
        out
    }

    /// Objects that at least one robot detected.
    pub fn observed_objects(&self) -> BTreeSet<usize> {
        self.robots
            .iter()
            .flat_map(|r| r.observed.iter().filter_map(|o| o.object))
            .collect()
    }

    /// Whether any of `results` (centres, global frame) lies within
    /// [`HIT_RADIUS`] of an object of `class`.
    pub fn is_hit(&self, class: usize, results: &[[f32; 3]]) -> bool {
        (0..self.house.objects.len())
            .filter(|&i| self.house.objects[i].class == class)
            .any(|i| {
                let g = self.global_position(i);
                results.iter().any(|p| distance(*p, g) <= HIT_RADIUS)
            })
    }

    /// Scores a merged map, the robots' final alignments (robot order; `None`
    /// while pending) and each query's ranked result centres.
    pub fn score(
        &self,
        nodes: &[MapNodeTruth],
        alignments: &[Option<Transform>],
        queries: &[(SimQuery, Vec<[f32; 3]>)],
    ) -> SceneScore {
        let observed = self.observed_objects();
        let found = observed
            .iter()
            .filter(|&&i| {
                let g = self.global_position(i);
                nodes.iter().any(|n| distance(n.position, g) <= HIT_RADIUS)
            })
            .count();
        // Each member's truth, by (robot name, node).
        let truth: BTreeMap<(&RobotName, NodeId), Option<usize>> = self
            .robots
            .iter()
            .flat_map(|r| {
                r.observed
                    .iter()
                    .map(move |o| ((&r.robot, o.node), o.object))
            })
            .collect();
        let mut per_object: BTreeMap<usize, usize> = BTreeMap::new();
        let mut conflated = 0;
        for n in nodes {
            let objects: BTreeSet<Option<usize>> = n
                .members
                .iter()
                .map(|(r, id)| truth.get(&(r, *id)).copied().flatten())
                .collect();
            if objects.len() > 1 {
                conflated += 1;
            }
            // A node counts for the object most of its members detect.
            let mut votes: BTreeMap<usize, usize> = BTreeMap::new();
            for (r, id) in &n.members {
                if let Some(Some(o)) = truth.get(&(r, *id)) {
                    *votes.entry(*o).or_default() += 1;
                }
            }
            if let Some((&o, _)) = votes
                .iter()
                .max_by_key(|(o, c)| (**c, std::cmp::Reverse(**o)))
            {
                *per_object.entry(o).or_default() += 1;
            }
        }
        let duplicates = per_object.values().map(|c| c.saturating_sub(1)).sum();
        let alignments = (1..self.robots.len())
            .map(|r| self.alignment_error(r, alignments.get(r).copied().flatten()))
            .collect();
        let mut retrieval: BTreeMap<QueryKind, (usize, usize, usize)> = BTreeMap::new();
        for (q, results) in queries {
            let e = retrieval.entry(q.kind).or_default();
            e.0 += 1;
            e.1 += usize::from(self.is_hit(q.class, &results[..results.len().min(1)]));
            e.2 += usize::from(self.is_hit(q.class, &results[..results.len().min(5)]));
        }
        SceneScore {
            observed: observed.len(),
            found,
            duplicates,
            conflated,
            alignments,
            retrieval,
        }
    }
}

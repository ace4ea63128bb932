//! The team map in Foxglove's schemas: each global node a
//! `foxglove.SceneEntity` (a box to scale, coloured by the robot that saw it
//! first, with its label), the edges one entity of lines, the robots' frames
//! `foxglove.FrameTransforms` from their alignments, query hits a scene of
//! their own. Pure functions of the service's JSON model, so the live view,
//! the MCAP export and the RViz markers draw by the same rules.

use std::collections::{BTreeMap, BTreeSet};

use cograph_core::merge::GlobalNodeId;
use cograph_core::wire::api::{
    AlignmentState, MapChange, MapNodeView, MapView, QueryResult, RobotList,
};
use foxglove::messages::{
    Color, CubePrimitive, FrameTransform, FrameTransforms, LinePrimitive, Point3, Pose, Quaternion,
    SceneEntity, SceneEntityDeletion, SceneUpdate, TextPrimitive, Vector3, line_primitive,
    scene_entity_deletion,
};

/// The global frame: where the map's nodes are, and the robots' frames'
/// parent.
pub const MAP_FRAME: &str = "map";

/// The map as the change feed has built it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MapState {
    /// Nodes by id.
    pub nodes: BTreeMap<GlobalNodeId, MapNodeView>,
    /// Edges, `[a, b]` with a < b.
    pub edges: BTreeSet<[GlobalNodeId; 2]>,
}

impl MapState {
    /// Applies a change in the order the service announces it: removals,
    /// the nodes as they became, then the edges (a snapshot replaces all).
    pub fn apply(&mut self, c: &MapChange) {
        if c.snapshot {
            *self = Self::default();
        }
        for id in &c.removed {
            self.nodes.remove(id);
        }
        self.nodes
            .extend(c.upserted.iter().map(|n| (n.id, n.clone())));
        for e in &c.removed_edges {
            self.edges.remove(e);
        }
        self.edges.extend(c.added_edges.iter().copied());
    }
}

impl From<MapView> for MapState {
    fn from(m: MapView) -> Self {
        Self {
            nodes: m.nodes.into_iter().map(|n| (n.id, n)).collect(),
            edges: m.edges.into_iter().collect(),
        }
    }
}

/// A scene entity's id for global node `id`.
pub fn entity_id(id: GlobalNodeId) -> String {
    format!("node/{id}")
}

/// The id of the entity holding every edge.
pub const EDGES_ID: &str = "edges";

// A fixed, well-spread colour per robot name (FNV-1a of the name → hue).
fn robot_color(robot: &str, alpha: f64) -> Color {
    let h = robot.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    });
    let hue = (h % 360) as f64 / 60.0;
    let x = 1.0 - (hue % 2.0 - 1.0).abs();
    let (r, g, b) = match hue as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    Color { r, g, b, a: alpha }
}

fn vector([x, y, z]: [f32; 3]) -> Vector3 {
    Vector3 {
        x: x.into(),
        y: y.into(),
        z: z.into(),
    }
}

fn at(position: [f32; 3]) -> Pose {
    Pose {
        position: Some(vector(position)),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

// A box with its label just above it.
fn labelled_box(
    id: String,
    position: [f32; 3],
    size: [f32; 3],
    label: String,
    color: Color,
) -> SceneEntity {
    let [x, y, z] = position;
    SceneEntity {
        frame_id: MAP_FRAME.into(),
        id,
        cubes: vec![CubePrimitive {
            pose: Some(at(position)),
            size: Some(vector(size)),
            color: Some(color),
        }],
        texts: vec![TextPrimitive {
            pose: Some(at([x, y, z + size[2] / 2.0 + 0.1])),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: Some(Color {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            }),
            text: label,
        }],
        ..Default::default()
    }
}

/// Global node `n`'s colour: its first member's robot's.
pub fn node_color(n: &MapNodeView) -> Color {
    robot_color(n.members.first().map_or("", |m| m.robot.as_str()), 0.6)
}

/// Global node `n` as a box to scale, in its colour.
pub fn node_entity(n: &MapNodeView) -> SceneEntity {
    labelled_box(
        entity_id(n.id),
        n.position,
        n.size,
        n.label.clone(),
        node_color(n),
    )
}

/// Every edge as one line list between node centres.
pub fn edges_entity(state: &MapState) -> SceneEntity {
    let point = |id: &GlobalNodeId| {
        state.nodes.get(id).map(|n| {
            let [x, y, z] = n.position;
            Point3 {
                x: x.into(),
                y: y.into(),
                z: z.into(),
            }
        })
    };
    let points = state
        .edges
        .iter()
        .filter_map(|[a, b]| Some([point(a)?, point(b)?]))
        .flatten()
        .collect();
    SceneEntity {
        frame_id: MAP_FRAME.into(),
        id: EDGES_ID.into(),
        lines: vec![LinePrimitive {
            r#type: line_primitive::Type::LineList as i32,
            pose: Some(at([0.0; 3])),
            thickness: 2.0,
            scale_invariant: true,
            points,
            color: Some(Color {
                r: 0.8,
                g: 0.8,
                b: 0.8,
                a: 0.8,
            }),
            ..Default::default()
        }],
        ..Default::default()
    }
}

fn delete_all() -> SceneEntityDeletion {
    SceneEntityDeletion {
        r#type: scene_entity_deletion::Type::All as i32,
        ..Default::default()
    }
}

/// The whole map: what a viewer that just subscribed is sent.
pub fn full_update(state: &MapState) -> SceneUpdate {
    let mut entities: Vec<SceneEntity> = state.nodes.values().map(node_entity).collect();
    entities.push(edges_entity(state));
    SceneUpdate {
        deletions: vec![delete_all()],
        entities,
    }
}

/// What `change` (already applied to `state`) changed in the scene: removed
/// nodes deleted, changed ones replaced, and the edges redrawn.
pub fn change_update(state: &MapState, change: &MapChange) -> SceneUpdate {
    if change.snapshot {
        return full_update(state);
    }
    let deletions = change
        .removed
        .iter()
        .map(|id| SceneEntityDeletion {
            r#type: scene_entity_deletion::Type::MatchingId as i32,
            id: entity_id(*id),
            ..Default::default()
        })
        .collect();
    let mut entities: Vec<SceneEntity> = change.upserted.iter().map(node_entity).collect();
    entities.push(edges_entity(state));
    SceneUpdate {
        deletions,
        entities,
    }
}

/// What changed from `prev` to `next` (two looks at the map): nodes gone
/// deleted, nodes new or changed replaced, the edges redrawn.
pub fn diff_update(prev: &MapState, next: &MapState) -> SceneUpdate {
    let deletions = prev
        .nodes
        .keys()
        .filter(|id| !next.nodes.contains_key(id))
        .map(|id| SceneEntityDeletion {
            r#type: scene_entity_deletion::Type::MatchingId as i32,
            id: entity_id(*id),
            ..Default::default()
        })
        .collect();
    let mut entities: Vec<SceneEntity> = next
        .nodes
        .values()
        .filter(|n| prev.nodes.get(&n.id) != Some(*n))
        .map(node_entity)
        .collect();
    entities.push(edges_entity(next));
    SceneUpdate {
        deletions,
        entities,
    }
}

/// Robot `robot`'s frame in the map frame, aligned by `yaw` and
/// `translation`: p_map = Rz(yaw) p + t.
pub fn frame(robot: &str, yaw: f32, translation: [f32; 3]) -> FrameTransform {
    let yaw = f64::from(yaw);
    FrameTransform {
        parent_frame_id: MAP_FRAME.into(),
        child_frame_id: robot.into(),
        translation: Some(vector(translation)),
        rotation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
            w: (yaw / 2.0).cos(),
        }),
        ..Default::default()
    }
}

/// Each aligned robot's frame in the map frame.
pub fn transforms(robots: &RobotList) -> FrameTransforms {
    let transforms = robots
        .robots
        .iter()
        .filter(|r| r.alignment.state == AlignmentState::Aligned)
        .filter_map(|r| Some(frame(&r.robot, r.alignment.yaw?, r.alignment.translation?)))
        .collect();
    FrameTransforms { transforms }
}

/// The hits of a standing query: each hit's box, a little larger than its
/// node, labelled with the query and its score.
pub fn hits_update(query: &str, hits: &[QueryResult]) -> SceneUpdate {
    let entities = hits
        .iter()
        .enumerate()
        .map(|(rank, h)| {
            let [x, y, z] = h.size;
            labelled_box(
                format!("hit/{query}/{}", rank + 1),
                h.position,
                [x + 0.1, y + 0.1, z + 0.1],
                format!("{query} #{} {:.2}: {}", rank + 1, h.score, h.label),
                Color {
                    r: 1.0,
                    g: 0.85,
                    b: 0.0,
                    a: 0.35,
                },
            )
        })
        .collect();
    SceneUpdate {
        deletions: vec![delete_all()],
        entities,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cograph_core::wire::api::MemberView;

    fn node(id: u64, x: f32, robot: &str) -> MapNodeView {
        MapNodeView {
            id,
            position: [x, 0.0, 1.0],
            size: [0.4, 0.4, 0.4],
            label: format!("thing {id}"),
            members: vec![MemberView {
                robot: robot.into(),
                node: id as u32,
            }],
            feature: None,
        }
    }

    #[test]
    fn changes_build_the_map_and_the_scene_follows_them() {
        let mut state = MapState::default();
        let first = MapChange {
            sequence: 1,
            snapshot: true,
            upserted: vec![node(1, 0.0, "a"), node(2, 2.0, "b")],
            removed: vec![],
            added_edges: vec![[1, 2]],
            removed_edges: vec![],
        };
        state.apply(&first);
        let full = change_update(&state, &first);
        assert_eq!(
            full.deletions[0].r#type,
            scene_entity_deletion::Type::All as i32
        );
        assert_eq!(full.entities.len(), 3);
        let lines = &full.entities[2].lines[0];
        assert_eq!(lines.points.len(), 2);
        assert_eq!(lines.points[1].x, 2.0);
        // Robots keep their colours; different robots differ.
        let colour = |e: &SceneEntity| e.cubes[0].color.unwrap();
        assert_ne!(colour(&full.entities[0]), colour(&full.entities[1]));
        assert_eq!(colour(&full.entities[0]), robot_color("a", 0.6));

        let second = MapChange {
            sequence: 2,
            snapshot: false,
            upserted: vec![node(3, 4.0, "a")],
            removed: vec![1],
            added_edges: vec![[2, 3]],
            removed_edges: vec![[1, 2]],
        };
        state.apply(&second);
        let up = change_update(&state, &second);
        assert_eq!(up.deletions.len(), 1);
        assert_eq!(up.deletions[0].id, "node/1");
        assert_eq!(up.entities[0].id, "node/3");
        assert_eq!(up.entities[1].lines[0].points.len(), 2);
        assert_eq!(state.nodes.keys().copied().collect::<Vec<_>>(), [2, 3]);
        assert_eq!(full_update(&state).entities.len(), 3);
    }
}

//! The global map as a Spark-DSG scene graph in its node-link JSON: the file
//! that Hydra's tools and the `spark_dsg` Python package load with
//! `DynamicSceneGraph.load`. Every global node becomes a node of the
//! `OBJECTS` layer (2) with `ObjectNodeAttributes`; edges are plain
//! `EdgeAttributes`. The cograph label is the node's `name`; its index in the
//! label vocabulary is its `semantic_label`, and the graph's metadata maps
//! the indices back to names.

use serde_json::{Value, json};

use super::api::MapView;
use crate::vocabulary::LabelVocabulary;

/// The Spark-DSG file-format version written (the `spark_dsg` 1.1 series).
pub const SPARK_DSG_VERSION: (u8, u8, u8) = (1, 1, 3);

/// Spark-DSG's `OBJECTS` layer.
const OBJECTS_LAYER: u64 = 2;

/// `semantic_label` of a label outside the vocabulary: Spark-DSG's "none".
const NO_LABEL: u64 = u32::MAX as u64;

/// A node id as Spark-DSG writes it: a gtsam-style symbol, the character in
/// the top byte and the index below it (`O(12)` for global node 12).
pub fn object_symbol(global_node: u64) -> u64 {
    (u64::from(b'O') << 56) | (global_node & ((1 << 56) - 1))
}

/// The Spark-DSG JSON of `map`; a node's `semantic_feature` is its feature
/// when `map` carries features, else empty.
pub fn spark_dsg_json(map: &MapView, vocabulary: &LabelVocabulary) -> Value {
    let nodes: Vec<Value> = map
        .nodes
        .iter()
        .map(|n| {
            let feature = n.feature.as_deref().unwrap_or(&[]);
            let semantic_label = vocabulary.index_of(&n.label).map_or(NO_LABEL, u64::from);
            json!({
                "id": object_symbol(n.id),
                "layer": OBJECTS_LAYER,
                "partition": 0,
                "attributes": {
                    "type": "ObjectNodeAttributes",
                    "position": n.position,
                    "name": n.label,
                    "semantic_label": semantic_label,
                    "semantic_feature": {
                        "rows": feature.len(),
                        "cols": usize::from(!feature.is_empty()),
                        "data": feature,
                    },
                    "bounding_box": {
                        "type": "AABB",
                        "dimensions": n.size,
                        "world_P_center": n.position,
                        "world_R_center": identity(),
                    },
                    "color": {"r": 0, "g": 0, "b": 0, "a": 255},
                    "registered": true,
                    "world_R_object": identity(),
                    "is_active": false,
                    "is_predicted": false,
                    "last_update_time_ns": 0,
                    "mesh_connections": [],
                    "metadata": {
                        "cograph_id": n.id,
                        "members": n.members,
                    },
                },
            })
        })
        .collect();
    let edges: Vec<Value> = map
        .edges
        .iter()
        .map(|[a, b]| {
            json!({
                "source": object_symbol(*a),
                "target": object_symbol(*b),
                "info": {"type": "EdgeAttributes", "weight": 1.0, "weighted": false, "metadata": {}},
            })
        })
        .collect();
    let label_names: serde_json::Map<String, Value> = vocabulary
        .names()
        .iter()
        .enumerate()
        .map(|(i, name)| (i.to_string(), Value::from(name.as_str())))
        .collect();
    let (major, minor, patch) = SPARK_DSG_VERSION;
    let layer = |l: u64| json!({"layer": l, "partition": 0});
    json!({
        "SPARK_DSG_header": {
            "project_name": "main",
            "version": {"major": major, "minor": minor, "patch": patch},
        },
        "directed": false,
        "multigraph": false,
        "nodes": nodes,
        "edges": edges,
        "layer_keys": [layer(2), layer(3), layer(4), layer(5)],
        "layer_names": {
            "OBJECTS": layer(2),
            "AGENTS": layer(2),
            "PLACES": layer(3),
            "ROOMS": layer(4),
            "BUILDINGS": layer(5),
        },
        "metadata": {"cograph": {"label_names": label_names}},
    })
}

fn identity() -> Value {
    json!({"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0})
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::api::{MapNodeView, MemberView};

    #[test]
    fn nodes_carry_symbol_ids_boxes_labels_and_features() {
        let vocabulary = LabelVocabulary::new(vec!["chair".into(), "table".into()]);
        let node = |id, label: &str, feature| MapNodeView {
            id,
            position: [1.0, 2.0, 0.5],
            size: [0.4, 0.4, 0.9],
            label: label.into(),
            members: vec![MemberView {
                robot: "robot_a".into(),
                node: 7,
            }],
            feature,
        };
        let map = MapView {
            nodes: vec![
                node(3, "table", Some(vec![0.6, 0.8])),
                node(4, "lamp", None),
            ],
            edges: vec![[3, 4]],
        };
        let g = spark_dsg_json(&map, &vocabulary);
        let n = &g["nodes"][0];
        assert_eq!(n["id"], 0x4F00_0000_0000_0003_u64);
        assert_eq!(n["attributes"]["semantic_label"], 1);
        assert_eq!(n["attributes"]["name"], "table");
        assert_eq!(
            n["attributes"]["bounding_box"]["dimensions"][2],
            0.9_f32 as f64
        );
        assert_eq!(n["attributes"]["semantic_feature"]["rows"], 2);
        assert_eq!(n["attributes"]["semantic_feature"]["cols"], 1);
        assert_eq!(
            n["attributes"]["metadata"]["members"][0]["robot"],
            "robot_a"
        );
        // A label outside the vocabulary is Spark-DSG's "no label".
        assert_eq!(g["nodes"][1]["attributes"]["semantic_label"], NO_LABEL);
        assert_eq!(g["nodes"][1]["attributes"]["semantic_feature"]["cols"], 0);
        assert_eq!(g["edges"][0]["source"], object_symbol(3));
        assert_eq!(g["edges"][0]["target"], object_symbol(4));
        assert_eq!(g["metadata"]["cograph"]["label_names"]["1"], "table");
    }
}

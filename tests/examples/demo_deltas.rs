//! Writes `data/examples/robot_b_delta1.json`: robot_b's view of the room in
//! `robot_a_delta1.json`, from its own frame (rotated 1.2 rad and shifted by
//! (3, -2, 0) m), with other description rows of each class as its features,
//! 2 cm of position noise, and three objects robot_a did not see.
//!
//! `cargo run -p cograph-tests --example demo_deltas`

use std::path::Path;

use cograph_core::merge::Transform;
use cograph_core::table::RowKind;
use cograph_core::vector::dot;
use cograph_core::wire::{JsonDelta, JsonNode};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let t = cograph_tests::table();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/examples");
    let a: JsonDelta =
        serde_json::from_str(&std::fs::read_to_string(data.join("robot_a_delta1.json"))?)?;
    let yaw = 1.2f32;
    // p_a = Rz(yaw) p_b + shift.
    let b_in_a = Transform {
        yaw,
        translation: [3.0, -2.0, 0.0],
    };
    let to_b = |p: [f32; 3]| b_in_a.inverse().apply(p);
    // A different view: the description row of the class least like robot_a's feature.
    let view = |label: &str, not_like: Option<&[f32]>| -> Option<Vec<f32>> {
        let class = t.classes.iter().position(|c| c.name == label)?;
        let rows = (0..t.rows.len())
            .filter(|&i| t.rows[i].class == class && t.rows[i].kind == RowKind::Description);
        let row = match not_like {
            Some(f) => {
                rows.min_by(|&x, &y| dot(t.embedding(x), f).total_cmp(&dot(t.embedding(y), f)))?
            }
            None => rows.max()?,
        };
        Some(t.embedding(row).to_vec())
    };
    let noise = [0.013f32, -0.018, 0.007, -0.011, 0.02, 0.004];
    let mut nodes = Vec::new();
    for (k, n) in a.nodes.iter().filter(|n| n.id != 2).enumerate() {
        let mut p = to_b(n.position);
        p[0] += noise[k % 6];
        p[1] -= noise[(k + 3) % 6];
        nodes.push(JsonNode {
            id: 100 + n.id,
            position: p,
            size: n.size,
            label: n.label.clone(),
            feature: view(&n.label, n.feature.as_deref()),
            code: None,
            code_bytes: None,
        });
    }
    for (id, label, p) in [
        (201, "fire extinguisher", [6.2f32, 1.1, 0.45]),
        (202, "radiator", [7.0, -1.5, 0.5]),
        (203, "trash can", [5.4, 3.0, 0.4]),
    ] {
        nodes.push(JsonNode {
            id,
            position: to_b(p),
            size: [0.25, 0.25, 0.6],
            label: label.into(),
            feature: view(label, None),
            code: None,
            code_bytes: None,
        });
    }
    let b = JsonDelta {
        robot: Some("robot_b".into()),
        seq: 1,
        heading: a.heading.map(|h| h + yaw),
        codec: None,
        edges: vec![
            [101, 103],
            [103, 104],
            [104, 105],
            [105, 106],
            [106, 108],
            [103, 201],
            [201, 202],
            [201, 203],
        ],
        nodes,
        explored: Vec::new(),
        removed_nodes: Vec::new(),
        removed_edges: Vec::new(),
    };
    for n in &b.nodes {
        if n.feature.is_none() {
            return Err(format!("no description rows for {}", n.label).into());
        }
    }
    std::fs::write(data.join("robot_b_delta1.json"), serde_json::to_string(&b)?)?;
    println!("wrote {}", data.join("robot_b_delta1.json").display());
    Ok(())
}

//! The team map as RViz draws it: a `visualization_msgs/msg/MarkerArray`
//! (ROS 2 Jazzy) in CDR, for a `ros2msg` channel of the MCAP export, so
//! that `ros2 bag play` of the file drives RViz. Each message holds the
//! whole map: a DELETEALL, then per node a CUBE (to scale, coloured as in
//! the Foxglove scene) and a TEXT_VIEW_FACING label, and one LINE_LIST of
//! the edges.

use serde::Serialize;

use super::scene::{self, MAP_FRAME, MapState};

/// The message type.
pub const TYPE: &str = "visualization_msgs/msg/MarkerArray";

/// Its definition as `ros2msg` schema data: the message and every type it
/// uses, as rosbags' typestore for Jazzy writes it
/// (`ros2/schemas/visualization_msgs.msg.MarkerArray.msg`).
pub const DEFINITION: &str =
    include_str!("../../../../ros2/schemas/visualization_msgs.msg.MarkerArray.msg");

// Marker's `type` and `action` constants.
const CUBE: i32 = 1;
const LINE_LIST: i32 = 5;
const TEXT_VIEW_FACING: i32 = 9;
const DELETEALL: i32 = 3;

#[derive(Serialize, Default)]
struct Time {
    sec: i32,
    nanosec: u32,
}

#[derive(Serialize, Default)]
struct Header {
    stamp: Time,
    frame_id: String,
}

#[derive(Serialize, Default, Clone, Copy)]
struct Xyz {
    x: f64,
    y: f64,
    z: f64,
}

#[derive(Serialize, Default)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}

#[derive(Serialize, Default)]
struct Pose {
    position: Xyz,
    orientation: Quaternion,
}

#[derive(Serialize, Default, Clone, Copy)]
struct Rgba {
    r: f32,
    g: f32,
    b: f32,
    a: f32,
}

#[derive(Serialize, Default)]
struct CompressedImage {
    header: Header,
    format: String,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
}

#[derive(Serialize, Default)]
struct MeshFile {
    filename: String,
    #[serde(with = "serde_bytes")]
    data: Vec<u8>,
}

#[derive(Serialize, Default)]
struct Uv {
    u: f32,
    v: f32,
}

// Field for field `visualization_msgs/msg/Marker` of Jazzy.
#[derive(Serialize, Default)]
struct Marker {
    header: Header,
    ns: String,
    id: i32,
    r#type: i32,
    action: i32,
    pose: Pose,
    scale: Xyz,
    color: Rgba,
    lifetime: Time,
    frame_locked: bool,
    points: Vec<Xyz>,
    colors: Vec<Rgba>,
    texture_resource: String,
    texture: CompressedImage,
    uv_coordinates: Vec<Uv>,
    text: String,
    mesh_resource: String,
    mesh_file: MeshFile,
    mesh_use_embedded_materials: bool,
}

#[derive(Serialize)]
struct MarkerArray {
    markers: Vec<Marker>,
}

fn xyz([x, y, z]: [f32; 3]) -> Xyz {
    Xyz {
        x: x.into(),
        y: y.into(),
        z: z.into(),
    }
}

fn rgba(c: &foxglove::messages::Color) -> Rgba {
    Rgba {
        r: c.r as f32,
        g: c.g as f32,
        b: c.b as f32,
        a: c.a as f32,
    }
}

/// The markers of `state` stamped `nanos` (since the epoch), as CDR bytes
/// with their encapsulation header.
pub fn encode(state: &MapState, nanos: u64) -> Vec<u8> {
    let header = || Header {
        stamp: Time {
            sec: (nanos / 1_000_000_000) as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        },
        frame_id: MAP_FRAME.into(),
    };
    let at = |position: Xyz| Pose {
        position,
        orientation: Quaternion {
            w: 1.0,
            ..Default::default()
        },
    };
    let mut markers = vec![Marker {
        header: header(),
        action: DELETEALL,
        ..Default::default()
    }];
    for n in state.nodes.values() {
        let color = rgba(&scene::node_color(n));
        // Two markers per node: ids 2n and 2n + 1 (RViz keys markers by
        // namespace and id).
        let id = (n.id as i32).wrapping_mul(2);
        markers.push(Marker {
            header: header(),
            ns: "nodes".into(),
            id,
            r#type: CUBE,
            pose: at(xyz(n.position)),
            scale: xyz(n.size),
            color,
            ..Default::default()
        });
        let [x, y, z] = n.position;
        markers.push(Marker {
            header: header(),
            ns: "labels".into(),
            id: id.wrapping_add(1),
            r#type: TEXT_VIEW_FACING,
            pose: at(xyz([x, y, z + n.size[2] / 2.0 + 0.1])),
            scale: Xyz {
                z: 0.2,
                ..Default::default()
            },
            color: Rgba {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            },
            text: n.label.clone(),
            ..Default::default()
        });
    }
    let edges = scene::edges_entity(state);
    let points = edges.lines[0]
        .points
        .iter()
        .map(|p| Xyz {
            x: p.x,
            y: p.y,
            z: p.z,
        })
        .collect();
    markers.push(Marker {
        header: header(),
        ns: "edges".into(),
        r#type: LINE_LIST,
        pose: at(Xyz::default()),
        scale: Xyz {
            x: 0.02,
            ..Default::default()
        },
        color: Rgba {
            r: 0.8,
            g: 0.8,
            b: 0.8,
            a: 0.8,
        },
        points,
        ..Default::default()
    });
    let mut bytes = vec![0, 1, 0, 0];
    // Plain structs of numbers, strings and sequences always serialise.
    cdr_encoding::to_writer::<_, byteorder::LittleEndian, _>(&mut bytes, &MarkerArray { markers })
        .expect("markers serialise");
    bytes
}

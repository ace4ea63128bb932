//! The ROS 2 messages a bag's frames come from, as their CDR bytes decode
//! (`cdr-encoding`, serde): field for field the `.msg` definitions of ROS 2
//! Jazzy, up to the last field read (CDR has no field names, so a prefix
//! of a message decodes and the rest is left unread).

use serde::Deserialize;

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the epoch.
    pub fn nanos(&self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Deserialize)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame it is in.
    pub frame_id: String,
}

/// The start of every stamped message: its header.
#[derive(Debug, Deserialize)]
pub struct Stamped {
    /// The header.
    pub header: Header,
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Deserialize)]
pub struct Image<'a> {
    /// Stamp and frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `16UC1`, `mono16`, `32FC1`, `rgb8`, ...
    pub encoding: String,
    /// Whether multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// The pixels.
    #[serde(borrow, with = "serde_bytes")]
    pub data: &'a [u8],
}

/// The start of an image: what is checked before its pixels are needed.
#[derive(Debug, Deserialize)]
pub struct ImageHead {
    /// Stamp and frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// The pixel encoding.
    pub encoding: String,
}

/// `sensor_msgs/msg/CameraInfo`, up to the projection matrix.
#[derive(Debug, Deserialize)]
pub struct CameraInfo {
    /// Stamp and frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `plumb_bob`, `rational_polynomial`, ... or empty.
    pub distortion_model: String,
    /// Distortion coefficients.
    pub d: Vec<f64>,
    /// The intrinsics, row-major 3 × 3.
    pub k: [f64; 9],
}

/// `geometry_msgs/msg/Vector3` and `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

/// `geometry_msgs/msg/Transform` and `geometry_msgs/msg/Pose` (the same
/// fields in the same order).
#[derive(Clone, Copy, Debug, Deserialize)]
pub struct Transform {
    /// Translation (position).
    pub translation: Vector3,
    /// Rotation (orientation).
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Child → parent.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Deserialize)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `nav_msgs/msg/Odometry`, up to the pose (its covariance and twist are
/// not read).
#[derive(Debug, Deserialize)]
pub struct Odometry {
    /// Stamp and the parent (odometry) frame.
    pub header: Header,
    /// The child (body) frame.
    pub child_frame_id: String,
    /// Child → parent.
    pub pose: Transform,
}

/// `nav_msgs/msg/MapMetaData`.
#[derive(Debug, Deserialize)]
pub struct MapMetaData {
    /// When the map was loaded.
    pub map_load_time: Time,
    /// Metres per cell.
    pub resolution: f32,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell (0, 0)'s corner in the map frame.
    pub origin: Transform,
}

/// `nav_msgs/msg/OccupancyGrid`.
#[derive(Debug, Deserialize)]
pub struct OccupancyGrid<'a> {
    /// Stamp and frame.
    pub header: Header,
    /// Size and placement.
    pub info: MapMetaData,
    /// Row-major from cell (0, 0): -1 unknown, 0 to 100 occupancy.
    #[serde(borrow, with = "serde_bytes")]
    pub data: &'a [u8],
}

/// `cograph_msgs/msg/InstanceFeatures` (`ros2/cograph_msgs/msg/` in the
/// repository): one FO image's per-instance features.
#[derive(Debug, Deserialize)]
pub struct InstanceFeatures {
    /// The FO image's stamp.
    pub header: Header,
    /// Floats per row.
    pub dim: u32,
    /// Row i is instance i's feature (row 0 unused).
    pub data: Vec<f32>,
}

/// Decodes a message's CDR bytes: the 4-byte encapsulation header (CDR,
/// little- or big-endian) and then the fields.
pub fn decode<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, String> {
    let (kind, body) = match bytes {
        [0, kind, _, _, body @ ..] => (*kind, body),
        _ => return Err("not CDR: no encapsulation header".into()),
    };
    let decoded = match kind {
        1 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        k => return Err(format!("CDR encapsulation {k} is not plain CDR")),
    };
    decoded.map(|(v, _)| v).map_err(|e| e.to_string())
}

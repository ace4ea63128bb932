//! The wire format: a [`GraphDelta`](crate::graph::GraphDelta) as the
//! protobuf `cograph.v1.GraphDelta`, with nodes stored column-wise and
//! quantized.
//!
//! Per node: id (delta-coded varint, usually 1 byte), centre in whole
//! centimetres (zigzag varints, 2 bytes each within ±81.9 m), box size in
//! units of 2 cm (1 byte each up to 2.54 m), label index (1 to 2 bytes), and
//! the code (k bytes) or, for raw nodes, D int8 bytes plus a 4-byte scale.
//! Rounding bounds the error at 0.5 cm for positions and 1 cm for sizes.
//!
//! [`accept_delta`] is the accept path every transport (and every fuzz
//! target) takes a delta's bytes through. [`api`] holds the JSON model of the service's REST bodies; [`spark_dsg`]
//! writes the global map as a Spark-DSG scene graph.

mod accept;
pub mod api;
mod decode;
mod encode;
mod error;
mod json;
mod map_name;
mod quantize;
mod query;
pub mod spark_dsg;

pub use accept::{AcceptError, AcceptRules, CodecFacts, DeltaBody, accept_delta};
pub use decode::{DecodeLimits, decode_delta};
pub use encode::encode_delta;
pub use error::WireError;
pub use json::{JsonCodec, JsonDelta, JsonNode, shipped_fingerprint};
pub use map_name::MapName;
pub use quantize::{MAX_COORDINATE_M, MAX_SIZE_M, POSITION_STEP_M, SIZE_STEP_M};
pub use query::{QueryError, map_query};

/// A time as the API takes and gives it (`at`, `received_at`): RFC 3339 in
/// UTC (`2026-12-14T22:31:00Z`, fractions of a second allowed); the one
/// reading of it for the service and its tools.
pub fn parse_time(at: &str) -> Result<std::time::SystemTime, humantime::TimestampError> {
    humantime::parse_rfc3339_weak(at.trim())
}

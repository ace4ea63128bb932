//! The feature codec: an MLP encoder squeezes a D-dim feature into a k-number
//! code, quantized to int8, and the matching decoder expands it back.
//!
//! - [`weights`]: the safetensors file format (weights plus metadata), read
//!   and written from bytes.
//! - [`dense`]: a batched linear layer in plain Rust (BatchNorm folded in).
//! - [`feature_codec`]: [`FeatureCodec`], encode and decode, one or batched.
//! - [`validation`]: [`CompressionPolicy`] and [`Compressor`], which decide per
//!   node whether the code keeps what a query needs, else send it raw.

pub mod dense;
mod error;
pub mod feature_codec;
pub mod validation;
pub mod weights;

pub use error::CodecError;
pub use feature_codec::FeatureCodec;
pub use validation::{CompressionPolicy, CompressionStats, Compressor};
pub use weights::{BatchNormWeights, CodecWeights, LinearWeights};

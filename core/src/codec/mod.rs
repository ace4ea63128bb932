//! The feature codecs: an MLP encoder squeezes a D-dim feature into a
//! k-number code, quantized to int8, and the matching decoder expands it
//! back; transform codes of 16 to 128 bytes keep more; a ladder of them sends
//! each node at the cheapest that keeps its ranking.
//!
//! - [`weights`]: the safetensors file format (weights plus metadata), read
//!   and written from bytes.
//! - [`dense`]: a batched linear layer in plain Rust (BatchNorm folded in).
//! - [`feature_codec`]: [`FeatureCodec`], encode and decode, one or batched.
//! - [`transform`]: [`TransformBasis`] and [`TransformCodec`], the transform
//!   codes of the middle tiers.
//! - `memo`: the decoded codes a codec keeps, looked up when a code comes
//!   again.
//! - [`ladder`]: [`CodecLadder`], the tiers a node may travel at, named on the
//!   wire as one codec.
//! - [`validation`]: [`CompressionPolicy`] and [`Compressor`], which pick per
//!   node the cheapest tier whose code keeps what a query needs, else raw.

pub mod dense;
mod error;
pub mod feature_codec;
pub mod ladder;
mod memo;
pub mod transform;
pub mod validation;
pub mod weights;

pub use error::CodecError;
pub use feature_codec::FeatureCodec;
pub use ladder::{CodecLadder, Tier, TierCounts, tier_counts};
pub use transform::{TransformBasis, TransformCodec};
pub use validation::{CompressionPolicy, CompressionStats, Compressor, TierCode};
pub use weights::{BatchNormWeights, CodecWeights, LinearWeights};

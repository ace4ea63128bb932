//! cograph's core: the COGraph model, its compact wire format and the learned
//! feature codec, with no IO, no async and no network or database dependency,
//! so that a robot can link it alone.
//!
//! # Layout
//! - [`graph`]: robots, nodes, edges, deltas, and [`graph::CoGraph`], one
//!   robot's graph that deltas are applied to.
//! - [`vocabulary`]: the label vocabulary shared by a team; labels travel as
//!   indices into it.
//! - [`wire`]: the protobuf delta (`cograph.v1.GraphDelta`) and its
//!   column-wise, quantized node encoding.
//! - [`codec`]: the feature codec (an MLP encoder to a k-number code and its
//!   decoder), loaded from safetensors bytes and run in plain Rust, plus the
//!   pre-compression validation that decides which nodes travel raw.
//! - [`table`]: the embedding table format (`rows.tsv`, `vocab.json`,
//!   `embeddings.f32`) used for training and evaluation, parsed from bytes.
//! - [`retrieval`]: ranking metrics (top-k, AUC over k).
//! - [`codec_eval`]: a codec scored on a table (raw, decoded, delivered).
//! - [`merge`]: the team map: robots' graphs aligned by place recognition
//!   and fused into one [`merge::GlobalMap`].
//! - [`scenario`]: small synthetic multi-robot scenes for unit tests and benchmarks.
//! - [`simulation`]: the scenario simulator: houses, exploring robots,
//!   their deltas, and scoring a merged map against the truth.
//! - [`shipped`]: the codecs, vocabulary and embedding table in `data/`, built in.
//! - [`vector`]: small dense-vector operations.
//! - `saved`: helpers of the saved form of a team map (runs of numbers as bytes).
//!
//! Everything takes bytes or values in and gives values out; reading files is
//! the caller's business (the shipped data is built in at compile time).

pub mod codec;
pub mod codec_eval;
pub mod graph;
pub mod merge;
pub mod retrieval;
mod saved;
pub mod scenario;
pub mod shipped;
pub mod simulation;
pub mod table;
pub mod vector;
pub mod vocabulary;
pub mod wire;

//! Integration tests of cograph-core: one binary, one module per concern.

mod alignment;
mod codec;
mod fixtures;
mod merge;
mod properties;
mod retrieval_guard;
mod wire;

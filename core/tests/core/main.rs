//! Integration tests of cograph-core: one binary, one module per concern.

mod alignment;
mod codec;
mod fixtures;
mod hostile_input;
mod merge;
mod order_independence;
mod properties;
mod retrieval_guard;
mod snapshot;
mod wire;

//! Protobuf types of cograph's wire format (package `cograph.v1`).
//!
//! The `.proto` files live beside this crate in `proto/cograph/v1/`; the code
//! is generated at build time and never edited. Enable the `grpc` feature for
//! the tonic service stubs.

/// Package `cograph.v1`.
pub mod v1 {
    #![allow(missing_docs, clippy::all)]
    include!(concat!(env!("OUT_DIR"), "/cograph.v1.rs"));
}

//! The protobuf delta, as the service takes it: decoded under the default
//! limits, checked, and checked against an empty graph. Never a panic.
#![no_main]

use std::sync::OnceLock;

use cograph_core::graph::CoGraph;
use cograph_core::shipped;
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::{DecodeLimits, decode_delta};
use libfuzzer_sys::fuzz_target;

// Parsed once: the vocabulary is the service's, not part of the input.
fn vocabulary() -> &'static LabelVocabulary {
    static V: OnceLock<LabelVocabulary> = OnceLock::new();
    V.get_or_init(shipped::vocabulary)
}

fuzz_target!(|data: &[u8]| {
    if let Ok(delta) = decode_delta(data, vocabulary(), &DecodeLimits::default())
        && delta.validate(None, None).is_ok()
    {
        let _ = CoGraph::new(delta.robot.clone()).check(&delta);
    }
});

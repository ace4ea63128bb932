//! The protobuf delta, as the service takes it: decoded under the default
//! limits, checked, and checked against an empty graph. Never a panic.
#![no_main]

use cograph_core::graph::CoGraph;
use cograph_core::shipped;
use cograph_core::wire::{DecodeLimits, decode_delta};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let vocabulary = shipped::vocabulary();
    if let Ok(delta) = decode_delta(data, &vocabulary, &DecodeLimits::default())
        && delta.validate(None, None).is_ok()
    {
        let _ = CoGraph::new(delta.robot.clone()).check(&delta);
    }
});

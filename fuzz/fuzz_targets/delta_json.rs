//! The JSON delta, through the service's own accept path
//! (`cograph_core::wire::accept_delta` with the shipped rules), then checked
//! against an empty graph as the writer does. Never a panic.
#![no_main]

use std::sync::OnceLock;

use cograph_core::graph::CoGraph;
use cograph_core::wire::{AcceptRules, DeltaBody, accept_delta};
use libfuzzer_sys::fuzz_target;

// Built once: the rules are the service's, not part of the input.
fn rules() -> &'static AcceptRules {
    static R: OnceLock<AcceptRules> = OnceLock::new();
    R.get_or_init(AcceptRules::shipped)
}

fuzz_target!(|data: &[u8]| {
    if let Ok(delta) = accept_delta(DeltaBody::Json(data), None, rules()) {
        let _ = CoGraph::new(delta.robot.clone()).check(&delta);
    }
});

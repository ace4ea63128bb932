//! The JSON delta, as the service takes it: parsed, turned into a delta,
//! checked against the feature dimension and code length, and against an
//! empty graph. Never a panic.
#![no_main]

use cograph_core::graph::CoGraph;
use cograph_core::wire::JsonDelta;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(json) = serde_json::from_slice::<JsonDelta>(data) else {
        return;
    };
    let Ok(delta) = json.into_delta(None) else {
        return;
    };
    if delta.validate(Some(384), Some(3)).is_ok() {
        let _ = CoGraph::new(delta.robot.clone()).check(&delta);
    }
});

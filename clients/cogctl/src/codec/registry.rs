//! Codecs by id or path: the shipped codecs ([`cograph_core::shipped`]) are
//! built into the binary so that `--codec ID` works anywhere; any other value
//! is read as a path to a codec file.

use std::path::Path;

use anyhow::{Context, bail};
use cograph_core::codec::FeatureCodec;
use cograph_core::shipped;

pub use cograph_core::shipped::{CODECS as SHIPPED, DEFAULT_CODEC};

/// Loads a shipped codec by id, or a codec file by path.
pub fn load(id_or_path: &str) -> anyhow::Result<FeatureCodec> {
    if let Some(codec) = shipped::codec(id_or_path) {
        return codec.with_context(|| format!("shipped codec {id_or_path}"));
    }
    let path = Path::new(id_or_path);
    if !path.exists() {
        let ids: Vec<&str> = SHIPPED.iter().map(|(id, _)| *id).collect();
        bail!(
            "unknown codec {id_or_path:?}: not a shipped codec ({}) and no such file",
            ids.join(", ")
        );
    }
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    FeatureCodec::from_bytes(&bytes)
        .with_context(|| format!("loading codec file {}", path.display()))
}

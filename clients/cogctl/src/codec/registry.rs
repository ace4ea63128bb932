//! The codecs shipped in the repository (`data/codecs/`), built into the
//! binary so that `--codec ID` works anywhere; any other value is read as a
//! path to a codec file.

use std::path::Path;

use anyhow::{Context, bail};
use cograph_core::codec::FeatureCodec;

/// The default codec: indoor classes, k = 3.
pub const DEFAULT_CODEC: &str = "minilm-indoor-k3";

/// Shipped codecs: id and file contents.
pub const SHIPPED: &[(&str, &[u8])] = &[
    (
        "minilm-indoor-k3",
        include_bytes!("../../../../data/codecs/minilm-indoor-k3.safetensors"),
    ),
    (
        "minilm-general-k3",
        include_bytes!("../../../../data/codecs/minilm-general-k3.safetensors"),
    ),
    (
        "minilm-other-k3",
        include_bytes!("../../../../data/codecs/minilm-other-k3.safetensors"),
    ),
];

/// Loads a shipped codec by id, or a codec file by path.
pub fn load(id_or_path: &str) -> anyhow::Result<FeatureCodec> {
    if let Some((_, bytes)) = SHIPPED.iter().find(|(id, _)| *id == id_or_path) {
        return FeatureCodec::from_bytes(bytes)
            .with_context(|| format!("shipped codec {id_or_path}"));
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

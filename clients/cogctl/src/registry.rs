//! Codecs by id or path: the shipped codecs and ladders
//! ([`cograph_core::shipped`]) are built into the binary so that `--codec ID`
//! works anywhere; any other value is read as a path to a codec file (a
//! learned codec, or a transform basis whose tiers make a ladder).

use std::path::Path;

use anyhow::{Context, bail};
use cograph_core::codec::{CodecLadder, FeatureCodec, Tier, TransformBasis};
use cograph_core::shipped;

pub use cograph_core::shipped::DEFAULT_LADDER;

fn read(id_or_path: &str) -> anyhow::Result<Vec<u8>> {
    let path = Path::new(id_or_path);
    if !path.exists() {
        bail!(
            "unknown codec {id_or_path:?}: not a shipped codec or ladder ({}) and no such file",
            shipped::ladder_ids().join(", ")
        );
    }
    std::fs::read(path).with_context(|| format!("reading {}", path.display()))
}

/// Loads a shipped ladder (or learned codec, as a ladder of one) by id, or a
/// file by path: a learned codec file, or a transform basis file (the
/// ladder of its tiers).
pub fn load_ladder(id_or_path: &str) -> anyhow::Result<CodecLadder> {
    if let Some(ladder) = shipped::ladder(id_or_path) {
        return ladder.with_context(|| format!("shipped ladder {id_or_path}"));
    }
    let bytes = read(id_or_path)?;
    if let Ok(codec) = FeatureCodec::from_bytes(&bytes) {
        return Ok(codec.into());
    }
    let basis = TransformBasis::from_bytes(&bytes)
        .with_context(|| format!("{id_or_path} is neither a codec file nor a transform file"))?;
    let tiers = basis
        .codecs()?
        .into_iter()
        .map(|c| Tier::Transform(Box::new(c)))
        .collect();
    Ok(CodecLadder::new(&basis.id, tiers, false)?)
}

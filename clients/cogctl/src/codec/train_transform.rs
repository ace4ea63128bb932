//! `cogctl codec train --kind transform`: fits the basis of the transform
//! tiers ([`TransformBasis`]) on an embedding table.
//!
//! The rows are the same as a learned codec's (its domain, held-out
//! descriptions left out unless asked), the vocabulary is every class name.
//! The fit is a closed-form eigen decomposition, so it needs no seed and
//! gives the same file on every run.

use std::time::Instant;

use anyhow::bail;
use cograph_core::codec::TransformBasis;
use cograph_core::table::EmbeddingTable;
use indicatif::ProgressBar;

use super::train::{TrainConfig, training_rows};

/// Fits the basis `cfg.id` with the byte budgets `tiers` and range `clip`.
pub fn fit(
    table: &EmbeddingTable,
    cfg: &TrainConfig,
    tiers: &[usize],
    clip: f32,
) -> anyhow::Result<TransformBasis> {
    if tiers.is_empty() || tiers.contains(&0) || !tiers.is_sorted() {
        bail!("--tiers must be ascending byte budgets ≥ 1, e.g. 16,32,64,128");
    }
    if !(clip.is_finite() && clip > 0.0) {
        bail!("--clip must be a positive number of standard deviations");
    }
    let started = Instant::now();
    let d = table.dim;
    let rows = training_rows(table, cfg);
    if rows.len() < 2 * d {
        bail!(
            "only {} rows to fit a {d}-dimensional basis; need at least {}",
            rows.len(),
            2 * d
        );
    }
    let mut features = Vec::with_capacity(rows.len() * d);
    for &r in &rows {
        features.extend_from_slice(table.embedding(r));
    }
    let mut labels = Vec::new();
    let mut vocabulary = Vec::new();
    for (class, r) in table.name_rows().iter().enumerate() {
        if let Some(r) = r {
            labels.push(table.classes[class].name.clone());
            vocabulary.extend_from_slice(table.embedding(*r));
        }
    }
    let bar = ProgressBar::new_spinner().with_message(format!(
        "fitting {} on {} rows (two {d}×{d} eigen decompositions)",
        cfg.id,
        rows.len()
    ));
    bar.enable_steady_tick(std::time::Duration::from_millis(120));
    let mut basis = TransformBasis::fit(
        &cfg.id,
        &features,
        rows.len(),
        labels,
        vocabulary,
        clip,
        tiers.to_vec(),
    )?;
    bar.finish_and_clear();
    basis.training = serde_json::json!({
        "kind": "transform",
        "weighting": "vocabulary",
        "domain": cfg.domain,
        "use_held_out": cfg.use_held_out,
        "rows": rows.len(),
        "clip": clip,
        "tiers": tiers,
        "seconds": started.elapsed().as_secs_f64(),
    });
    Ok(basis)
}

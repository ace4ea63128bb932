//! Reads an embedding table folder (`rows.tsv`, `vocab.json`, `embeddings.f32`).

use std::path::Path;

use anyhow::Context;
use cograph_core::table::EmbeddingTable;

/// Loads the table in `dir`.
pub fn load_table(dir: &Path) -> anyhow::Result<EmbeddingTable> {
    let read = |name: &str| {
        let p = dir.join(name);
        std::fs::read(&p).with_context(|| format!("reading {}", p.display()))
    };
    let rows = String::from_utf8(read("rows.tsv")?).context("rows.tsv is not UTF-8")?;
    let vocab = String::from_utf8(read("vocab.json")?).context("vocab.json is not UTF-8")?;
    let emb = read("embeddings.f32")?;
    EmbeddingTable::parse(&rows, &vocab, &emb)
        .with_context(|| format!("parsing the table in {}", dir.display()))
}

//! `cogctl codec eval`: the codec's retrieval table (the paper's Fig. 4a).

use std::path::Path;

use anyhow::Context;
use cograph_core::codec::CompressionPolicy;
use cograph_core::codec_eval::{CodecReport, RowSelection, SplitReport, evaluate};

use super::registry;

/// Evaluates, prints the table, and writes the JSON report when asked.
pub fn run(
    codec: &str,
    data: &Path,
    held_out: bool,
    max_rank: usize,
    json: Option<&Path>,
) -> anyhow::Result<()> {
    let codec = registry::load(codec)?;
    let table = crate::table_dir::load_table(data)?;
    let selection = if held_out {
        RowSelection::HeldOut
    } else {
        RowSelection::All
    };
    let report = evaluate(&codec, &table, CompressionPolicy { max_rank }, selection)?;
    print!("{}", render(&report));
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The report as a Markdown table.
pub fn render(r: &CodecReport) -> String {
    let mut s = format!(
        "codec {}: fallback rate {:.1}%, delivered {:.1} bytes/node\n\n",
        r.codec,
        100.0 * r.fallback_rate,
        r.delivered_bytes_per_node
    );
    s.push_str(
        "| split | n | fallback | features | top-1 | top-5 | top-10 | AUC |\n|---|---|---|---|---|---|---|---|\n",
    );
    let splits: [(&str, &SplitReport); 3] = [
        ("indoor", &r.splits.indoor),
        ("other", &r.splits.other),
        ("name_free", &r.splits.name_free),
    ];
    for (name, sp) in splits {
        for (kind, sc) in [
            ("raw", &sp.raw),
            ("decoded", &sp.decoded),
            ("delivered", &sp.delivered),
        ] {
            s.push_str(&format!(
                "| {name} | {} | {:.1}% | {kind} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                sp.n,
                100.0 * sp.fallback_rate,
                sc.top1,
                sc.top5,
                sc.top10,
                sc.auc
            ));
        }
    }
    s
}

//! `cogctl codec eval`: a ladder's retrieval table (the paper's Fig. 4a),
//! with the tier mix and the delivered bytes per split.

use std::path::Path;

use anyhow::Context;
use cograph_core::codec::CompressionPolicy;
use cograph_core::codec_eval::{CodecReport, RowSelection, SplitReport, evaluate};

use crate::registry;

/// Evaluates, prints the table, and writes the JSON report when asked.
pub fn run(
    codec: &str,
    data: &Path,
    held_out: bool,
    policy: CompressionPolicy,
    json: Option<&Path>,
) -> anyhow::Result<()> {
    let ladder = registry::load_ladder(codec)?;
    let table = crate::table_dir::load_table(data)?;
    let selection = if held_out {
        RowSelection::HeldOut
    } else {
        RowSelection::All
    };
    let report = evaluate(&ladder, &table, policy, selection)?;
    print!("{}", render(&report));
    if let Some(path) = json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn splits(r: &CodecReport) -> [(&'static str, &SplitReport); 3] {
    [
        ("indoor", &r.splits.indoor),
        ("other", &r.splits.other),
        ("name_free", &r.splits.name_free),
    ]
}

/// The report as Markdown tables: retrieval per split, then the tier mix.
pub fn render(r: &CodecReport) -> String {
    let mut s = format!(
        "codec {} (raw top-{} within decoded top-{}): raw {:.1}%, delivered {:.1} bytes/node\n\n",
        r.codec,
        r.policy.labels,
        r.policy.max_rank,
        100.0 * r.fallback_rate,
        r.delivered_bytes_per_node
    );
    s.push_str(
        "| split | n | B/node | features | top-1 | top-5 | top-10 | AUC |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (name, sp) in splits(r) {
        let first = sp.tiers.first().map_or("decoded", |t| t.id.as_str());
        for (kind, sc) in [
            ("raw", &sp.raw),
            (first, &sp.decoded),
            ("delivered", &sp.delivered),
        ] {
            s.push_str(&format!(
                "| {name} | {} | {:.1} | {kind} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                sp.n, sp.delivered_bytes_per_node, sc.top1, sc.top5, sc.top10, sc.auc
            ));
        }
    }
    s.push_str("\nTier mix (share of nodes; decoded top-5 with every node at the tier):\n\n");
    s.push_str("| split | tier | bytes | share | decoded top-5 | delivered top-5 of its nodes |\n|---|---|---|---|---|---|\n");
    for (name, sp) in splits(r) {
        for t in &sp.tiers {
            s.push_str(&format!(
                "| {name} | {} | {} | {:.1}% | {:.3} | {:.3} |\n",
                t.id,
                t.code_len,
                100.0 * t.share,
                t.decoded.top5,
                t.delivered.top5
            ));
        }
        s.push_str(&format!(
            "| {name} | raw | {} | {:.1}% | {:.3} | |\n",
            r.raw_bytes,
            100.0 * sp.fallback_rate,
            sp.raw.top5
        ));
    }
    s
}

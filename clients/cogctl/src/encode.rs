//! `cogctl encode`: a JSON delta to protobuf bytes, with the features coded
//! and validated.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use cograph_core::codec::{CodecLadder, CompressionPolicy, CompressionStats, Compressor};
use cograph_core::graph::RobotName;
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::{JsonDelta, encode_delta};

use crate::registry;

/// Options of `cogctl encode`.
#[derive(Args, Debug)]
pub struct EncodeArgs {
    /// The JSON delta (`-` for stdin).
    pub file: PathBuf,
    /// A shipped ladder or codec id, or a codec file.
    #[arg(long, default_value = registry::DEFAULT_LADDER)]
    pub codec: String,
    /// Validation rule: keep a tier's code when the raw top-L labels are
    /// within the decoded top-T; 0 codes every node at the first tier.
    #[arg(long, default_value_t = CompressionPolicy::default().max_rank)]
    pub validate_threshold: usize,
    /// Validation rule: how many of the raw feature's best labels (L) must survive.
    #[arg(long, default_value_t = CompressionPolicy::default().labels)]
    pub validate_labels: usize,
    /// Robot name, when the JSON has no `robot` field (wins over it when both are given).
    #[arg(long)]
    pub robot: Option<String>,
    /// Label vocabulary: a vocab.json of the table format; default the shipped one.
    #[arg(long)]
    pub vocabulary: Option<PathBuf>,
}

/// Loads `--vocabulary` or the shipped one.
pub fn load_vocabulary(path: Option<&std::path::Path>) -> anyhow::Result<LabelVocabulary> {
    let json = match path {
        None => cograph_core::shipped::VOCAB_JSON.to_owned(),
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
    };
    LabelVocabulary::from_vocab_json(&json)
        .context("vocabulary: expected vocab.json with classes[].name")
}

/// Reads a JSON delta from `file` (`-` for stdin).
pub fn read_json(file: &std::path::Path) -> anyhow::Result<JsonDelta> {
    let text = if file.as_os_str() == "-" {
        std::io::read_to_string(std::io::stdin()).context("reading stdin")?
    } else {
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?
    };
    serde_json::from_str(&text)
        .with_context(|| format!("parsing the JSON delta {}", file.display()))
}

/// Codes and validates a JSON delta and encodes it to protobuf bytes,
/// reporting the node counts on stderr.
pub fn encode_json(
    json: JsonDelta,
    robot: Option<&str>,
    codec: &str,
    policy: CompressionPolicy,
    vocabulary: Option<&std::path::Path>,
) -> anyhow::Result<Vec<u8>> {
    let robot = robot.map(RobotName::new).transpose()?;
    let mut delta = json.into_delta(robot)?;
    let ladder = registry::load_ladder(codec)?;
    delta.validate(Some(ladder.dim()), None)?;
    let stats = Compressor::new(&ladder, policy).compress(&mut delta)?;
    let vocabulary = load_vocabulary(vocabulary)?;
    let bytes = encode_delta(&delta, &vocabulary)?;
    eprintln!(
        "{} nodes: {}; {} bytes",
        delta.nodes.len(),
        tier_mix(&ladder, &stats),
        bytes.len()
    );
    Ok(bytes)
}

/// `3 at minilm-indoor-k3 (3 B), 1 at minilm-wpca-16 (16 B), 1 raw`: what a
/// compression sent at each tier.
pub fn tier_mix(ladder: &CodecLadder, stats: &CompressionStats) -> String {
    let mut parts: Vec<String> = ladder
        .tiers()
        .iter()
        .zip(&stats.tiers)
        .enumerate()
        .filter(|(_, (_, n))| **n > 0)
        .map(|(i, (t, n))| format!("{n} at {} ({} B)", t.tag().id, ladder.code_len(i)))
        .collect();
    parts.push(format!("{} raw", stats.raw));
    parts.join(", ")
}

/// Runs `cogctl encode`.
pub fn run(args: EncodeArgs) -> anyhow::Result<()> {
    let json = read_json(&args.file)?;
    let bytes = encode_json(
        json,
        args.robot.as_deref(),
        &args.codec,
        CompressionPolicy {
            max_rank: args.validate_threshold,
            labels: args.validate_labels,
        },
        args.vocabulary.as_deref(),
    )?;
    std::io::stdout()
        .write_all(&bytes)
        .context("writing stdout")?;
    Ok(())
}

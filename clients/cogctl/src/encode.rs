//! `cogctl encode`: a JSON delta to protobuf bytes, with the features coded
//! and validated.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use cograph_core::codec::{CompressionPolicy, Compressor};
use cograph_core::graph::RobotName;
use cograph_core::vocabulary::LabelVocabulary;
use cograph_core::wire::{JsonDelta, encode_delta};

use crate::codec::registry;

/// Options of `cogctl encode`.
#[derive(Args, Debug)]
pub struct EncodeArgs {
    /// The JSON delta (`-` for stdin).
    pub file: PathBuf,
    /// A shipped codec id or a codec file.
    #[arg(long, default_value = registry::DEFAULT_CODEC)]
    pub codec: String,
    /// Validation rule: keep a code when the raw top-1 label is within the
    /// decoded top-T; 0 codes every node.
    #[arg(long, default_value_t = CompressionPolicy::default().max_rank)]
    pub validate_threshold: usize,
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
    validate_threshold: usize,
    vocabulary: Option<&std::path::Path>,
) -> anyhow::Result<Vec<u8>> {
    let robot = robot.map(RobotName::new).transpose()?;
    let mut delta = json.into_delta(robot)?;
    let codec = registry::load(codec)?;
    delta.validate(Some(codec.dim()), None)?;
    let stats = Compressor::new(
        &codec,
        CompressionPolicy {
            max_rank: validate_threshold,
        },
    )
    .compress(&mut delta)?;
    let vocabulary = load_vocabulary(vocabulary)?;
    let bytes = encode_delta(&delta, &vocabulary)?;
    eprintln!(
        "{} nodes: {} coded, {} raw; {} bytes",
        delta.nodes.len(),
        stats.coded,
        stats.raw,
        bytes.len()
    );
    Ok(bytes)
}

/// Runs `cogctl encode`.
pub fn run(args: EncodeArgs) -> anyhow::Result<()> {
    let json = read_json(&args.file)?;
    let bytes = encode_json(
        json,
        args.robot.as_deref(),
        &args.codec,
        args.validate_threshold,
        args.vocabulary.as_deref(),
    )?;
    std::io::stdout()
        .write_all(&bytes)
        .context("writing stdout")?;
    Ok(())
}

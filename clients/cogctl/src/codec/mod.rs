//! `cogctl codec …`: train, evaluate and inspect feature codecs.

pub mod eval;
pub mod registry;
pub mod train;

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use cograph_core::codec::{CompressionPolicy, FeatureCodec};

/// Codec subcommands.
#[derive(Subcommand, Debug)]
pub enum CodecCommand {
    /// Train a codec from an embedding table and write its safetensors file.
    Train {
        /// Embedding table folder (rows.tsv, vocab.json, embeddings.f32).
        #[arg(long, default_value = "data/embeddings")]
        data: PathBuf,
        /// Output file; default data/codecs/ID.safetensors.
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        config: train::TrainConfig,
    },
    /// Score a codec on an embedding table: top-1/5/10 and AUC for raw,
    /// decoded and delivered features, per split.
    Eval {
        /// A shipped codec id (see `cogctl codec list`) or a path to a codec file.
        #[arg(long, default_value = registry::DEFAULT_CODEC)]
        codec: String,
        /// Embedding table folder.
        #[arg(long, default_value = "data/embeddings")]
        data: PathBuf,
        /// Only rows the shipped codecs were not trained on (the held-out descriptions).
        #[arg(long)]
        held_out: bool,
        /// Validation rule: raw top-1 label within decoded top-T; 0 turns it off.
        #[arg(long, default_value_t = CompressionPolicy::default().max_rank)]
        validate_threshold: usize,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// List the codecs built into cogctl.
    List,
    /// Show a codec's id, dimensions, fingerprint and training record.
    Info {
        /// A shipped codec id or a path to a codec file.
        #[arg(default_value = registry::DEFAULT_CODEC)]
        codec: String,
    },
}

/// Runs a codec subcommand.
pub fn run(cmd: CodecCommand) -> anyhow::Result<()> {
    match cmd {
        CodecCommand::Train { data, out, config } => {
            let table = crate::table_dir::load_table(&data)?;
            let weights = train::train(&table, &config)?;
            let out = out
                .unwrap_or_else(|| PathBuf::from(format!("data/codecs/{}.safetensors", config.id)));
            if let Some(dir) = out.parent() {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let bytes = weights.to_bytes()?;
            let codec = FeatureCodec::from_bytes(&bytes)?;
            std::fs::write(&out, &bytes).with_context(|| format!("writing {}", out.display()))?;
            eprintln!(
                "wrote {} ({} bytes, fingerprint {:08x})",
                out.display(),
                bytes.len(),
                codec.fingerprint()
            );
            Ok(())
        }
        CodecCommand::Eval {
            codec,
            data,
            held_out,
            validate_threshold,
            json,
        } => eval::run(&codec, &data, held_out, validate_threshold, json.as_deref()),
        CodecCommand::List => {
            for (id, _) in registry::SHIPPED {
                let c = registry::load(id)?;
                println!(
                    "{id}\tD={} k={} fingerprint={:08x}",
                    c.dim(),
                    c.code_len(),
                    c.fingerprint()
                );
            }
            Ok(())
        }
        CodecCommand::Info { codec } => {
            let c = registry::load(&codec)?;
            let info = serde_json::json!({
                "id": c.id(),
                "dim": c.dim(),
                "code_len": c.code_len(),
                "fingerprint": format!("{:08x}", c.fingerprint()),
                "vocabulary_labels": c.vocabulary_labels().len(),
                "training": c.training(),
            });
            println!("{}", serde_json::to_string_pretty(&info)?);
            Ok(())
        }
    }
}

//! `cogctl codec …`: train, evaluate and inspect feature codecs.

pub mod eval;
pub mod train;
pub mod train_transform;

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use cograph_core::codec::{CompressionPolicy, FeatureCodec, Tier, TransformBasis};

use crate::registry;

/// Codec subcommands.
#[derive(Subcommand, Debug)]
pub enum CodecCommand {
    /// Train a codec (a learned k-number code, or the basis of the transform
    /// tiers) from an embedding table and write its safetensors file.
    Train {
        /// Embedding table folder (rows.tsv, vocab.json, embeddings.f32).
        #[arg(long, default_value = "data/embeddings")]
        data: PathBuf,
        /// Output file; default data/codecs/ID.safetensors.
        #[arg(long)]
        out: Option<PathBuf>,
        /// What to train: a learned code (candle), or a transform basis whose
        /// tiers spend the byte budgets of --tiers (closed form, seconds).
        #[arg(long, value_enum, default_value_t = train::TrainKind::Learned)]
        kind: train::TrainKind,
        /// Byte budgets of the transform tiers, ascending (--kind transform).
        #[arg(long, value_delimiter = ',', default_value = "16,32,64,128")]
        tiers: Vec<usize>,
        /// Quantization range of a transform coordinate, in standard
        /// deviations (--kind transform).
        #[arg(long, default_value_t = 2.0)]
        clip: f32,
        #[command(flatten)]
        config: train::TrainConfig,
    },
    /// Score a ladder (or one codec) on an embedding table: top-1/5/10 and
    /// AUC for raw, decoded and delivered features, and the tier mix, per split.
    Eval {
        /// A shipped ladder or codec id (see `cogctl codec list`) or a path to a codec file.
        #[arg(long, default_value = registry::DEFAULT_LADDER)]
        codec: String,
        /// Embedding table folder.
        #[arg(long, default_value = "data/embeddings")]
        data: PathBuf,
        /// Only rows the shipped codecs were not trained on (the held-out descriptions).
        #[arg(long)]
        held_out: bool,
        /// Validation rule: the raw top-L labels within decoded top-T; 0 turns it off.
        #[arg(long, default_value_t = CompressionPolicy::default().max_rank)]
        validate_threshold: usize,
        /// Validation rule: how many of the raw feature's best labels (L) must survive.
        #[arg(long, default_value_t = CompressionPolicy::default().labels)]
        validate_labels: usize,
        /// Also write the report as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// List the ladders and codecs built into cogctl, with their tiers.
    List,
    /// Show a ladder's (or codec's) id, fingerprint, and each tier's size,
    /// fingerprint and training record.
    Info {
        /// A shipped ladder or codec id, or a path to a codec file.
        #[arg(default_value = registry::DEFAULT_LADDER)]
        codec: String,
    },
}

/// Runs a codec subcommand.
pub fn run(cmd: CodecCommand) -> anyhow::Result<()> {
    match cmd {
        CodecCommand::Train {
            data,
            out,
            kind,
            tiers,
            clip,
            config,
        } => {
            let table = crate::table_dir::load_table(&data)?;
            let out = out
                .unwrap_or_else(|| PathBuf::from(format!("data/codecs/{}.safetensors", config.id)));
            if let Some(dir) = out.parent() {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let (bytes, fingerprints) = match kind {
                train::TrainKind::Learned => {
                    let bytes = train::train(&table, &config)?.to_bytes()?;
                    let codec = FeatureCodec::from_bytes(&bytes)?;
                    (bytes, vec![(codec.id().to_owned(), codec.fingerprint())])
                }
                train::TrainKind::Transform => {
                    let basis = train_transform::fit(&table, &config, &tiers, clip)?;
                    let bytes = basis.to_bytes()?;
                    let tiers = TransformBasis::from_bytes(&bytes)?.codecs()?;
                    let f = tiers
                        .iter()
                        .map(|t| (t.tag().id.clone(), t.tag().fingerprint));
                    (bytes, f.collect())
                }
            };
            std::fs::write(&out, &bytes).with_context(|| format!("writing {}", out.display()))?;
            eprintln!("wrote {} ({} bytes)", out.display(), bytes.len());
            for (id, f) in fingerprints {
                eprintln!("  {id}: fingerprint {f:08x}");
            }
            Ok(())
        }
        CodecCommand::Eval {
            codec,
            data,
            held_out,
            validate_threshold,
            validate_labels,
            json,
        } => {
            let policy = CompressionPolicy {
                max_rank: validate_threshold,
                labels: validate_labels,
            };
            eval::run(&codec, &data, held_out, policy, json.as_deref())
        }
        CodecCommand::List => {
            for id in cograph_core::shipped::ladder_ids() {
                let l = registry::load_ladder(id)?;
                let tiers: Vec<String> = l
                    .tiers()
                    .iter()
                    .enumerate()
                    .map(|(i, t)| format!("{} ({} B)", t.tag().id, l.code_len(i)))
                    .collect();
                println!(
                    "{id}\tD={} fingerprint={:08x} tiers: {}",
                    l.dim(),
                    l.fingerprint(),
                    tiers.join(", ")
                );
            }
            Ok(())
        }
        CodecCommand::Info { codec } => {
            let l = registry::load_ladder(&codec)?;
            let tiers: Vec<serde_json::Value> = l
                .tiers()
                .iter()
                .enumerate()
                .map(|(i, t)| tier_info(t, l.code_len(i)))
                .collect();
            let info = serde_json::json!({
                "id": l.id(),
                "dim": l.dim(),
                "fingerprint": format!("{:08x}", l.fingerprint()),
                "code_len": l.code_len(0),
                "anchored": l.anchored(),
                "tiers": tiers,
            });
            println!("{}", serde_json::to_string_pretty(&info)?);
            Ok(())
        }
    }
}

/// One tier as `cogctl codec info` shows it: `code_len` on the wire (its
/// anchor included), `own_len` its own code.
fn tier_info(t: &Tier, code_len: usize) -> serde_json::Value {
    let mut v = serde_json::json!({
        "id": t.tag().id,
        "kind": t.kind(),
        "code_len": code_len,
        "own_len": t.code_len(),
        "fingerprint": format!("{:08x}", t.tag().fingerprint),
        "vocabulary_labels": t.vocabulary_labels().len(),
    });
    match t {
        Tier::Learned(c) => v["training"] = c.training().clone(),
        Tier::Transform(c) => {
            v["coordinates"] = c.coordinates().into();
            v["bits"] = c.bits().iter().sum::<u32>().into();
        }
    }
    v
}

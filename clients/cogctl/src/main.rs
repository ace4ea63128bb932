//! `cogctl`: the command-line tool of cograph.
//!
//! - `cogctl codec train|eval|list|info`: feature codecs ([`codec`]).
//! - `cogctl encode FILE.json`: a JSON delta to the protobuf wire format ([`encode`]).

mod codec;
mod encode;
mod table_dir;

use clap::{Parser, Subcommand};

/// cograph's command-line tool: feature codecs and the delta wire format.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train, evaluate and inspect feature codecs.
    #[command(subcommand)]
    Codec(codec::CodecCommand),
    /// Encode a JSON delta (features as floats) into the protobuf wire format on stdout.
    Encode(encode::EncodeArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Codec(c) => codec::run(c),
        Command::Encode(a) => encode::run(a),
    }
}

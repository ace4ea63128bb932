//! `cogctl`: the command-line tool of cograph.
//!
//! - `cogctl codec train|eval|list|info`: feature codecs ([`codec`]).
//! - `cogctl encode FILE.json`: a JSON delta to the protobuf wire format ([`encode`]).
//! - `cogctl push|robots|map|export|query|alignments`: the map service ([`service`]).
//! - `cogctl sim [eval]`: simulated houses and teams, and their evaluation ([`sim`]).
//! - `cogctl frames render|build [eval]|agent`: the robot side ([`robot`]).
//! - `cogctl token create|list|revoke`: access tokens ([`token`]).
//! - `cogctl backup|restore`: a copy of a running service's database, and a
//!   copy checked and put in place ([`backup`]).
//! - `cogctl crash-test|load`: drills against the real service ([`stress`]).

mod backup;
mod bench;
mod codec;
mod encode;
mod local_server;
mod robot;
mod service;
mod sim;
mod stress;
mod table_dir;
mod token;

use clap::{Parser, Subcommand};

/// cograph's command-line tool: feature codecs, the delta wire format, and the map service.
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
    /// Send JSON delta files to the service (as JSON, or coded protobuf with --compress).
    Push(service::PushArgs),
    /// List the robots the service knows, with versions and alignments.
    Robots(service::ListArgs),
    /// Print the global map.
    Map(service::ListArgs),
    /// Write the global map to a file: Spark-DSG JSON (for Hydra's tools
    /// and `spark_dsg`) or cograph's JSON.
    Export(service::ExportArgs),
    /// Rank the global map's nodes against a class name or an embedding.
    Query(service::QueryArgs),
    /// The text model for text queries (`model fetch`).
    #[command(subcommand)]
    Model(service::ModelCommand),
    /// Show every alignment decision about a robot (anchor, recognized,
    /// joined through a pending group, re-estimated).
    Alignments(service::AlignmentsArgs),
    /// Render simulated robot runs in the input format (`frames render`).
    #[command(subcommand)]
    Frames(robot::FramesCommand),
    /// Build a COGraph from a frame folder into delta files, or `build eval`:
    /// render runs, build them and score them against the truth.
    Build(robot::BuildCommand),
    /// Process a frame folder in order and stream its deltas to the service,
    /// retrying with back-off when it is unreachable.
    Agent(robot::AgentArgs),
    /// Simulate a house and a robot team (delta files and ground truth), or
    /// `sim eval`: score simulated scenes against a real server.
    Sim(sim::SimCommand),
    /// Sustained load on a service on this machine: N robots at R Hz plus Q
    /// queries per second for T seconds; errors, throughput and latency.
    Load(stress::load::LoadArgs),
    /// Benchmarks against a running server (`bench query`), for the
    /// README's tables; `scripts/bench-anchors` runs them beside faiss.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Access tokens: create, list, revoke.
    #[command(subcommand)]
    Token(token::TokenCommand),
    /// Copy a running service's database (admin token) into a file, while
    /// robots go on uploading.
    Backup(backup::BackupArgs),
    /// Check a backup and restore it as a database that is not there (the
    /// service stopped; `cograph-server --restore` does the same, then serves).
    Restore(backup::RestoreArgs),
    /// Kill the server binary with SIGKILL at random moments while robots
    /// stream, restart it, and check that no acknowledged delta was lost.
    CrashTest(stress::crash::CrashArgs),
}

fn main() -> std::process::ExitCode {
    // An error is one line with its causes, whatever RUST_BACKTRACE says:
    // a CLI's user wants the reason, not the stack.
    match run(Cli::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Codec(c) => codec::run(c),
        Command::Encode(a) => encode::run(a),
        Command::Push(a) => service::push(a),
        Command::Robots(a) => service::robots(a),
        Command::Map(a) => service::map(a),
        Command::Export(a) => service::export(a),
        Command::Query(a) => service::query(a),
        Command::Alignments(a) => service::alignments(a),
        Command::Model(c) => service::model(c),
        Command::Sim(c) => sim::run(c),
        Command::Frames(c) => robot::frames(c),
        Command::Build(c) => robot::build(c),
        Command::Agent(a) => robot::agent::run(a),
        Command::CrashTest(a) => stress::crash::run(a),
        Command::Token(c) => token::run(c),
        Command::Backup(a) => backup::backup(a),
        Command::Restore(a) => backup::restore(a),
        Command::Load(a) => stress::load::run(a),
        Command::Bench(c) => bench::run(c),
    }
}

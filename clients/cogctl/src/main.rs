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
//! - `cogctl crash-test|failover-test|load`: drills against the real service ([`stress`]).
//! - `cogctl view`: the team map served live to Foxglove, and `export
//!   --format mcap` its history for Foxglove and RViz ([`foxglove`]).
//!
//! Without the default `full` feature only the robot's commands build
//! (`encode`, `frames`, `build`, `agent`): a robot-side binary without the
//! server, sqlx, axum, tonic or candle.

// The robot's commands: every build.
mod encode;
mod registry;
mod robot;
mod server_arg;

// Everything else: the default `full` feature.
#[cfg(feature = "full")]
mod backup;
#[cfg(feature = "full")]
mod bench;
#[cfg(feature = "full")]
mod codec;
#[cfg(feature = "full")]
mod foxglove;
#[cfg(feature = "full")]
mod local_server;
#[cfg(feature = "full")]
mod maps;
#[cfg(feature = "full")]
mod service;
#[cfg(feature = "full")]
mod sim;
#[cfg(feature = "full")]
mod stress;
#[cfg(feature = "full")]
mod table_dir;
#[cfg(feature = "full")]
mod token;

use clap::{Parser, Subcommand};

/// cograph's command-line tool: feature codecs, the delta wire format, and the map service.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
#[cfg_attr(
    not(feature = "full"),
    command(about = "cograph's robot side: build a COGraph from recorded frames, \
                     code its deltas and stream them to the service")
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    #[cfg(feature = "full")]
    /// Train, evaluate and inspect feature codecs.
    #[command(subcommand)]
    Codec(codec::CodecCommand),
    /// Encode a JSON delta (features as floats) into the protobuf wire format on stdout.
    Encode(encode::EncodeArgs),
    #[cfg(feature = "full")]
    /// Send JSON delta files to the service (as JSON, or coded protobuf with --compress).
    Push(service::PushArgs),
    #[cfg(feature = "full")]
    /// List the robots the service knows, with versions and alignments.
    Robots(service::ListArgs),
    #[cfg(feature = "full")]
    /// Print the global map.
    Map(service::ListArgs),
    #[cfg(feature = "full")]
    /// Write the global map to a file: Spark-DSG JSON (for Hydra's tools
    /// and `spark_dsg`) or cograph's JSON.
    Export(service::ExportArgs),
    #[cfg(feature = "full")]
    /// Rank the global map's nodes against a class name or an embedding.
    Query(service::QueryArgs),
    #[cfg(feature = "full")]
    /// The text model for text queries (`model fetch`).
    #[command(subcommand)]
    Model(service::ModelCommand),
    #[cfg(feature = "full")]
    /// Show every alignment decision about a robot (anchor, recognized,
    /// joined through a pending group, re-estimated).
    Alignments(service::AlignmentsArgs),
    #[cfg(feature = "full")]
    /// Serve the team map live to Foxglove (its WebSocket protocol, on a
    /// loopback port): boxes, labels, edges, the robots' frames, query hits.
    View(foxglove::live::ViewArgs),
    /// Render simulated robot runs in the input format (`frames render`).
    #[command(subcommand)]
    Frames(robot::FramesCommand),
    /// Build a COGraph from a frame folder (or a ROS 2 bag) into delta files, or `build eval`:
    /// render runs, build them and score them against the truth.
    Build(robot::BuildCommand),
    /// Process a frame folder (or a ROS 2 bag) in order and stream its deltas to the service,
    /// retrying with back-off when it is unreachable.
    Agent(robot::AgentArgs),
    #[cfg(feature = "full")]
    /// Simulate a house and a robot team (delta files and ground truth), or
    /// `sim eval`: score simulated scenes against a real server.
    Sim(sim::SimCommand),
    #[cfg(feature = "full")]
    /// Sustained load on a service on this machine: N robots at R Hz plus Q
    /// queries per second for T seconds; errors, throughput and latency.
    Load(stress::load::LoadArgs),
    #[cfg(feature = "full")]
    /// Benchmarks (`bench query` against a running server, `bench merge`
    /// in this process), for the README's tables; `scripts/bench-anchors`
    /// runs them beside faiss.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    #[cfg(feature = "full")]
    /// The deployment's maps: list, create (`--map` picks one elsewhere).
    #[command(subcommand)]
    Maps(maps::MapsCommand),
    #[cfg(feature = "full")]
    /// Access tokens: create, list, revoke.
    #[command(subcommand)]
    Token(token::TokenCommand),
    #[cfg(feature = "full")]
    /// Copy a running service's database (admin token) into a file, while
    /// robots go on uploading.
    Backup(backup::BackupArgs),
    #[cfg(feature = "full")]
    /// Check a backup and restore it as a database that is not there (the
    /// service stopped; `cograph-server --restore` does the same, then serves).
    Restore(backup::RestoreArgs),
    #[cfg(feature = "full")]
    /// Kill the server binary with SIGKILL at random moments while robots
    /// stream, restart it, and check that no acknowledged delta was lost.
    CrashTest(stress::crash::CrashArgs),
    #[cfg(feature = "full")]
    /// Two server instances on one PostgreSQL database: kill the writer with
    /// SIGKILL again and again while robots stream, and check that the other
    /// takes over, no acknowledged delta is lost and none is stored twice.
    FailoverTest(stress::failover::FailoverArgs),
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
        #[cfg(feature = "full")]
        Command::Codec(c) => codec::run(c),
        Command::Encode(a) => encode::run(a),
        #[cfg(feature = "full")]
        Command::Push(a) => service::push(a),
        #[cfg(feature = "full")]
        Command::Robots(a) => service::robots(a),
        #[cfg(feature = "full")]
        Command::Map(a) => service::map(a),
        #[cfg(feature = "full")]
        Command::Export(a) => service::export(a),
        #[cfg(feature = "full")]
        Command::Query(a) => service::query(a),
        #[cfg(feature = "full")]
        Command::Alignments(a) => service::alignments(a),
        #[cfg(feature = "full")]
        Command::View(a) => foxglove::live::run(a),
        #[cfg(feature = "full")]
        Command::Model(c) => service::model(c),
        #[cfg(feature = "full")]
        Command::Sim(c) => sim::run(c),
        Command::Frames(c) => robot::frames(c),
        Command::Build(c) => robot::build(c),
        Command::Agent(a) => robot::agent::run(a),
        #[cfg(feature = "full")]
        Command::CrashTest(a) => stress::crash::run(a),
        #[cfg(feature = "full")]
        Command::FailoverTest(a) => stress::failover::run(a),
        #[cfg(feature = "full")]
        Command::Maps(c) => maps::run(c),
        #[cfg(feature = "full")]
        Command::Token(c) => token::run(c),
        #[cfg(feature = "full")]
        Command::Backup(a) => backup::backup(a),
        #[cfg(feature = "full")]
        Command::Restore(a) => backup::restore(a),
        #[cfg(feature = "full")]
        Command::Load(a) => stress::load::run(a),
        #[cfg(feature = "full")]
        Command::Bench(c) => bench::run(c),
    }
}

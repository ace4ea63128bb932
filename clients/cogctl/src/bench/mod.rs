//! `cogctl bench`: the measurements behind the README's performance tables,
//! against a running server. `scripts/bench-anchors` runs them beside the
//! anchors (faiss, plain SQLite) and prints the ratios.
//!
//! - [`query`]: `bench query`: fill a map with N nodes of clustered,
//!   realistic features (`cograph_core::simulation::clustered`: the shipped
//!   table's rows plus noise, the same for cograph and the anchors),
//!   then time top-k queries over REST and keep their answers.

pub mod query;

use clap::Subcommand;

/// `cogctl bench` subcommands.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Fill a server's map with N clustered nodes (one robot, 1 m apart, so
    /// none fuse), time top-k queries over REST, and write the vectors, the
    /// queries and the answers for the anchors to compare with.
    Query(query::QueryBenchArgs),
}

/// Runs a `cogctl bench` subcommand.
pub fn run(c: BenchCommand) -> anyhow::Result<()> {
    match c {
        BenchCommand::Query(a) => query::run(a),
    }
}

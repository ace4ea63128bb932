//! `cogctl bench`: the measurements behind the README's performance tables,
//! against a running server. `scripts/bench-anchors` runs them beside the
//! anchors (faiss, plain SQLite) and prints the ratios.
//!
//! - [`query`]: `bench query`: fill a map with N nodes of clustered,
//!   realistic features (`cograph_core::simulation::clustered`: the shipped
//!   table's rows plus noise, the same for cograph and the anchors),
//!   then time top-k queries over REST and keep their answers.
//! - [`merge`]: `bench merge`: the writer's merge alone, in this process,
//!   on the deltas `cogctl load` sends.

pub mod merge;
pub mod query;

use clap::Subcommand;

/// `cogctl bench` subcommands.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Fill a server's map with N clustered nodes (one robot, 1 m apart, so
    /// none fuse), time top-k queries over REST, and write the vectors, the
    /// queries and the answers for the anchors to compare with.
    Query(query::QueryBenchArgs),
    /// Take the deltas `cogctl load` sends through the accept path and the
    /// decoding, and merge them into a team map in this process (no store,
    /// no HTTP): milliseconds per delta of each, the writer's share of a
    /// delta's cost.
    Merge(merge::MergeBenchArgs),
}

/// Runs a `cogctl bench` subcommand.
pub fn run(c: BenchCommand) -> anyhow::Result<()> {
    match c {
        BenchCommand::Query(a) => query::run(a),
        BenchCommand::Merge(a) => merge::run(a),
    }
}

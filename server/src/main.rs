//! `battery-sim`: the SPMeT plant, offline and (later) as a gRPC server.

mod cli;

use clap::{Parser, Subcommand};

/// SPMeT lithium-ion cell simulator for fast-charging research.
///
/// Currents are in amperes and positive when charging, everywhere on this command line.
#[derive(Debug, Parser)]
#[command(name = "battery-sim", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Charge one cell offline with a protocol and write its trajectory (no network).
    Simulate(cli::simulate::SimulateArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => cli::simulate::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

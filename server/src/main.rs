//! `battery-sim`: the SPMeT plant, offline and as a gRPC server.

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
    /// Cycle cells through charge, rest, discharge and rest, ageing as they go (no network).
    Cycle(cli::cycle::CycleArgs),
    /// Serve the battery.v1 gRPC plant: packs of cells stepped for many clients.
    Serve(cli::serve::ServeArgs),
    /// Parameter sets as files: export any set (the built-in nmc-pouch included) as BPX.
    #[command(subcommand)]
    Params(cli::params::ParamsCommand),
    /// Load-test a running server: cell-steps per second and step latency.
    Bench(cli::bench::BenchArgs),
    /// The echo peer of `bench`'s raw ping-pong (started by `bench` itself).
    #[command(hide = true)]
    RawEcho(cli::pingpong::RawEchoArgs),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Simulate(args) => cli::simulate::run(args),
        Command::Cycle(args) => cli::cycle::run(args),
        Command::Serve(args) => cli::serve::run(args),
        Command::Bench(args) => cli::bench::run(args),
        Command::Params(command) => cli::params::run(command),
        Command::RawEcho(args) => cli::pingpong::raw_echo(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

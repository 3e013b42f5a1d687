//! `battery-sim params`: parameter sets as files, e.g. any set exported as BPX.

use anyhow::{Context, Result};
use battery_model::bpx::BpxFile;
use battery_model::ParameterSet;
use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

/// What `battery-sim params` does.
#[derive(Debug, Subcommand)]
pub enum ParamsCommand {
    /// Write a parameter set (a file, or the built-in nmc-pouch) in another format; prints
    /// what the format cannot say for this set on stderr.
    Export(ExportArgs),
}

/// The formats a set can be exported to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// BPX 1.1 (Battery Parameter eXchange, JSON), as PyBaMM's `create_from_bpx` reads it.
    Bpx,
}

/// Flags of `battery-sim params export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The format to write.
    #[arg(long, value_enum, default_value = "bpx")]
    pub format: Format,
    /// The set to export: a TOML file or a BPX file (`.json`) [default: the built-in
    /// nmc-pouch]. A BPX file is written back with its own expressions where the set still
    /// holds what they gave.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `battery-sim params`.
pub fn run(command: ParamsCommand) -> Result<()> {
    match command {
        ParamsCommand::Export(a) => export(&a),
    }
}

fn export(a: &ExportArgs) -> Result<()> {
    let Format::Bpx = a.format;
    let is_bpx = a
        .params
        .as_ref()
        .and_then(|p| p.extension())
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    let (text, warnings) = match &a.params {
        Some(path) if is_bpx => {
            let file = BpxFile::from_file(path)?;
            file.to_bpx_json(file.set())?
        }
        Some(path) => ParameterSet::from_file(path)?.to_bpx_json()?,
        None => ParameterSet::nmc_pouch().to_bpx_json()?,
    };
    for w in &warnings {
        eprintln!("note: {w}");
    }
    std::fs::write(&a.out, text).with_context(|| format!("cannot write {}", a.out.display()))?;
    eprintln!("wrote {} (BPX 1.1)", a.out.display());
    Ok(())
}

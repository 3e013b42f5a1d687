//! Command-line front ends; each subcommand parses its flags and hands over to the library.

pub mod bench;
pub mod bench_in_process;
pub mod cycle;
pub mod params;
pub mod pingpong;
pub mod serve;
pub mod simulate;

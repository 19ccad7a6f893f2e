//! `mpcvs`: the command line of the mpcvs toolkit.

mod commands;
mod config;
mod error;
mod font;
mod plot;
mod report;
mod resolve;
mod runner;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = commands::Cli::parse();
    match commands::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mpcvs: error: {e}");
            ExitCode::FAILURE
        }
    }
}

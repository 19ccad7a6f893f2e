//! `mpcvs report`: the table and figures of whatever a results directory
//! holds, so that runs of several commands (and of the Python package's
//! `mpcvs.benchmark`) appear in one table.

use std::path::PathBuf;

use clap::Args;

use crate::error::CliError;
use crate::report::write_reports;

#[derive(Args)]
pub struct ReportArgs {
    /// The results directory: reads DIR/runs/<approach>/<scene>/, writes
    /// DIR/table.md, table.csv and the figures.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: &ReportArgs) -> Result<(), CliError> {
    let r = write_reports(&args.out)?;
    println!(
        "{} episodes of {} ({}) on {} scenes; wrote {}",
        r.episodes,
        r.approaches.len(),
        r.approaches.join(", "),
        r.scenes.len(),
        args.out.join("table.md").display()
    );
    if !r.missing.is_empty() {
        println!(
            "{} episode(s) of {} have not finished: {}",
            r.missing.len(),
            args.out.join("config.toml").display(),
            r.missing
                .iter()
                .map(|(a, s)| format!("{a} on {s}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

//! `mpcvs report`: the table and figures of whatever a results directory
//! holds, so that runs of several commands (and of the Python package's
//! `mpcvs.benchmark`) appear in one table.

use std::path::PathBuf;

use clap::Args;

use crate::commands::noise_sweep;
use crate::error::CliError;
use crate::report::write_reports;

#[derive(Args)]
pub struct ReportArgs {
    /// The results directory: reads DIR/runs/<approach>/<scene>/, writes
    /// DIR/table.md, table.csv and the figures. For a robustness study
    /// (`noise-sweep --out DIR`), reads its cells and writes noise.md,
    /// noise.csv and noise.png/svg.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: &ReportArgs) -> Result<(), CliError> {
    if noise_sweep::is_study(&args.out) {
        let r = noise_sweep::write_report(&args.out)?;
        println!(
            "{} episodes of a robustness study; wrote {}",
            r.episodes,
            args.out.join("noise.md").display()
        );
        if !r.missing.is_empty() {
            // A study has thousands of episodes: name the first few.
            const SHOWN: usize = 10;
            let more = r.missing.len().saturating_sub(SHOWN);
            println!(
                "{} episode(s) of the cells' configurations have not finished: {}{}",
                r.missing.len(),
                r.missing[..r.missing.len().min(SHOWN)].join(", "),
                if more > 0 {
                    format!(" and {more} more")
                } else {
                    String::new()
                }
            );
        }
        return Ok(());
    }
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

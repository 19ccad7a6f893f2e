//! `mpcvs reproduce`: every agent on every benchmark episode, resumable, in
//! parallel, then the paper's table and figures.

use std::path::PathBuf;

use clap::Args;

use crate::commands::shared::{ConfigOverrides, ShardSelection, resolve_config, run_selected};
use crate::error::CliError;
use crate::report;
use crate::shard::ShardArgs;

/// The arguments of `mpcvs reproduce`.
#[derive(Args)]
pub struct ReproduceArgs {
    /// Output directory: config.toml, runs/, table.md/csv, figures.
    #[arg(long)]
    pub out: PathBuf,
    /// The configuration file, the `--quick` profile and the flags that
    /// override them.
    #[command(flatten)]
    pub overrides: ConfigOverrides,
    /// Episodes run in parallel.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Stop after this many episodes have run (for testing resumption).
    #[arg(long, hide = true)]
    pub stop_after: Option<usize>,
    /// Hide progress bars.
    #[arg(long)]
    pub no_progress: bool,
    /// `--shard I/N`.
    #[command(flatten)]
    pub shard: ShardArgs,
    /// `--videos`: episode.gif for every episode that runs.
    #[command(flatten)]
    pub video: crate::video::VideoArgs,
}

/// Run every episode of the configuration not yet finished under `out`,
/// then write the tables and figures (unless `stop_after` is given or this
/// is one shard of several: `mpcvs report` merges shards).
pub fn run(args: &ReproduceArgs) -> Result<(), CliError> {
    let c = resolve_config(&args.overrides)?;
    let shard = args.shard.resolve()?;
    let t0 = std::time::Instant::now();
    let selection = shard.map(|shard| ShardSelection {
        shard,
        first_index: 0,
    });
    let video = args.video.every_steps();
    let ran = run_selected(
        &c,
        &args.out,
        args.jobs,
        args.stop_after,
        !args.no_progress,
        selection,
        video,
    )?;
    if let Some(s) = shard {
        println!(
            "shard {s}: ran {ran} episodes in {:.1} s into {}; `mpcvs report --out {}` merges the shards",
            t0.elapsed().as_secs_f64(),
            args.out.display(),
            args.out.display()
        );
        return Ok(());
    }
    if args.stop_after.is_some() {
        println!("stopped after {ran} episodes (as asked)");
        return Ok(());
    }
    report::write_reports(&args.out)?;
    println!(
        "ran {ran} episodes in {:.1} s; wrote {}",
        t0.elapsed().as_secs_f64(),
        args.out.join("table.md").display()
    );
    Ok(())
}

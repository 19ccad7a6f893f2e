//! `mpcvs noise-sweep`: the robustness study. Perturbation models (see
//! [`Model`]), each swept over levels and seeds; every (model, level, seed)
//! cell is a resumable benchmark run of its own under
//! `DIR/<model>-<level>/seed-<n>/`. After every cell the report (noise.md,
//! noise.csv, noise.png and noise.svg) is rebuilt from every episode
//! finished under DIR, so an interrupted study always has its partial
//! report.
//!
//! The study's job list is its cells in run order (seed, then level index,
//! then model as given), each cell's jobs agents then scenes; `--shard I/N`
//! runs the jobs whose index in that list is I mod N and writes no report
//! (`mpcvs report --out DIR` merges the shards).

mod models;
mod report;

use std::path::PathBuf;

use clap::Args;

use crate::commands::shared::{
    ConfigOverrides, ShardSelection, job_count, resolve_config, run_selected,
};
use crate::config::ExperimentConfig;
use crate::error::CliError;
use crate::shard::ShardArgs;

pub use report::{is_study, write as write_report};

pub use models::{
    BIAS_FRAC_PER_LEVEL, BRIGHTNESS_GREY_PER_LEVEL, CONTRAST_PER_LEVEL, IMAGE_PIPELINE, Model,
};

/// The levels of `iid` without `--model` or `--sigmas`.
const DEFAULT_IID_LEVELS: &str = "0,0.05,0.1,0.2";

/// The arguments of `mpcvs noise-sweep`.
#[derive(Args)]
pub struct NoiseSweepArgs {
    /// Output directory: one `<model>-<level>/seed-<n>/` benchmark run per
    /// cell, and noise.md/csv/png over every episode finished under it.
    #[arg(long)]
    out: PathBuf,
    /// A perturbation model: iid, ou, gain-bias, latency, image or
    /// calibration (docs/noise-models.md). Repeat `--model NAME --levels
    /// L1,L2` for several models; the n-th `--levels` goes with the n-th
    /// `--model`. Default: iid.
    #[arg(long = "model")]
    models: Vec<String>,
    /// Comma-separated levels of the model before it (its units: iid and
    /// ou m/s and rad/s, gain-bias relative std, latency control periods,
    /// image grey levels, calibration relative error).
    #[arg(long = "levels")]
    levels: Vec<String>,
    /// The same as `--model iid --levels SIGMAS`: comma-separated i.i.d.
    /// actuation-noise standard deviations, m/s and rad/s.
    #[arg(long, conflicts_with_all = ["models", "levels"])]
    sigmas: Option<String>,
    /// Seeds per level.
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Comma-separated agent labels (of the configuration).
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<String>>,
    /// Comma-separated scene names or episode files (default: the test scenes).
    #[arg(long, value_delimiter = ',')]
    scenes: Option<Vec<String>>,
    /// A configuration file (TOML); the flags and the levels override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Smoke profile: small images, 2 scenes, few steps.
    #[arg(long)]
    quick: bool,
    /// Flow of every model but `image` (which runs DIS with flow depth).
    #[arg(long)]
    flow: Option<String>,
    /// Depth source of every model but `image`.
    #[arg(long)]
    depth: Option<String>,
    /// Episodes run in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Hide progress bars.
    #[arg(long)]
    no_progress: bool,
    /// `--shard I/N`.
    #[command(flatten)]
    shard: ShardArgs,
}

/// The models and their levels, in the order given.
fn plan(args: &NoiseSweepArgs) -> Result<Vec<(Model, Vec<f64>)>, CliError> {
    let (models, levels): (Vec<String>, Vec<String>) = match &args.sigmas {
        Some(s) => (vec![Model::Iid.name().into()], vec![s.clone()]),
        None if args.models.is_empty() && args.levels.is_empty() => (
            vec![Model::Iid.name().into()],
            vec![DEFAULT_IID_LEVELS.into()],
        ),
        None => (args.models.clone(), args.levels.clone()),
    };
    if models.len() != levels.len() {
        return Err(CliError::Usage(format!(
            "every --model needs its own --levels (got {} --model and {} --levels)",
            models.len(),
            levels.len()
        )));
    }
    let mut plan = Vec::new();
    for (name, list) in models.iter().zip(&levels) {
        let model = Model::parse(name)?;
        let values = list
            .split(',')
            .map(|v| {
                v.trim().parse::<f64>().map_err(|_| {
                    CliError::Usage(format!(
                        "--levels: `{v}` of `{name}` is not a number (expected e.g. 0,0.1,0.2)"
                    ))
                })
            })
            .collect::<Result<Vec<f64>, CliError>>()?;
        if plan.iter().any(|(m, _)| *m == model) {
            return Err(CliError::Usage(format!(
                "--model `{name}` is given twice; give all its levels at once"
            )));
        }
        plan.push((model, values));
    }
    Ok(plan)
}

/// The configuration of one cell.
fn cell_config(
    base: &ExperimentConfig,
    model: Model,
    level: f64,
    seed: u64,
) -> Result<ExperimentConfig, CliError> {
    let mut c = base.clone();
    c.seed = seed;
    model.apply(level, &mut c)?;
    Ok(c)
}

/// Run every cell's missing episodes, rebuilding the report after each.
pub fn run(args: &NoiseSweepArgs) -> Result<(), CliError> {
    let plan = plan(args)?;
    let overrides = |flow: Option<&str>, depth: Option<&str>| ConfigOverrides {
        config: args.config.clone(),
        quick: args.quick,
        flow: flow.map(str::to_string).or_else(|| args.flow.clone()),
        depth: depth.map(str::to_string).or_else(|| args.depth.clone()),
        agents: args.agents.clone(),
        scenes: args.scenes.clone(),
        ..ConfigOverrides::default()
    };
    let base = resolve_config(&overrides(None, None))?;
    let image_base = if plan.iter().any(|(m, _)| *m == Model::Image) {
        let (flow, depth) = IMAGE_PIPELINE;
        Some(resolve_config(&overrides(Some(flow), Some(depth)))?)
    } else {
        None
    };
    let base_of = |m: Model| match (m, &image_base) {
        (Model::Image, Some(b)) => b,
        _ => &base,
    };
    // Every level is checked before the first episode runs.
    for (model, levels) in &plan {
        for &level in levels {
            cell_config(base_of(*model), *model, level, 0)?;
        }
    }
    let shard = args.shard.resolve()?;
    let rounds = plan.iter().map(|(_, l)| l.len()).max().unwrap_or(0);
    let t0 = std::time::Instant::now();
    // The study-wide index of the next cell's first job.
    let mut first_index = 0;
    let mut ran_total = 0;
    // Seed by seed, and within a seed the i-th level of every model before
    // the next, so that a study stopped early covers every model.
    for seed in 0..args.seeds.max(1) {
        for i in 0..rounds {
            for (model, levels) in &plan {
                let Some(&level) = levels.get(i) else {
                    continue;
                };
                let c = cell_config(base_of(*model), *model, level, seed)?;
                let cell = model.cell_name(level);
                let out = args.out.join(&cell).join(format!("seed-{seed}"));
                let selection = shard.map(|shard| ShardSelection { shard, first_index });
                first_index += job_count(&c);
                let ran = run_selected(
                    &c,
                    &out,
                    args.jobs,
                    None,
                    !args.no_progress,
                    selection,
                    None,
                )?;
                ran_total += ran;
                if shard.is_none() {
                    report::write(&args.out)?;
                }
                eprintln!("{cell}/seed-{seed}: {ran} episodes run");
            }
        }
    }
    if let Some(s) = shard {
        println!(
            "shard {s}: ran {ran_total} episodes in {:.1} s into {}; `mpcvs report --out {}` merges the shards",
            t0.elapsed().as_secs_f64(),
            args.out.display(),
            args.out.display()
        );
        return Ok(());
    }
    let md = report::write(&args.out)?;
    println!("{}", md.markdown);
    Ok(())
}

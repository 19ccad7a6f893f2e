//! `mpcvs fidelity`: every place where mpcvs differs from the paper or the
//! original code (`presets/fidelity.toml`), each measured by an ablation that
//! switches that one item back, on the test episodes: fidelity.md and
//! fidelity.csv. Runs are resumable and shared between items with the same
//! settings (each lives under `DIR/<agent>-<hash of its configuration>/`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Args;
use mpcvs_agents::agent::merge_tables as merge;
use mpcvs_agents::build_agent;
use mpcvs_env::{EnvConfig, Intrinsics};
use serde::{Deserialize, Serialize};

use crate::commands::shared::{agent_table, resolved, run_all, test_scenes};
use crate::config::{AgentRun, ExperimentConfig};
use crate::error::CliError;
use crate::runner::{Job, Summary, read_summary, write_atomic};

/// The deviations and their ablations.
pub const FIDELITY_PRESET: &str = include_str!("../../presets/fidelity.toml");

/// `--quick`: images this small, this many scenes, at most this many steps.
const QUICK_SIZE_PX: (u32, u32) = (128, 96);
const QUICK_SCENES: usize = 2;
const QUICK_MAX_STEPS: usize = 40;

#[derive(Args)]
pub struct FidelityArgs {
    #[arg(long)]
    out: PathBuf,
    /// Episodes run in parallel.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Smoke profile: small images, 2 scenes, few steps.
    #[arg(long)]
    quick: bool,
    /// Only the items whose name contains one of these (comma-separated,
    /// case-insensitive).
    #[arg(long, value_delimiter = ',')]
    items: Option<Vec<String>>,
    /// Hide progress bars.
    #[arg(long)]
    no_progress: bool,
}

/// What the paper's choice changes.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Change {
    /// Merged into the agent's configuration.
    config: toml::Table,
    /// Merged into the environment's configuration.
    env: toml::Table,
    flow: Option<String>,
    depth: Option<String>,
}

/// One deviation.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Item {
    name: String,
    mpcvs: String,
    paper: String,
    why: String,
    /// The default row the ablation starts from; none if it cannot run here.
    agent: Option<String>,
    flow: Option<String>,
    depth: Option<String>,
    #[serde(default)]
    change: Change,
    /// Why there is no ablation.
    measured: Option<String>,
}

#[derive(Deserialize)]
struct Preset {
    items: Vec<Item>,
}

/// One side of an item: the row's label, its experiment, where it runs.
struct Side {
    dir: PathBuf,
    label: String,
    config: ExperimentConfig,
}

/// What one run of one row measured on the scenes.
#[derive(Clone, Debug, Default)]
struct Stats {
    converged: usize,
    episodes: usize,
    iterations: Option<f64>,
    t_error_m: Option<f64>,
    r_error_deg: Option<f64>,
    /// Iterations of each converged episode.
    by_scene: BTreeMap<String, usize>,
}

impl Stats {
    fn of(summaries: &[Summary]) -> Self {
        let conv: Vec<&Summary> = summaries.iter().filter(|s| s.converged).collect();
        let mean = |f: &dyn Fn(&Summary) -> f64| {
            (!conv.is_empty()).then(|| conv.iter().map(|s| f(s)).sum::<f64>() / conv.len() as f64)
        };
        Stats {
            converged: conv.len(),
            episodes: summaries.len(),
            iterations: mean(&|s| s.iterations as f64),
            t_error_m: mean(&|s| s.t_error_m),
            r_error_deg: mean(&|s| s.r_error_deg),
            by_scene: conv
                .iter()
                .map(|s| (s.scene.clone(), s.iterations))
                .collect(),
        }
    }

    /// Mean iterations of `other` minus these, over the scenes both
    /// converged on, and how many.
    fn paired_delta(&self, other: &Stats) -> Option<(f64, usize)> {
        let d: Vec<f64> = self
            .by_scene
            .iter()
            .filter_map(|(s, &a)| other.by_scene.get(s).map(|&b| b as f64 - a as f64))
            .collect();
        (!d.is_empty()).then(|| (d.iter().sum::<f64>() / d.len() as f64, d.len()))
    }
}

/// One row of fidelity.csv.
#[derive(Serialize)]
struct Row {
    deviation: String,
    row: String,
    mpcvs_converged: Option<usize>,
    mpcvs_iterations: Option<f64>,
    mpcvs_t_error_m: Option<f64>,
    mpcvs_r_error_deg: Option<f64>,
    paper_converged: Option<usize>,
    paper_iterations: Option<f64>,
    paper_t_error_m: Option<f64>,
    paper_r_error_deg: Option<f64>,
    episodes: Option<usize>,
    paired_delta_iterations: Option<f64>,
    paired_scenes: Option<usize>,
}

/// FNV-1a, 64 bits: a stable name for a configuration's directory.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The experiment of one side of an item.
fn experiment(
    item: &Item,
    paper_side: bool,
    defaults: &ExperimentConfig,
    quick: bool,
) -> Result<(String, ExperimentConfig), CliError> {
    let label = item
        .agent
        .clone()
        .ok_or_else(|| CliError::Usage(format!("`{}` has no agent to run", item.name)))?;
    let base = defaults.agents.get(&label).ok_or_else(|| {
        CliError::Usage(format!(
            "fidelity item `{}`: no default row `{label}`",
            item.name
        ))
    })?;
    let mut run: AgentRun = base.clone();
    let mut env = toml::Table::try_from(EnvConfig::default())
        .map_err(|e| CliError::encode("the environment", e))?;
    let mut flow = item.flow.clone().unwrap_or_else(|| "exact".into());
    let mut depth = item.depth.clone().unwrap_or_else(|| "exact".into());
    if paper_side {
        merge(&mut run.config, &item.change.config);
        merge(&mut env, &item.change.env);
        flow = item.change.flow.clone().unwrap_or(flow);
        depth = item.change.depth.clone().unwrap_or(depth);
    }
    let mut env: EnvConfig = toml::Value::Table(env).try_into().map_err(|e| {
        CliError::Usage(format!(
            "fidelity item `{}`: environment change: {e}",
            item.name
        ))
    })?;
    let mut scenes = test_scenes();
    if quick {
        let (w, h) = QUICK_SIZE_PX;
        env.intrinsics = Intrinsics::from_hfov(w, h, mpcvs_env::camera::DEFAULT_HFOV_DEG)?;
        env.max_steps = env.max_steps.min(QUICK_MAX_STEPS);
        scenes.truncate(QUICK_SCENES);
    }
    env.validate()?;
    let c = ExperimentConfig {
        agents: BTreeMap::from([(label.clone(), run)]),
        scenes,
        flow,
        depth,
        seed: defaults.seed,
        env,
    };
    for run in c.agents.values() {
        build_agent(&run.agent, &agent_table(&c, run)?)
            .map_err(|e| CliError::agent(format!("{} ({})", run.agent, item.name), e))?;
    }
    Ok((label, c))
}

fn read_stats(dir: &Path, label: &str, scenes: &[String]) -> Stats {
    let summaries: Vec<Summary> = scenes
        .iter()
        .filter_map(|s| read_summary(&Job::new(dir, label, s).dir))
        .collect();
    Stats::of(&summaries)
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.digits$}"))
}

pub fn run(args: &FidelityArgs) -> Result<(), CliError> {
    let preset: Preset = toml::from_str(FIDELITY_PRESET)
        .map_err(|e| CliError::Usage(format!("presets/fidelity.toml: {}", e.message())))?;
    let wanted = |name: &str| {
        args.items.as_ref().is_none_or(|list| {
            list.iter()
                .any(|w| name.to_lowercase().contains(&w.to_lowercase()))
        })
    };
    let items: Vec<Item> = preset
        .items
        .into_iter()
        .filter(|i| wanted(&i.name))
        .collect();
    if items.is_empty() {
        return Err(CliError::Usage("--items matched no fidelity item".into()));
    }
    let defaults = ExperimentConfig::default();
    // Both sides of every runnable item, each run once however many items
    // share it.
    let mut sides: Vec<(Option<Side>, Option<Side>)> = Vec::new();
    for item in &items {
        if item.agent.is_none() {
            sides.push((None, None));
            continue;
        }
        let side = |paper| -> Result<_, CliError> {
            let (label, config) = experiment(item, paper, &defaults, args.quick)?;
            // Named for what runs: the agent's full configuration.
            let full = resolved(&config)?.to_toml()?;
            let dir = args.out.join(format!("{label}-{:016x}", fnv1a(&full)));
            Ok(Some(Side { dir, label, config }))
        };
        sides.push((side(false)?, side(true)?));
    }
    let mut done: Vec<PathBuf> = Vec::new();
    for (mpcvs, paper) in &sides {
        for side in [mpcvs, paper].into_iter().flatten() {
            if !done.contains(&side.dir) {
                run_all(
                    &side.config,
                    &side.dir,
                    args.jobs,
                    None,
                    !args.no_progress,
                    None,
                )?;
                done.push(side.dir.clone());
            }
        }
    }
    let mut rows = Vec::new();
    let mut md = String::new();
    md.push_str("| deviation | row | mpcvs: converged | iterations | T (m) / R (deg) | paper's choice: converged | iterations | T (m) / R (deg) | iterations, paper's choice minus mpcvs (scenes both converged) |\n");
    md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
    let mut details = String::new();
    for (item, (mpcvs, paper)) in items.iter().zip(&sides) {
        let stats = |side: &Option<Side>| {
            side.as_ref()
                .map(|s| read_stats(&s.dir, &s.label, &s.config.scenes))
        };
        let (a, b) = (stats(mpcvs), stats(paper));
        let delta = a
            .as_ref()
            .zip(b.as_ref())
            .and_then(|(a, b)| a.paired_delta(b));
        let row = item.agent.clone().unwrap_or_else(|| "-".into());
        let cells = |s: &Option<Stats>| match s {
            Some(s) => (
                format!("{}/{}", s.converged, s.episodes),
                fmt(s.iterations, 1),
                format!("{} / {}", fmt(s.t_error_m, 4), fmt(s.r_error_deg, 3)),
            ),
            None => ("-".into(), "-".into(), "-".into()),
        };
        let ((ac, ai, ae), (bc, bi, be)) = (cells(&a), cells(&b));
        let delta_cell = match (delta, &item.measured) {
            (Some((d, n)), _) => format!("{d:+.1} ({n})"),
            (None, Some(m)) => m.clone(),
            (None, None) => "no scene converged in both".into(),
        };
        md.push_str(&format!(
            "| {} | {row} | {ac} | {ai} | {ae} | {bc} | {bi} | {be} | {delta_cell} |\n",
            item.name
        ));
        details.push_str(&format!(
            "\n### {}\n\n- mpcvs: {}.\n- Paper / original code: {}.\n- Why: {}\n",
            item.name, item.mpcvs, item.paper, item.why
        ));
        match (&item.measured, &a, &b) {
            (Some(m), _, _) => details.push_str(&format!("- Measured: {m}\n")),
            (None, Some(a), Some(b)) => details.push_str(&format!(
                "- Measured: with the paper's choice {}/{} converged (mpcvs: {}/{}), {}; final error {} m / {} deg (mpcvs: {} m / {} deg).\n",
                b.converged,
                b.episodes,
                a.converged,
                a.episodes,
                match delta {
                    Some((d, n)) => format!(
                        "{:.1} {} iterations on the {n} scenes both converged on",
                        d.abs(),
                        if d >= 0.0 { "more" } else { "fewer" }
                    ),
                    None => "no scene converged with both".into(),
                },
                fmt(b.t_error_m, 4),
                fmt(b.r_error_deg, 3),
                fmt(a.t_error_m, 4),
                fmt(a.r_error_deg, 3),
            )),
            _ => {}
        }
        rows.push(Row {
            deviation: item.name.clone(),
            row,
            mpcvs_converged: a.as_ref().map(|s| s.converged),
            mpcvs_iterations: a.as_ref().and_then(|s| s.iterations),
            mpcvs_t_error_m: a.as_ref().and_then(|s| s.t_error_m),
            mpcvs_r_error_deg: a.as_ref().and_then(|s| s.r_error_deg),
            paper_converged: b.as_ref().map(|s| s.converged),
            paper_iterations: b.as_ref().and_then(|s| s.iterations),
            paper_t_error_m: b.as_ref().and_then(|s| s.t_error_m),
            paper_r_error_deg: b.as_ref().and_then(|s| s.r_error_deg),
            episodes: a.as_ref().map(|s| s.episodes),
            paired_delta_iterations: delta.map(|d| d.0),
            paired_scenes: delta.map(|d| d.1),
        });
    }
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let scenes = if args.quick {
        QUICK_SCENES
    } else {
        test_scenes().len()
    };
    let text = format!(
        "# Fidelity: where mpcvs differs from the paper and the original code\n\n\
         Each item runs one default row on the {scenes} test episodes twice: as mpcvs runs it, and with that one item switched back to the paper's choice (or the original code's, where the paper is silent). Flow and depth are exact unless the item is about perception. Iterations and errors are means over the converged episodes; the last column compares the two sides on the scenes both converged on.\n\n{md}{details}"
    );
    write_atomic(&args.out.join("fidelity.md"), text.as_bytes())?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &rows {
        w.serialize(r)
            .map_err(|e| CliError::encode("the fidelity table", e))?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| CliError::encode("the fidelity table", e))?;
    write_atomic(&args.out.join("fidelity.csv"), &bytes)?;
    println!(
        "{} deviations, {} runs; wrote {}",
        items.len(),
        done.len(),
        args.out.join("fidelity.md").display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_parses_and_its_runs_build() {
        let preset: Preset = toml::from_str(FIDELITY_PRESET).unwrap();
        let defaults = ExperimentConfig::default();
        assert!(preset.items.len() >= 15);
        for item in &preset.items {
            match &item.agent {
                Some(_) => {
                    let (_, a) = experiment(item, false, &defaults, true).unwrap();
                    let (_, b) = experiment(item, true, &defaults, true).unwrap();
                    assert_ne!(
                        a.to_toml().unwrap(),
                        b.to_toml().unwrap(),
                        "`{}` changes nothing",
                        item.name
                    );
                }
                None => assert!(item.measured.is_some(), "`{}` says nothing", item.name),
            }
        }
    }

    #[test]
    fn merge_goes_into_nested_tables() {
        let mut a: toml::Table = "x = 1\n[mpc]\nhorizon = 5\n[mpc.adam]\nlearning_rate = 1e-3"
            .parse()
            .unwrap();
        let b: toml::Table = "[mpc.adam]\nlearning_rate = 1e-4".parse().unwrap();
        merge(&mut a, &b);
        assert_eq!(a["mpc"]["horizon"].as_integer(), Some(5));
        assert_eq!(a["mpc"]["adam"]["learning_rate"].as_float(), Some(1e-4));
        assert_eq!(a["x"].as_integer(), Some(1));
    }
}

//! `mpcvs reproduce`: every agent on every benchmark episode, resumable, in
//! parallel, then the paper's table and figures.

use std::path::{Path, PathBuf};

use clap::Args;
use mpcvs_agents::build_agent;
use mpcvs_env::Intrinsics;
use mpcvs_scenes::builtin::{self, Split};

use crate::config::{AgentRun, ExperimentConfig};
use crate::error::CliError;
use crate::report;
use crate::runner::{Controller, Job, RunSettings, run_jobs, write_atomic};

/// `--quick`: images this small...
const QUICK_SIZE_PX: (u32, u32) = (128, 96);
/// ...this many scenes...
const QUICK_SCENES: usize = 2;
/// ...and at most this many steps per episode.
const QUICK_MAX_STEPS: usize = 40;

#[derive(Args)]
pub struct ReproduceArgs {
    #[arg(long)]
    pub out: PathBuf,
    /// A configuration file (TOML); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Smoke profile for CI: small images, 2 scenes, few steps, every output.
    #[arg(long)]
    pub quick: bool,
    /// Flow for the flow-based agents: exact or dis.
    #[arg(long)]
    pub flow: Option<String>,
    /// Depth source: exact, flow-depth, heuristic or constant.
    #[arg(long)]
    pub depth: Option<String>,
    /// Comma-separated agent labels (a subset of the configuration's).
    #[arg(long, value_delimiter = ',')]
    pub agents: Option<Vec<String>>,
    /// Only the rows with the paper's settings (`paper`: the paper's table),
    /// only mpcvs's (`mpcvs`), or all of them (`all`, the default).
    #[arg(long, value_parser = ["all", "paper", "mpcvs"])]
    pub preset: Option<String>,
    /// Comma-separated scene names or episode files.
    #[arg(long, value_delimiter = ',')]
    pub scenes: Option<Vec<String>>,
    /// Episodes run in parallel.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Actuation noise sigma.
    #[arg(long)]
    pub noise: Option<f64>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Stop after this many episodes have run (for testing resumption).
    #[arg(long, hide = true)]
    pub stop_after: Option<usize>,
    /// Hide progress bars.
    #[arg(long)]
    pub no_progress: bool,
}

/// The configuration after the file, the profile and the flags.
pub fn resolve_config(args: &ReproduceArgs) -> Result<ExperimentConfig, CliError> {
    let mut c = match &args.config {
        Some(p) => ExperimentConfig::load(p)?,
        None => ExperimentConfig::default(),
    };
    if args.quick {
        let (w, h) = QUICK_SIZE_PX;
        c.env.intrinsics = Intrinsics::from_hfov(w, h, mpcvs_env::camera::DEFAULT_HFOV_DEG)?;
        c.env.max_steps = c.env.max_steps.min(QUICK_MAX_STEPS);
        if c.scenes.is_empty() {
            c.scenes = test_scenes().into_iter().take(QUICK_SCENES).collect();
        }
    }
    if let Some(f) = &args.flow {
        c.flow.clone_from(f);
    }
    if let Some(d) = &args.depth {
        c.depth.clone_from(d);
    }
    if let Some(n) = args.noise {
        c.env.noise_sigma = n;
    }
    if let Some(s) = args.seed {
        c.seed = s;
    }
    if let Some(s) = &args.scenes {
        c.scenes.clone_from(s);
    }
    if c.scenes.is_empty() {
        c.scenes = test_scenes();
    }
    if let Some(preset) = args.preset.as_deref().filter(|p| *p != "all") {
        c.agents.retain(|_, run| run.origin == preset);
    }
    if let Some(list) = &args.agents {
        for a in list {
            if !c.agents.contains_key(a) {
                return Err(CliError::Usage(format!(
                    "--agents: `{a}` is not in the configuration; known: {}",
                    c.agents.keys().cloned().collect::<Vec<_>>().join(", ")
                )));
            }
        }
        c.agents.retain(|k, _| list.contains(k));
    }
    if c.agents.is_empty() {
        return Err(CliError::Usage(
            "no agent left to run (check --preset and --agents)".into(),
        ));
    }
    c.env.validate()?;
    // Fail before running anything if an agent cannot be built.
    for (label, run) in &c.agents {
        build_agent(&run.agent, &agent_table(&c, run)?)
            .map_err(|e| CliError::Usage(format!("agent `{label}`: {e}")))?;
    }
    Ok(c)
}

pub fn test_scenes() -> Vec<String> {
    builtin::suite()
        .into_iter()
        .filter(|s| s.split == Split::Test)
        .map(|s| s.name)
        .collect()
}

/// The agent's table with the experiment's flow/depth, for agents that perceive.
pub fn agent_table(c: &ExperimentConfig, run: &AgentRun) -> Result<toml::Table, CliError> {
    let defaults = build_agent(&run.agent, &toml::Table::new())
        .map_err(|e| CliError::Usage(format!("agent `{}`: {e}", run.agent)))?;
    if defaults.config().contains_key("perception") {
        Ok(c.agent_table(run))
    } else {
        Ok(run.config.clone())
    }
}

/// `c` with every agent's full configuration, defaults included (what
/// `config.toml` beside the results holds), so that a change of defaults in
/// the code is caught like a change of the file.
pub fn resolved(c: &ExperimentConfig) -> Result<ExperimentConfig, CliError> {
    let mut resolved = c.clone();
    for (label, run) in resolved.agents.iter_mut() {
        let agent = build_agent(&run.agent, &agent_table(c, run)?)
            .map_err(|e| CliError::Usage(format!("agent `{label}`: {e}")))?;
        run.config = agent.config();
    }
    Ok(resolved)
}

/// Run every missing episode of `c` under `out`; returns how many ran.
pub fn run_all(
    c: &ExperimentConfig,
    out: &Path,
    jobs: usize,
    stop_after: Option<usize>,
    progress: bool,
) -> Result<usize, CliError> {
    std::fs::create_dir_all(out).map_err(|e| CliError::io(out, e))?;
    let resolved = resolved(c)?;
    let c = &resolved;
    let config_path = out.join("config.toml");
    let text = c.to_toml()?;
    if let Ok(old) = std::fs::read_to_string(&config_path)
        && old != text
    {
        return Err(CliError::Usage(format!(
            "{} holds results of another configuration ({}); use a new --out",
            out.display(),
            config_path.display()
        )));
    }
    write_atomic(&config_path, text.as_bytes())?;
    let mut todo: Vec<Job> = c
        .agents
        .iter()
        .flat_map(|(label, run)| {
            c.scenes
                .iter()
                .map(move |scene| Job::new(out, label, scene).with_origin(&run.origin))
        })
        .filter(|j| !j.finished())
        .collect();
    if let Some(n) = stop_after {
        todo.truncate(n);
    }
    let settings = RunSettings {
        env: c.env.clone(),
        seed: c.seed,
        flow: c.flow.clone(),
        depth: c.depth.clone(),
        progress,
    };
    let make = |job: &Job| -> Result<Box<dyn Controller + Send>, CliError> {
        let run = c
            .agents
            .get(&job.label)
            .ok_or_else(|| CliError::Usage(format!("no agent labelled `{}`", job.label)))?;
        let agent = build_agent(&run.agent, &agent_table(c, run)?)
            .map_err(|e| CliError::Usage(format!("agent `{}`: {e}", job.label)))?;
        Ok(Box::new(agent))
    };
    run_jobs(&todo, &settings, jobs, &make)
}

pub fn run(args: &ReproduceArgs) -> Result<(), CliError> {
    let c = resolve_config(args)?;
    let t0 = std::time::Instant::now();
    let ran = run_all(&c, &args.out, args.jobs, args.stop_after, !args.no_progress)?;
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

//! What several commands need: resolving an experiment's configuration,
//! running its missing episodes, reading agent tables and sizes, estimating
//! one flow. Commands import from here, never from each other.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use mpcvs_agents::build_agent;
use mpcvs_env::{FlowField, Intrinsics, Renderer, exact_flow};
use mpcvs_perception::{DisConfig, DisFlow, FlowEstimator};
use mpcvs_scenes::builtin::{self, Split};
use nalgebra::Isometry3;

use crate::config::{AgentRun, ExperimentConfig};
use crate::error::CliError;
use crate::runner::{Controller, Job, RunSettings, run_jobs, write_atomic};
use crate::shard::Shard;

/// `--quick`: images this small...
const QUICK_SIZE_PX: (u32, u32) = (128, 96);
/// ...this many scenes...
const QUICK_SCENES: usize = 2;
/// ...and at most this many steps per episode.
const QUICK_MAX_STEPS: usize = 40;

/// What `--config` and the flags change in an experiment's configuration
/// (shared by `reproduce` and `noise-sweep`).
#[derive(Args, Clone, Default)]
pub struct ConfigOverrides {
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
    /// Actuation noise sigma.
    #[arg(long)]
    pub noise: Option<f64>,
    /// Seed of the actuation noise and the agents' randomness.
    #[arg(long)]
    pub seed: Option<u64>,
}

/// The configuration after the file, the profile and the flags.
pub fn resolve_config(args: &ConfigOverrides) -> Result<ExperimentConfig, CliError> {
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
            .map_err(|e| CliError::agent(label.as_str(), e))?;
    }
    Ok(c)
}

/// The built-in test scenes, in suite order.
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
        .map_err(|e| CliError::agent(run.agent.as_str(), e))?;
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
            .map_err(|e| CliError::agent(label.as_str(), e))?;
        run.config = agent.config();
    }
    Ok(resolved)
}

/// Which of a study's jobs this process runs: those of `shard`, in a job list
/// where this configuration's jobs start at `first_index` (0 for
/// `reproduce`; a noise study numbers its cells one after another).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShardSelection {
    /// The shard to run.
    pub shard: Shard,
    /// The study-wide index of this configuration's first job.
    pub first_index: usize,
}

/// How many jobs `c` makes: one per agent and scene.
pub fn job_count(c: &ExperimentConfig) -> usize {
    c.agents.len() * c.scenes.len()
}

/// Run every missing episode of `c` under `out`; returns how many ran.
/// With `video_every_steps`, each writes a video too.
pub fn run_all(
    c: &ExperimentConfig,
    out: &Path,
    jobs: usize,
    stop_after: Option<usize>,
    progress: bool,
    video_every_steps: Option<usize>,
) -> Result<usize, CliError> {
    run_selected(c, out, jobs, stop_after, progress, None, video_every_steps)
}

/// [`run_all`] restricted to one shard's jobs (all of them with `None`). The
/// job list is agents in configuration order, then scenes, finished or not,
/// so every shard numbers it the same way.
pub fn run_selected(
    c: &ExperimentConfig,
    out: &Path,
    jobs: usize,
    stop_after: Option<usize>,
    progress: bool,
    selection: Option<ShardSelection>,
    video_every_steps: Option<usize>,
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
        .enumerate()
        .filter(|(i, _)| selection.is_none_or(|s| s.shard.selects(s.first_index + i)))
        .map(|(_, j)| j)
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
        video_every_steps,
    };
    let make = |job: &Job| -> Result<Box<dyn Controller + Send>, CliError> {
        let run = c
            .agents
            .get(&job.label)
            .ok_or_else(|| CliError::Usage(format!("no agent labelled `{}`", job.label)))?;
        let agent = build_agent(&run.agent, &agent_table(c, run)?)
            .map_err(|e| CliError::agent(job.label.as_str(), e))?;
        Ok(Box::new(agent))
    };
    run_jobs(&todo, &settings, jobs, &make)
}

/// `WIDTHxHEIGHT` (e.g. `128x96`) as pixels.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 128x96"))?;
    let p = |v: &str| {
        v.parse::<u32>()
            .map_err(|_| format!("`{s}`: expected WIDTHxHEIGHT, e.g. 128x96"))
    };
    Ok((p(w)?, p(h)?))
}

/// Apply `--flow` / `--depth` to an agent's TOML configuration.
pub fn apply_perception_overrides(
    table: &mut toml::Table,
    flow: Option<&str>,
    depth: Option<&str>,
) -> Result<(), CliError> {
    if flow.is_none() && depth.is_none() {
        return Ok(());
    }
    let perception = table
        .entry("perception")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    let Some(perception) = perception.as_table_mut() else {
        return Err(CliError::Usage(
            "agent config: `perception` must be a table".into(),
        ));
    };
    if let Some(f) = flow {
        perception.insert("flow".into(), toml::Value::String(f.into()));
    }
    if let Some(d) = depth {
        let depth = perception
            .entry("depth")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        let Some(depth) = depth.as_table_mut() else {
            return Err(CliError::Usage(
                "agent config: `perception.depth` must be a table".into(),
            ));
        };
        depth.insert("kind".into(), toml::Value::String(d.into()));
    }
    Ok(())
}

/// An agent configuration file, or an empty table without one.
pub fn load_agent_table(path: Option<&PathBuf>) -> Result<toml::Table, CliError> {
    let Some(path) = path else {
        return Ok(toml::Table::new());
    };
    let text = std::fs::read_to_string(path).map_err(|e| CliError::io(path, e))?;
    text.parse::<toml::Table>()
        .map_err(|e| CliError::Usage(format!("{}: {}", path.display(), e.message())))
}

/// The exact flow's name among the estimators.
pub const EXACT_ESTIMATOR: &str = "exact";
/// Every flow estimator `flow-bench` and `flow` know.
pub const ESTIMATORS: [&str; 2] = [EXACT_ESTIMATOR, "dis"];
/// Consecutive frames: one control period of this twist (0.2 m/s, 0.2 rad/s).
/// One estimated flow with the exact flow of the same pair.
pub struct FlowPair {
    /// The estimator's flow `F(a, b)`.
    pub estimate: FlowField,
    /// The renderer's exact flow of the same pair.
    pub truth: FlowField,
    /// Wall time of the estimate alone, ms.
    pub elapsed_ms: f64,
}

/// The estimator `name` for images of `k` (`None`: the exact flow).
pub fn make_estimator(name: &str, k: &Intrinsics) -> Result<Option<DisFlow>, CliError> {
    match name {
        EXACT_ESTIMATOR => Ok(None),
        // The benchmark camera is calibrated, as a robot's would be.
        "dis" => DisFlow::new(DisConfig {
            intrinsics: Some(*k),
            ..DisConfig::default()
        })
        .map(Some)
        .map_err(CliError::from),
        other => Err(CliError::Usage(format!(
            "--estimator: unknown `{other}`; expected one of {}",
            ESTIMATORS.join(", ")
        ))),
    }
}

/// Estimate `F(a, b)` with `name` (exact is the renderer's oracle).
pub fn estimate_flow(
    name: &str,
    renderer: &Renderer,
    pose_a: &Isometry3<f64>,
    pose_b: &Isometry3<f64>,
    k: &Intrinsics,
) -> Result<FlowPair, CliError> {
    let a = renderer.render(pose_a, k);
    let b = renderer.render(pose_b, k);
    let truth = exact_flow(&a.depth, pose_a, &b.depth, pose_b, k)?;
    let t0 = Instant::now();
    let estimate = match make_estimator(name, k)? {
        None => exact_flow(&a.depth, pose_a, &b.depth, pose_b, k)?,
        Some(mut dis) => dis.estimate(&a.rgb, &b.rgb, None)?.flow,
    };
    Ok(FlowPair {
        estimate,
        truth,
        elapsed_ms: t0.elapsed().as_secs_f64() * 1e3,
    })
}

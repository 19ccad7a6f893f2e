//! `mpcvs run`: one agent on one episode, written to one directory.

use std::path::PathBuf;

use clap::Args;
use mpcvs_agents::build_agent;
use mpcvs_env::{Env, EnvConfig, Intrinsics};

use crate::commands::shared::{apply_perception_overrides, load_agent_table, parse_size};
use crate::error::CliError;
use crate::resolve::resolve;
use crate::runner::{run_episode_with_video, write_episode};
use crate::video::{VIDEO_FILE, VideoArgs};

/// The arguments of `mpcvs run`.
#[derive(Args)]
pub struct RunArgs {
    /// Agent name (see `mpcvs agents`).
    #[arg(long)]
    agent: String,
    /// A built-in scene name or an episode file (.toml).
    #[arg(long)]
    scene: String,
    /// Flow the agent servoes on: exact (oracle) or dis.
    #[arg(long)]
    flow: Option<String>,
    /// Depth source: exact, flow-depth, heuristic or constant.
    #[arg(long)]
    depth: Option<String>,
    /// Standard deviation of the actuation noise per twist component.
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Image width and height (default 512x384; hfov stays 90 deg).
    #[arg(long, value_parser = parse_size)]
    size: Option<(u32, u32)>,
    /// Step limit.
    #[arg(long)]
    max_steps: Option<usize>,
    /// An agent configuration file (TOML): keys override the defaults.
    #[arg(long)]
    agent_config: Option<PathBuf>,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    video: VideoArgs,
}

/// Build the agent, run the episode, write `steps.csv`, `final.png`,
/// `summary.json` and with `--video` `episode.gif` into `out` and print a
/// one-line summary.
pub fn run(args: &RunArgs) -> Result<(), CliError> {
    let mut k = Intrinsics::default();
    if let Some((w, h)) = args.size {
        k = Intrinsics::from_hfov(w, h, mpcvs_env::camera::DEFAULT_HFOV_DEG)?;
    }
    let r = resolve(&args.scene, &k)?;
    let mut table = load_agent_table(args.agent_config.as_ref())?;
    apply_perception_overrides(&mut table, args.flow.as_deref(), args.depth.as_deref())?;
    let mut agent =
        build_agent(&args.agent, &table).map_err(|e| CliError::agent(args.agent.as_str(), e))?;
    let config = EnvConfig {
        intrinsics: r.intrinsics,
        noise_sigma: args.noise,
        max_steps: args.max_steps.unwrap_or(mpcvs_env::env::DEFAULT_MAX_STEPS),
        ..EnvConfig::default()
    }
    .for_inputs(agent.privileged_inputs());
    let mut env = Env::new(&r.scene, r.poses, config)?;
    // On a pool thread: see `runner::run_jobs`.
    let every = args.video.every_steps();
    let mut result =
        rayon::scope(|_| run_episode_with_video(&mut agent, &mut env, &r.label, args.seed, every))?;
    result.summary.scene_source.clone_from(&args.scene);
    let perception = agent.config();
    let perception = perception.get("perception").and_then(|p| p.as_table());
    let flow = perception
        .and_then(|p| p.get("flow"))
        .and_then(|f| f.as_str());
    let depth = perception
        .and_then(|p| p.get("depth"))
        .and_then(|d| d.get("kind"))
        .and_then(|k| k.as_str());
    result.summary.flow = flow.unwrap_or_default().to_string();
    result.summary.depth = depth.unwrap_or_default().to_string();
    write_episode(&args.out, &result)?;
    let s = &result.summary;
    println!(
        "{} on {}: {} after {} steps, error {:.4} m {:.3} deg, path {:.3} m, {:.2} ms/step controller, {:.2} ms/step total",
        s.agent,
        s.scene,
        s.reason,
        s.iterations,
        s.t_error_m,
        s.r_error_deg,
        s.traj_length_m,
        s.ms_per_iter_controller,
        s.ms_per_iter_total
    );
    println!(
        "CPU ms/step: render {:.2}, flow {:.2}, depth {:.2}, controller {:.2}, whole step {:.2}",
        s.cpu_ms_per_iter_render,
        s.cpu_ms_per_iter_flow,
        s.cpu_ms_per_iter_depth,
        s.cpu_ms_per_iter_controller,
        s.cpu_ms_per_iter_total
    );
    if let Some(gif) = &result.video_gif {
        println!(
            "video: {} ({:.1} MB)",
            args.out.join(VIDEO_FILE).display(),
            gif.len() as f64 / 1e6
        );
    }
    Ok(())
}

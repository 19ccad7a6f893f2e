//! `mpcvs tune`: the one tuning procedure every agent gets, on training scenes
//! only. Each agent has a grid over its main gain (the same number of
//! settings for every agent); each setting runs the same training episodes;
//! the chosen setting converges on the most episodes, then has the fewest mean
//! iterations, then the smallest final error.

use std::path::PathBuf;

use clap::Args;
use mpcvs_agents::build_agent;
use mpcvs_env::episodes::builtin_episode;
use mpcvs_env::{Env, EnvConfig, Intrinsics};
use mpcvs_scenes::builtin::{self, Split};
use rayon::prelude::*;

use crate::error::CliError;
use crate::runner::{run_episode, write_atomic};

/// Training episodes per setting (one per training scene, evenly spread).
const DEFAULT_EPISODES: usize = 4;

/// Agent -> (key, values) of its grid; four settings each.
fn grid(agent: &str) -> Option<(&'static str, [&'static str; 4])> {
    Some(match agent {
        "dfvs" | "photovs" => ("lambda_per_s", ["1.0", "3.0", "10.0", "30.0"]),
        "mpc-lstm" | "mpc-mlp" => (
            "mpc.adam.learning_rate",
            ["0.0001", "0.001", "0.01", "0.05"],
        ),
        "cem-mpc" => ("initial_std", ["0.25", "0.5", "1.0", "2.0"]),
        _ => return None,
    })
}

fn table_with(
    key: &str,
    value: &str,
    flow: &str,
    depth: &str,
    perceives: bool,
) -> Result<toml::Table, CliError> {
    let mut text = String::new();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.len() > 1 {
        text.push_str(&format!("[{}]\n", parts[..parts.len() - 1].join(".")));
    }
    text.push_str(&format!("{} = {value}\n", parts[parts.len() - 1]));
    let mut t: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| CliError::Usage(e.to_string()))?;
    if perceives {
        crate::commands::run::apply_perception_overrides(&mut t, Some(flow), Some(depth))?;
    }
    Ok(t)
}

#[derive(Args)]
pub struct TuneArgs {
    /// Comma-separated agents (default: every agent with a grid).
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<String>>,
    #[arg(long, default_value_t = DEFAULT_EPISODES)]
    episodes: usize,
    #[arg(long, default_value = "exact")]
    flow: String,
    #[arg(long, default_value = "exact")]
    depth: String,
    /// Image size for tuning runs.
    #[arg(long, value_parser = crate::commands::run::parse_size, default_value = "128x96")]
    size: (u32, u32),
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    #[arg(long)]
    out: PathBuf,
}

#[derive(serde::Serialize)]
struct TuneRow {
    agent: String,
    key: String,
    value: String,
    scene: String,
    converged: bool,
    iterations: usize,
    t_error_m: f64,
    r_error_deg: f64,
}

pub fn run(args: &TuneArgs) -> Result<(), CliError> {
    let k = Intrinsics::from_hfov(
        args.size.0,
        args.size.1,
        mpcvs_env::camera::DEFAULT_HFOV_DEG,
    )?;
    let train: Vec<String> = builtin::suite()
        .into_iter()
        .filter(|s| s.split == Split::Train)
        .map(|s| s.name)
        .collect();
    let stride = (train.len() / args.episodes.max(1)).max(1);
    let scenes: Vec<String> = train
        .iter()
        .step_by(stride)
        .take(args.episodes)
        .cloned()
        .collect();
    let agents = args.agents.clone().unwrap_or_else(|| {
        ["mpc-lstm", "mpc-mlp", "cem-mpc", "dfvs", "photovs"]
            .map(String::from)
            .to_vec()
    });
    let mut jobs = Vec::new();
    for a in &agents {
        let (key, values) =
            grid(a).ok_or_else(|| CliError::Usage(format!("no tuning grid for `{a}`")))?;
        let perceives = build_agent(a, &toml::Table::new())
            .map_err(|e| CliError::Usage(e.to_string()))?
            .config()
            .contains_key("perception");
        for v in values {
            for s in &scenes {
                jobs.push((
                    a.clone(),
                    key,
                    v,
                    s.clone(),
                    table_with(key, v, &args.flow, &args.depth, perceives)?,
                ));
            }
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.max(1))
        .build()
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let rows: Vec<Result<TuneRow, CliError>> = pool.install(|| {
        jobs.par_iter()
            .map(|(a, key, v, s, table)| {
                let e = builtin_episode(s, 0, &k)?;
                let mut agent =
                    build_agent(a, table).map_err(|e| CliError::Usage(e.to_string()))?;
                let config = EnvConfig {
                    intrinsics: k,
                    ..EnvConfig::default()
                };
                let mut env = Env::new(&e.scene, e.episode.poses, config)?;
                let r = run_episode(agent.as_mut(), &mut env, s, 0);
                eprintln!(
                    "{a} {key}={v} {s}: {} in {}",
                    r.summary.reason, r.summary.iterations
                );
                Ok(TuneRow {
                    agent: a.clone(),
                    key: key.to_string(),
                    value: v.to_string(),
                    scene: s.clone(),
                    converged: r.summary.converged,
                    iterations: r.summary.iterations,
                    t_error_m: r.summary.t_error_m,
                    r_error_deg: r.summary.r_error_deg,
                })
            })
            .collect()
    });
    let rows: Vec<TuneRow> = rows.into_iter().collect::<Result<_, _>>()?;
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    let mut md = format!(
        "# Tuning on training scenes ({}), {}x{}, flow {}, depth {}\n\n| agent | setting | converged | mean iterations | mean t error (m) | chosen |\n| --- | --- | --- | --- | --- | --- |\n",
        scenes.join(", "),
        args.size.0,
        args.size.1,
        args.flow,
        args.depth
    );
    for a in &agents {
        let Some((key, values)) = grid(a) else {
            continue;
        };
        let stats: Vec<(&str, usize, f64, f64)> = values
            .iter()
            .map(|v| {
                let sel: Vec<&TuneRow> = rows
                    .iter()
                    .filter(|r| &r.agent == a && r.value == *v)
                    .collect();
                let conv = sel.iter().filter(|r| r.converged).count();
                let it =
                    sel.iter().map(|r| r.iterations as f64).sum::<f64>() / sel.len().max(1) as f64;
                let te = sel.iter().map(|r| r.t_error_m).sum::<f64>() / sel.len().max(1) as f64;
                (*v, conv, it, te)
            })
            .collect();
        let best = stats
            .iter()
            .max_by(|x, y| {
                x.1.cmp(&y.1)
                    .then(y.2.total_cmp(&x.2))
                    .then(y.3.total_cmp(&x.3))
            })
            .map(|s| s.0);
        for (v, conv, it, te) in &stats {
            md.push_str(&format!(
                "| {a} | {key} = {v} | {conv}/{} | {it:.1} | {te:.4} | {} |\n",
                scenes.len(),
                if Some(*v) == best { "yes" } else { "" }
            ));
        }
    }
    write_atomic(&args.out.join("tune.md"), md.as_bytes())?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &rows {
        w.serialize(r).map_err(|e| CliError::Usage(e.to_string()))?;
    }
    let bytes = w.into_inner().map_err(|e| CliError::Usage(e.to_string()))?;
    write_atomic(&args.out.join("tune.csv"), &bytes)?;
    println!("{md}");
    Ok(())
}

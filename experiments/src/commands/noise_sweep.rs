//! `mpcvs noise-sweep`: the paper's robustness experiment as a sweep over the
//! actuation-noise sigma and seeds; each (sigma, seed) cell is a resumable
//! benchmark run of its own under `DIR/sigma-<s>/seed-<n>`.

use std::path::PathBuf;

use clap::Args;

use crate::commands::shared::{ConfigOverrides, resolve_config, run_all};
use crate::error::CliError;
use crate::plot::{Chart, PALETTE, Series, figure};
use crate::runner::{Job, read_summary, write_atomic};

#[derive(Args)]
pub struct NoiseSweepArgs {
    #[arg(long)]
    out: PathBuf,
    /// Comma-separated actuation-noise standard deviations.
    #[arg(long, value_delimiter = ',', default_value = "0,0.05,0.1,0.2")]
    sigmas: Vec<f64>,
    /// Seeds per sigma.
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Comma-separated agent labels.
    #[arg(long, value_delimiter = ',')]
    agents: Option<Vec<String>>,
    /// Comma-separated scenes.
    #[arg(long, value_delimiter = ',')]
    scenes: Option<Vec<String>>,
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    quick: bool,
    #[arg(long)]
    flow: Option<String>,
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    #[arg(long)]
    no_progress: bool,
}

#[derive(serde::Serialize)]
struct NoiseRow {
    agent: String,
    sigma: f64,
    episodes: usize,
    converged: usize,
    convergence_rate: f64,
    mean_iterations: Option<f64>,
    mean_t_error_m: Option<f64>,
    mean_r_error_deg: Option<f64>,
}

pub fn run(args: &NoiseSweepArgs) -> Result<(), CliError> {
    if args.sigmas.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
        return Err(CliError::Usage(
            "--sigmas: every sigma must be finite and >= 0".into(),
        ));
    }
    let mut rows = Vec::new();
    let mut labels = Vec::new();
    for &sigma in &args.sigmas {
        let mut per_agent: std::collections::BTreeMap<String, Vec<crate::runner::Summary>> =
            Default::default();
        for seed in 0..args.seeds.max(1) {
            let out = args
                .out
                .join(format!("sigma-{sigma}"))
                .join(format!("seed-{seed}"));
            let c = resolve_config(&ConfigOverrides {
                config: args.config.clone(),
                quick: args.quick,
                flow: args.flow.clone(),
                agents: args.agents.clone(),
                scenes: args.scenes.clone(),
                noise: Some(sigma),
                seed: Some(seed),
                ..ConfigOverrides::default()
            })?;
            run_all(&c, &out, args.jobs, None, !args.no_progress, None)?;
            for label in c.agents.keys() {
                for scene in &c.scenes {
                    if let Some(s) = read_summary(&Job::new(&out, label, scene).dir) {
                        per_agent.entry(label.clone()).or_default().push(s);
                    }
                }
            }
        }
        for (agent, sums) in per_agent {
            if !labels.contains(&agent) {
                labels.push(agent.clone());
            }
            let conv: Vec<_> = sums.iter().filter(|s| s.converged).collect();
            let mean = |f: &dyn Fn(&crate::runner::Summary) -> f64| {
                (!conv.is_empty())
                    .then(|| conv.iter().map(|s| f(s)).sum::<f64>() / conv.len() as f64)
            };
            rows.push(NoiseRow {
                agent,
                sigma,
                episodes: sums.len(),
                converged: conv.len(),
                convergence_rate: conv.len() as f64 / sums.len().max(1) as f64,
                mean_iterations: mean(&|s| s.iterations as f64),
                mean_t_error_m: mean(&|s| s.t_error_m),
                mean_r_error_deg: mean(&|s| s.r_error_deg),
            });
        }
    }
    let f = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |x| format!("{x:.d$}"));
    let mut md = String::from(
        "# Actuation-noise sweep\n\nMeans over converged episodes; every (sigma, seed) cell is a full benchmark run.\n\n| agent | sigma | converged | rate | iterations | T. error (m) | R. error (deg) |\n| --- | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {}/{} | {:.2} | {} | {} | {} |\n",
            r.agent,
            r.sigma,
            r.converged,
            r.episodes,
            r.convergence_rate,
            f(r.mean_iterations, 1),
            f(r.mean_t_error_m, 4),
            f(r.mean_r_error_deg, 3)
        ));
    }
    std::fs::create_dir_all(&args.out).map_err(|e| CliError::io(&args.out, e))?;
    write_atomic(&args.out.join("noise.md"), md.as_bytes())?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &rows {
        w.serialize(r).map_err(|e| CliError::encode("the CSV", e))?;
    }
    let bytes = w.into_inner().map_err(|e| CliError::encode("the CSV", e))?;
    write_atomic(&args.out.join("noise.csv"), &bytes)?;
    let mut rate = Chart::new("CONVERGENCE RATE VS NOISE", "sigma", "rate");
    rate.y_range = Some((0.0, 1.0));
    let mut iters = Chart::new("MEAN ITERATIONS VS NOISE", "sigma", "iterations");
    for (k, label) in labels.iter().enumerate() {
        let sel: Vec<&NoiseRow> = rows.iter().filter(|r| &r.agent == label).collect();
        let rgb = PALETTE[k % PALETTE.len()];
        rate.series.push(Series {
            label: label.clone(),
            rgb,
            points: sel.iter().map(|r| (r.sigma, r.convergence_rate)).collect(),
            mark_ends: false,
        });
        iters.series.push(Series {
            label: label.clone(),
            rgb,
            points: sel
                .iter()
                .filter_map(|r| r.mean_iterations.map(|i| (r.sigma, i)))
                .collect(),
            mark_ends: false,
        });
    }
    let fig = crate::plot::grid(vec![figure(&rate), figure(&iters)], 2, 24.0);
    crate::plot::save_figure(&args.out.join("noise"), &fig)?;
    println!("{md}");
    Ok(())
}

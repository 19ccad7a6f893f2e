//! The sweep's report from every finished episode under its directory:
//! noise.md, noise.csv and noise.png with noise.svg beside it.

use std::collections::BTreeMap;
use std::path::Path;

use super::models::Model;
use crate::error::CliError;
use crate::plot::{
    Chart, ErrorBar, Legend, PALETTE, Series, TEXT_WIDTH_IN, figure, grid_with_legend, save_figure,
};
use crate::runner::{Summary, read_summary, write_atomic};
use crate::stats::{Interval, MeanCi, mean_ci_95, wilson_95};

/// One agent at one level of one model, pooling seeds and scenes.
pub struct Row {
    pub agent: String,
    pub model: Model,
    pub level: f64,
    pub episodes: usize,
    pub converged: usize,
    pub rate: Interval,
    pub iterations: Option<MeanCi>,
    pub t_error_m: Option<MeanCi>,
    pub r_error_deg: Option<MeanCi>,
}

impl Row {
    fn rate(&self) -> f64 {
        self.converged as f64 / self.episodes.max(1) as f64
    }
}

/// A row of noise.csv; `*_ci95*` are half-widths of the 95% t intervals.
#[derive(serde::Serialize)]
struct CsvRow<'a> {
    agent: &'a str,
    model: &'a str,
    level: f64,
    episodes: usize,
    converged: usize,
    convergence_rate: f64,
    rate_ci95_lo: f64,
    rate_ci95_hi: f64,
    mean_iterations: Option<f64>,
    iterations_ci95: Option<f64>,
    mean_t_error_m: Option<f64>,
    t_error_ci95_m: Option<f64>,
    mean_r_error_deg: Option<f64>,
    r_error_ci95_deg: Option<f64>,
}

fn read_dirs(dir: &Path) -> Vec<(String, std::path::PathBuf)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().is_dir())
        .map(|e| (e.file_name().to_string_lossy().to_string(), e.path()))
        .collect();
    v.sort();
    v
}

/// Every finished episode under `dir`, by model and level (pooling the
/// seeds), from `<model>-<level>/seed-<n>/runs/<agent>/<scene>/`.
fn collect(dir: &Path) -> BTreeMap<(Model, u64), (f64, Vec<Summary>)> {
    let mut cells: BTreeMap<(Model, u64), (f64, Vec<Summary>)> = BTreeMap::new();
    for (name, cell) in read_dirs(dir) {
        let Some((model, level)) = Model::parse_cell_name(&name) else {
            continue;
        };
        // Levels are >= 0, so their bits order them.
        let entry = cells
            .entry((model, level.to_bits()))
            .or_insert_with(|| (level, Vec::new()));
        for (seed_name, seed) in read_dirs(&cell) {
            if !seed_name.starts_with("seed-") {
                continue;
            }
            for (_, agent) in read_dirs(&seed.join("runs")) {
                for (_, scene) in read_dirs(&agent) {
                    entry.1.extend(read_summary(&scene));
                }
            }
        }
    }
    cells
}

/// The rows of every cell under `dir`: by model, level, then agent.
pub fn rows(dir: &Path) -> Vec<Row> {
    let mut rows = Vec::new();
    for ((model, _), (level, summaries)) in collect(dir) {
        let mut per_agent: BTreeMap<&str, Vec<&Summary>> = BTreeMap::new();
        for s in &summaries {
            per_agent.entry(s.agent.as_str()).or_default().push(s);
        }
        for (agent, sums) in per_agent {
            let conv: Vec<&&Summary> = sums.iter().filter(|s| s.converged).collect();
            let of = |f: &dyn Fn(&Summary) -> f64| {
                mean_ci_95(&conv.iter().map(|s| f(s)).collect::<Vec<f64>>())
            };
            let Some(rate) = wilson_95(conv.len(), sums.len()) else {
                continue;
            };
            rows.push(Row {
                agent: agent.to_string(),
                model,
                level,
                episodes: sums.len(),
                converged: conv.len(),
                rate,
                iterations: of(&|s| s.iterations as f64),
                t_error_m: of(&|s| s.t_error_m),
                r_error_deg: of(&|s| s.r_error_deg),
            });
        }
    }
    rows
}

fn with_ci(m: Option<MeanCi>, digits: usize) -> String {
    match m {
        None => "-".into(),
        Some(MeanCi {
            mean,
            half_width: Some(h),
        }) => format!("{mean:.digits$} ± {h:.digits$}"),
        Some(MeanCi { mean, .. }) => format!("{mean:.digits$}"),
    }
}

/// noise.md: one table per model.
pub fn markdown(rows: &[Row]) -> String {
    let mut md = String::from(
        "# Robustness sweep\n\n\
         Per agent, perturbation model and level, pooling seeds and scenes: the convergence \
         rate with its 95% Wilson score interval, and the mean iterations and final errors \
         over the converged episodes with the half-width of their 95% Student t interval \
         (`mean ± t_0.975,n-1 s / sqrt(n)`; no interval for a single episode). Every \
         (model, level, seed) cell is a full benchmark run under `<model>-<level>/seed-<n>/`; \
         the table covers every episode finished so far. Level 0 of every model is the \
         unperturbed episode; `image` runs with the image-only pipeline (DIS flow, flow \
         depth), the others with the configuration's.\n",
    );
    for model in Model::ALL {
        let sel: Vec<&Row> = rows.iter().filter(|r| r.model == model).collect();
        if sel.is_empty() {
            continue;
        }
        md.push_str(&format!(
            "\n## {} (level: {})\n\n\
             | level | agent | converged | rate [95% CI] | iterations | T. error (m) | R. error (deg) |\n\
             | --- | --- | --- | --- | --- | --- | --- |\n",
            model.name(),
            model.level_meaning()
        ));
        for r in sel {
            md.push_str(&format!(
                "| {} | {} | {}/{} | {:.2} [{:.2}, {:.2}] | {} | {} | {} |\n",
                r.level,
                r.agent,
                r.converged,
                r.episodes,
                r.rate(),
                r.rate.lo,
                r.rate.hi,
                with_ci(r.iterations, 1),
                with_ci(r.t_error_m, 4),
                with_ci(r.r_error_deg, 3)
            ));
        }
    }
    md
}

fn csv_bytes(rows: &[Row]) -> Result<Vec<u8>, CliError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let mean = |m: Option<MeanCi>| m.map(|m| m.mean);
    let half = |m: Option<MeanCi>| m.and_then(|m| m.half_width);
    for r in rows {
        w.serialize(CsvRow {
            agent: &r.agent,
            model: r.model.name(),
            level: r.level,
            episodes: r.episodes,
            converged: r.converged,
            convergence_rate: r.rate(),
            rate_ci95_lo: r.rate.lo,
            rate_ci95_hi: r.rate.hi,
            mean_iterations: mean(r.iterations),
            iterations_ci95: half(r.iterations),
            mean_t_error_m: mean(r.t_error_m),
            t_error_ci95_m: half(r.t_error_m),
            mean_r_error_deg: mean(r.r_error_deg),
            r_error_ci95_deg: half(r.r_error_deg),
        })
        .map_err(|e| CliError::encode("noise.csv", e))?;
    }
    w.into_inner().map_err(|e| CliError::encode("noise.csv", e))
}

/// One panel: the convergence rate of every agent against the level, with
/// its Wilson interval. A model other than `image` without a level 0 of its
/// own starts from another's (all are the same unperturbed episode).
fn panel(model: Model, rows: &[Row], agents: &[&str]) -> Chart {
    let mut chart = Chart::new(model.name(), model.axis_label(), "convergence rate");
    // Three panels across a two-column paper's text.
    chart.set_size_in(TEXT_WIDTH_IN / 3.0, 1.9);
    chart.y_range = Some((0.0, 1.0));
    // One legend for all panels, beside them.
    chart.legend = Legend::Hidden;
    let borrow_baseline = model != Model::Image;
    let levels: Vec<f64> = rows
        .iter()
        .filter(|r| r.model == model)
        .map(|r| r.level)
        .collect();
    let lo = levels.iter().copied().fold(0.0, f64::min);
    let hi = levels.iter().copied().fold(0.0, f64::max);
    // Unlabelled, undrawn points: the axis starts at level 0 whatever was
    // run, and leaves room right of the strongest level's bars.
    for x in [0.0, hi + 0.05 * (hi - lo)] {
        chart.series.push(Series {
            label: String::new(),
            rgb: [255; 3],
            points: vec![(x, 0.0)],
            mark_ends: false,
        });
    }
    // Side by side, so that the bars of agents at one level do not overlap.
    let step = 0.012 * (hi - lo).max(1e-9);
    for (k, agent) in agents.iter().enumerate() {
        let mut sel: Vec<&Row> = rows
            .iter()
            .filter(|r| r.model == model && r.agent == *agent)
            .collect();
        if sel.is_empty() {
            continue;
        }
        if borrow_baseline
            && !sel.iter().any(|r| r.level == 0.0)
            && let Some(base) = rows
                .iter()
                .find(|r| r.model != Model::Image && r.level == 0.0 && r.agent == *agent)
        {
            sel.insert(0, base);
        }
        let rgb = PALETTE[k % PALETTE.len()];
        let dx = step * (k as f64 - (agents.len() as f64 - 1.0) / 2.0);
        chart.series.push(Series {
            label: (*agent).to_string(),
            rgb,
            points: sel.iter().map(|r| (r.level + dx, r.rate())).collect(),
            mark_ends: false,
        });
        chart.error_bars.extend(sel.iter().map(|r| ErrorBar {
            x: r.level + dx,
            lo: r.rate.lo,
            hi: r.rate.hi,
            rgb,
        }));
        // A bar of no length is a dash: it marks the rate itself, which a
        // single level's series would not show.
        chart.error_bars.extend(sel.iter().map(|r| ErrorBar {
            x: r.level + dx,
            lo: r.rate(),
            hi: r.rate(),
            rgb,
        }));
    }
    chart
}

/// What [`write`] wrote and found.
pub struct StudyReport {
    /// noise.md.
    pub markdown: String,
    /// Finished episodes.
    pub episodes: usize,
    /// Episodes of the cells' configurations not finished, as
    /// `<model>-<level>/seed-<n>: <agent> on <scene>`.
    pub missing: Vec<String>,
}

/// True if `dir` holds a robustness study (cells `<model>-<level>/`) rather
/// than one benchmark run (`runs/`).
pub fn is_study(dir: &Path) -> bool {
    !dir.join("runs").is_dir()
        && read_dirs(dir)
            .iter()
            .any(|(name, _)| Model::parse_cell_name(name).is_some())
}

/// The episodes listed in the cells' `config.toml` files and not finished.
fn missing(dir: &Path) -> Result<Vec<String>, CliError> {
    let mut v = Vec::new();
    for (name, cell) in read_dirs(dir) {
        if Model::parse_cell_name(&name).is_none() {
            continue;
        }
        for (seed_name, seed) in read_dirs(&cell) {
            if !seed_name.starts_with("seed-") {
                continue;
            }
            for (agent, scene) in crate::merge::missing_episodes(&seed)?.unwrap_or_default() {
                v.push(format!("{name}/{seed_name}: {agent} on {scene}"));
            }
        }
    }
    Ok(v)
}

/// Write noise.md, noise.csv, noise.png and noise.svg into `dir` from every
/// finished episode under it.
pub fn write(dir: &Path) -> Result<StudyReport, CliError> {
    let rows = rows(dir);
    std::fs::create_dir_all(dir).map_err(|e| CliError::io(dir, e))?;
    let md = markdown(&rows);
    write_atomic(&dir.join("noise.md"), md.as_bytes())?;
    write_atomic(&dir.join("noise.csv"), &csv_bytes(&rows)?)?;
    let mut agents: Vec<&str> = rows.iter().map(|r| r.agent.as_str()).collect();
    agents.sort_unstable();
    agents.dedup();
    let charts: Vec<Chart> = Model::ALL
        .into_iter()
        .filter(|m| rows.iter().any(|r| r.model == *m))
        .map(|m| panel(m, &rows, &agents))
        .collect();
    let entries = charts.iter().flat_map(Chart::legend_entries).fold(
        Vec::new(),
        |mut v: Vec<crate::plot::Entry>, e| {
            if !v.iter().any(|x| x.label == e.label) {
                v.push(e);
            }
            v
        },
    );
    let panels: Vec<_> = charts.iter().map(figure).collect();
    let gap = 0.1 * crate::plot::DPI;
    let fig = grid_with_legend(panels, 3, gap, entries);
    save_figure(&dir.join("noise"), &fig)?;
    Ok(StudyReport {
        episodes: rows.iter().map(|r| r.episodes).sum(),
        missing: missing(dir)?,
        markdown: md,
    })
}

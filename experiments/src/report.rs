//! Tables and figures of a finished benchmark run.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use mpcvs_env::io::{abs_diff, flow_to_color, load_png};
use mpcvs_env::{Intrinsics, Renderer, RgbImage, exact_flow};

use mpcvs_scenes::builtin;

use crate::error::CliError;
use crate::paper;
use crate::plot::{
    self, Chart, DPI, Figure, Legend, PALETTE, Series, TEXT_WIDTH_IN, grid_with_legend, image_panel,
};
use crate::resolve::resolve;
use crate::runner::{StepRecord, Summary, read_summary, write_atomic};

/// Thumbnails in image grids are downsampled to at most this width.
const THUMB_MAX_WIDTH_PX: u32 = 160;

/// Everything recorded for one approach label, in scene order.
struct AgentRuns {
    summaries: Vec<Summary>,
    steps: Vec<Vec<StepRecord>>,
    /// The episodes' directories.
    dirs: Vec<PathBuf>,
}

fn load_steps(dir: &Path) -> Vec<StepRecord> {
    let Ok(mut r) = csv::Reader::from_path(dir.join("steps.csv")) else {
        return Vec::new();
    };
    r.deserialize().filter_map(Result::ok).collect()
}

fn sorted_subdirs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    v.sort();
    v
}

/// Built-in scenes in the suite's order, then the rest by name.
fn scene_order(name: &str) -> (usize, String) {
    let suite = builtin::suite();
    let pos = suite
        .iter()
        .position(|s| s.name == name)
        .unwrap_or(suite.len());
    (pos, name.to_string())
}

/// Every finished episode under `out/runs/<label>/<scene>/`.
fn collect(out: &Path) -> BTreeMap<String, AgentRuns> {
    let mut runs = BTreeMap::new();
    for label_dir in sorted_subdirs(&out.join("runs")) {
        let mut found: Vec<(Summary, PathBuf)> = sorted_subdirs(&label_dir)
            .into_iter()
            .filter_map(|d| read_summary(&d).map(|s| (s, d)))
            .collect();
        if found.is_empty() {
            continue;
        }
        found.sort_by_key(|(s, _)| scene_order(&s.scene));
        let label = label_dir
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let steps = found.iter().map(|(_, d)| load_steps(d)).collect();
        let (summaries, dirs) = found.into_iter().unzip();
        runs.insert(
            label,
            AgentRuns {
                summaries,
                steps,
                dirs,
            },
        );
    }
    runs
}

/// One scene of the report: its name, where it came from, its camera.
struct SceneRef {
    name: String,
    source: String,
    intrinsics: Option<Intrinsics>,
}

fn scenes_of(runs: &BTreeMap<String, AgentRuns>) -> Vec<SceneRef> {
    let mut scenes: BTreeMap<(usize, String), SceneRef> = BTreeMap::new();
    for s in runs.values().flat_map(|r| r.summaries.iter()) {
        scenes
            .entry(scene_order(&s.scene))
            .or_insert_with(|| SceneRef {
                name: s.scene.clone(),
                source: if s.scene_source.is_empty() {
                    s.scene.clone()
                } else {
                    s.scene_source.clone()
                },
                intrinsics: s.intrinsics,
            });
    }
    scenes.into_values().collect()
}

/// The value every run shares, or `mixed`.
fn common(values: impl Iterator<Item = String>) -> String {
    let mut v: Vec<String> = values.collect();
    v.sort();
    v.dedup();
    match v.as_slice() {
        [] => "-".into(),
        [one] if one.is_empty() => "-".into(),
        [one] => one.clone(),
        _ => "mixed".into(),
    }
}

fn mean(v: impl Iterator<Item = f64>) -> Option<f64> {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (n > 0).then(|| s / n as f64)
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.digits$}"))
}

/// One row of `table.csv`.
#[derive(serde::Serialize)]
struct TableRow {
    approach: String,
    /// Whose settings: `paper`, `mpcvs`, `python`.
    settings: String,
    converged: usize,
    episodes: usize,
    t_error_m: Option<f64>,
    r_error_deg: Option<f64>,
    traj_length_m: Option<f64>,
    iterations: Option<f64>,
    ms_per_iter_controller: Option<f64>,
    ms_per_iter_total: Option<f64>,
    flow: String,
    depth: String,
    noise_sigma: String,
    size_px: String,
}

/// What a report covers.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportSummary {
    /// Approach labels, in table order.
    pub approaches: Vec<String>,
    /// Scenes, in table order.
    pub scenes: Vec<String>,
    /// Finished episodes.
    pub episodes: usize,
    /// Episodes of the directory's `config.toml` not finished, as
    /// `(approach, scene)` (empty without a configuration file).
    pub missing: Vec<(String, String)>,
}

/// Write `table.md`, `table.csv`, `timing.md`, `timing.csv` and the
/// figures into `out` from every
/// finished episode under `out/runs/<label>/<scene>/`, whichever command or
/// language ran it. An error if there is none.
pub fn write_reports(out: &Path) -> Result<ReportSummary, CliError> {
    let runs = collect(out);
    if runs.is_empty() {
        return Err(CliError::Usage(format!(
            "{} holds no finished episode (runs/<approach>/<scene>/summary.json)",
            out.join("runs").display()
        )));
    }
    let scenes = scenes_of(&runs);
    let missing = crate::merge::missing_episodes(out)?;
    let machines = crate::merge::mixed_machines(
        runs.iter()
            .map(|(label, r)| (label.as_str(), &r.summaries[..])),
    );
    let notes = crate::merge::notes_markdown(missing.as_deref(), &machines);
    write_table(out, &runs, &notes)?;
    crate::timing::write_timing(
        out,
        runs.iter()
            .map(|(label, r)| (label.as_str(), &r.summaries[..])),
    )?;
    write_error_plot(out, &runs, &scenes)?;
    write_trajectories(out, &runs, &scenes)?;
    write_image_grids(out, &runs, &scenes)?;
    Ok(ReportSummary {
        approaches: runs.keys().cloned().collect(),
        scenes: scenes.into_iter().map(|s| s.name).collect(),
        episodes: runs.values().map(|r| r.summaries.len()).sum(),
        missing: missing.unwrap_or_default(),
    })
}

fn size_of(s: &Summary) -> String {
    s.intrinsics
        .map(|k| format!("{}x{}", k.width, k.height))
        .unwrap_or_default()
}

/// `notes` (Markdown) follow the main table: missing episodes, mixed machines.
fn write_table(
    out: &Path,
    runs: &BTreeMap<String, AgentRuns>,
    notes: &str,
) -> Result<(), CliError> {
    let any: Vec<&Summary> = runs.values().flat_map(|r| r.summaries.iter()).collect();
    let mut per_scene_init: BTreeMap<String, (f64, f64, usize)> = BTreeMap::new();
    for s in &any {
        per_scene_init.insert(
            s.scene.clone(),
            (s.init_t_error_m, s.init_r_error_deg, s.lower_bound_steps),
        );
    }
    let init_t = mean(per_scene_init.values().map(|v| v.0));
    let init_r = mean(per_scene_init.values().map(|v| v.1));
    let bound = mean(per_scene_init.values().map(|v| v.2 as f64));
    let mut rows = Vec::new();
    for (label, r) in runs {
        let conv: Vec<&Summary> = r.summaries.iter().filter(|s| s.converged).collect();
        rows.push(TableRow {
            approach: label.clone(),
            settings: common(r.summaries.iter().map(|s| s.origin.clone())),
            converged: conv.len(),
            episodes: r.summaries.len(),
            t_error_m: mean(conv.iter().map(|s| s.t_error_m)),
            r_error_deg: mean(conv.iter().map(|s| s.r_error_deg)),
            traj_length_m: mean(conv.iter().map(|s| s.traj_length_m)),
            iterations: mean(conv.iter().map(|s| s.iterations as f64)),
            ms_per_iter_controller: mean(r.summaries.iter().map(|s| s.ms_per_iter_controller)),
            ms_per_iter_total: mean(r.summaries.iter().map(|s| s.ms_per_iter_total)),
            flow: common(r.summaries.iter().map(|s| s.flow.clone())),
            depth: common(r.summaries.iter().map(|s| s.depth.clone())),
            noise_sigma: common(r.summaries.iter().map(|s| s.noise_sigma.to_string())),
            size_px: common(r.summaries.iter().map(size_of)),
        });
    }
    let header = |f: &dyn Fn(&TableRow) -> String| common(rows.iter().map(f));
    let (flow, depth, noise, size) = (
        header(&|r| r.flow.clone()),
        header(&|r| r.depth.clone()),
        header(&|r| r.noise_sigma.clone()),
        header(&|r| r.size_px.clone()),
    );
    let mut md = String::new();
    md.push_str(&format!(
        "# Benchmark: {} scenes, flow `{flow}`, depth `{depth}`, noise sigma {noise}, {size} px\n\n",
        per_scene_init.len(),
    ));
    if [&flow, &depth, &noise, &size].iter().any(|v| *v == "mixed") {
        md.push_str("The approaches ran with different settings: `table.csv` lists each one's flow, depth, noise and image size.\n\n");
    }
    md.push_str("Errors, trajectory length and iterations are means over the converged episodes only; times are means over all episodes. `settings`: `paper` rows run with the paper's settings (or the original code's where the paper is silent; `presets/paper.toml` gives the source of each), `mpcvs` rows with this toolkit's, tuned on training scenes (`docs/tuning.md`).\n\n");
    md.push_str("| approach | settings | converged | T. error (m) | R. error (deg) | traj. length (m) | iterations | controller ms/iter | total ms/iter |\n");
    md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n");
    md.push_str(&format!(
        "| initial pose error | - | - | {} | {} | - | - | - | - |\n",
        fmt(init_t, 4),
        fmt(init_r, 4)
    ));
    md.push_str(&format!(
        "| lower bound (actuator limits) | - | - | - | - | - | {} | - | - |\n",
        fmt(bound, 1)
    ));
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {}/{} | {} | {} | {} | {} | {} | {} |\n",
            r.approach,
            r.settings,
            r.converged,
            r.episodes,
            fmt(r.t_error_m, 4),
            fmt(r.r_error_deg, 4),
            fmt(r.traj_length_m, 3),
            fmt(r.iterations, 1),
            fmt(r.ms_per_iter_controller, 2),
            fmt(r.ms_per_iter_total, 2)
        ));
    }
    md.push_str(notes);
    let measured = |label: &str| {
        let r = rows.iter().find(|r| r.approach == label)?;
        let by_scene = runs.get(label)?.summaries.iter().filter(|s| s.converged);
        Some(paper::Measured {
            converged: r.converged,
            episodes: r.episodes,
            t_error_m: r.t_error_m,
            r_error_deg: r.r_error_deg,
            traj_length_m: r.traj_length_m,
            iterations: r.iterations,
            iterations_by_scene: by_scene.map(|s| (s.scene.clone(), s.iterations)).collect(),
        })
    };
    let comparison = paper::comparison(&measured);
    if let Some(c) = &comparison {
        md.push_str(&paper::markdown(c, &measured));
    }
    // Per-scene iterations, with the per-episode references.
    md.push_str("\n## Iterations per scene (`-` = did not converge: reason in runs/)\n\n| scene | init (m, deg) | lower bound |");
    for label in runs.keys() {
        md.push_str(&format!(" {label} |"));
    }
    md.push_str("\n| --- | --- | --- |");
    for _ in runs.keys() {
        md.push_str(" --- |");
    }
    md.push('\n');
    for (scene, (t, r, b)) in &per_scene_init {
        md.push_str(&format!("| {scene} | {t:.3}, {r:.2} | {b} |"));
        for run in runs.values() {
            let cell =
                run.summaries
                    .iter()
                    .find(|s| &s.scene == scene)
                    .map_or("".to_string(), |s| {
                        if s.converged {
                            format!(
                                "{} ({:.3} m, {:.2} deg)",
                                s.iterations, s.t_error_m, s.r_error_deg
                            )
                        } else {
                            format!("- ({})", s.reason.split(':').next().unwrap_or(""))
                        }
                    });
            md.push_str(&format!(" {cell} |"));
        }
        md.push('\n');
    }
    write_atomic(&out.join("table.md"), md.as_bytes())?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in &rows {
        w.serialize(r)
            .map_err(|e| CliError::encode("the table", e))?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| CliError::encode("the table", e))?;
    write_atomic(&out.join("table.csv"), &bytes)?;
    let path = out.join("paper_vs_mpcvs.csv");
    match comparison {
        Some(rows) => {
            let mut w = csv::Writer::from_writer(Vec::new());
            for r in &rows {
                w.serialize(r)
                    .map_err(|e| CliError::encode("the comparison", e))?;
            }
            let bytes = w
                .into_inner()
                .map_err(|e| CliError::encode("the comparison", e))?;
            write_atomic(&path, &bytes)
        }
        // A stale comparison from another report would mislead.
        None if path.exists() => std::fs::remove_file(&path).map_err(|e| CliError::io(&path, e)),
        None => Ok(()),
    }
}

/// Gap between the panels of a figure, pixels at [`DPI`].
const PANEL_GAP_PX: f64 = 0.08 * DPI;

/// A chart sized as one of `columns` panels across the paper's text width.
fn panel(title: &str, x_label: &str, y_label: &str, columns: usize, aspect: f64) -> Chart {
    let mut c = Chart::new(title, x_label, y_label);
    let w = (TEXT_WIDTH_IN - (columns - 1) as f64 * PANEL_GAP_PX / DPI) / columns as f64;
    c.set_size_in(w, w * aspect);
    // The grid shares one legend.
    c.legend = Legend::Hidden;
    c
}

/// `<name>.png` and `<name>.svg` in `out`.
fn save(out: &Path, name: &str, fig: &Figure) -> Result<(), CliError> {
    plot::save_figure(&out.join(name), fig)
}

fn write_error_plot(
    out: &Path,
    runs: &BTreeMap<String, AgentRuns>,
    scenes: &[SceneRef],
) -> Result<(), CliError> {
    const COLUMNS: usize = 3;
    let mut panels = Vec::new();
    let mut mean_chart = panel(
        "mean over scenes",
        "iteration",
        "photometric error",
        COLUMNS,
        0.75,
    );
    mean_chart.log_y = true;
    for (k, (label, r)) in runs.iter().enumerate() {
        let longest = r.steps.iter().map(Vec::len).max().unwrap_or(0);
        let points: Vec<(f64, f64)> = (0..longest)
            .map(|i| {
                // Finished episodes keep their final error.
                let vals = r
                    .steps
                    .iter()
                    .filter_map(|s| s.get(i.min(s.len().saturating_sub(1))));
                let m = mean(vals.map(|s| s.photometric_error)).unwrap_or(f64::NAN);
                ((i + 1) as f64, m)
            })
            .collect();
        mean_chart.series.push(Series {
            label: label.clone(),
            rgb: PALETTE[k % PALETTE.len()],
            points,
            mark_ends: false,
        });
    }
    let entries = mean_chart.legend_entries();
    panels.push(plot::figure(&mean_chart));
    for scene in scenes {
        let name = &scene.name;
        let mut chart = panel(name, "iteration", "photometric error", COLUMNS, 0.75);
        chart.log_y = true;
        for (k, (label, r)) in runs.iter().enumerate() {
            if let Some(i) = r.summaries.iter().position(|s| &s.scene == name) {
                chart.series.push(Series {
                    label: label.clone(),
                    rgb: PALETTE[k % PALETTE.len()],
                    points: r.steps[i]
                        .iter()
                        .map(|s| (s.step as f64, s.photometric_error))
                        .collect(),
                    mark_ends: false,
                });
            }
        }
        panels.push(plot::figure(&chart));
    }
    let fig = grid_with_legend(panels, COLUMNS, PANEL_GAP_PX, entries);
    save(out, "photometric_error", &fig)
}

fn write_trajectories(
    out: &Path,
    runs: &BTreeMap<String, AgentRuns>,
    scenes: &[SceneRef],
) -> Result<(), CliError> {
    const COLUMNS: usize = 4;
    let mut panels = Vec::new();
    let mut entries = Vec::new();
    for scene in scenes {
        let name = &scene.name;
        for (view, (ax, ay)) in [
            ("from above", ("x (m)", "y (m)")),
            ("from the side", ("x (m)", "z (m)")),
        ] {
            // The y axis (y or z) tells the view; the title keeps to the
            // scene so that it fits a quarter of the page.
            let mut chart = panel(name, ax, ay, COLUMNS, 0.9);
            chart.equal_axes = true;
            for (k, (label, r)) in runs.iter().enumerate() {
                if let Some(i) = r.summaries.iter().position(|s| &s.scene == name) {
                    let pts = r.steps[i]
                        .iter()
                        .map(|s| (s.x_m, if view == "from above" { s.y_m } else { s.z_m }))
                        .collect();
                    chart.series.push(Series {
                        label: label.clone(),
                        rgb: PALETTE[k % PALETTE.len()],
                        points: pts,
                        mark_ends: true,
                    });
                }
            }
            let mine = chart.legend_entries();
            if mine.len() > entries.len() {
                entries = mine;
            }
            panels.push(plot::figure(&chart));
        }
    }
    let fig = grid_with_legend(panels, COLUMNS, PANEL_GAP_PX, entries);
    save(out, "trajectories", &fig)
}

/// Box-filter an image down to at most `max_w` wide.
pub fn thumbnail(img: &RgbImage, max_w: u32) -> RgbImage {
    let f = img.width.div_ceil(max_w.max(1)).max(1);
    let (w, h) = (img.width / f, img.height / f);
    let mut t = RgbImage::new(w.max(1), h.max(1));
    for y in 0..h as usize {
        for x in 0..w as usize {
            for c in 0..3 {
                let mut s = 0u32;
                for dy in 0..f as usize {
                    for dx in 0..f as usize {
                        s += u32::from(
                            img.rgb[((y * f as usize + dy) * img.width as usize
                                + x * f as usize
                                + dx)
                                * 3
                                + c],
                        );
                    }
                }
                t.rgb[(y * w as usize + x) * 3 + c] = (s / (f * f)) as u8;
            }
        }
    }
    t
}

/// `final_error_grid.png` and `flow_examples.png` in one pass: each scene is
/// resolved and its textures baked once, and its goal view rendered once. A
/// scene that no longer resolves (an episode file moved away) gets blank
/// cells and a warning, not an error: the table does not need it.
fn write_image_grids(
    out: &Path,
    runs: &BTreeMap<String, AgentRuns>,
    scenes: &[SceneRef],
) -> Result<(), CliError> {
    let mut final_cells = Vec::new();
    let mut flow_cells = Vec::new();
    let blank = || RgbImage::new(1, 1);
    for scene in scenes {
        let k = scene.intrinsics.unwrap_or_default();
        let views = resolve(&scene.source, &k).and_then(|r| {
            let renderer = Renderer::new(&r.scene)?;
            let k = r.intrinsics;
            let a = renderer.render(&r.poses.world_from_initial, &k);
            let b = renderer.render(&r.poses.world_from_goal, &k);
            let flow = exact_flow(
                &a.depth,
                &r.poses.world_from_initial,
                &b.depth,
                &r.poses.world_from_goal,
                &k,
            )?;
            Ok((a, b, flow))
        });
        let (a, b, flow) = match views {
            Ok(v) => v,
            Err(e) => {
                eprintln!("mpcvs: warning: no images of `{}`: {e}", scene.name);
                final_cells.extend((0..=runs.len()).map(|_| blank()));
                flow_cells.extend((0..3).map(|_| blank()));
                continue;
            }
        };
        final_cells.push(thumbnail(&b.rgb, THUMB_MAX_WIDTH_PX));
        for r in runs.values() {
            let final_png = r
                .summaries
                .iter()
                .position(|s| s.scene == scene.name)
                .and_then(|i| load_png(&r.dirs[i].join("final.png")).ok());
            let cell = final_png
                .and_then(|img| abs_diff(&img, &b.rgb).ok())
                .map_or_else(blank, |d| thumbnail(&d, THUMB_MAX_WIDTH_PX));
            final_cells.push(cell);
        }
        flow_cells.push(thumbnail(&a.rgb, THUMB_MAX_WIDTH_PX * 2));
        flow_cells.push(thumbnail(&b.rgb, THUMB_MAX_WIDTH_PX * 2));
        flow_cells.push(thumbnail(
            &flow_to_color(&flow, None),
            THUMB_MAX_WIDTH_PX * 2,
        ));
    }
    let rows: Vec<String> = scenes.iter().map(|s| s.name.clone()).collect();
    let columns = runs.len() + 1;
    let headers: Vec<String> = std::iter::once("goal".to_string())
        .chain(runs.keys().cloned())
        .collect();
    let fig = image_panel(
        &final_cells,
        columns,
        cell_width(columns, f64::from(THUMB_MAX_WIDTH_PX)),
        &headers,
        true,
        &rows,
        DPI,
    );
    save(out, "final_error_grid", &fig)?;
    let headers = ["initial view", "goal view", "flow, initial to goal"].map(String::from);
    let fig = image_panel(
        &flow_cells,
        3,
        cell_width(3, f64::from(THUMB_MAX_WIDTH_PX * 2)),
        &headers,
        false,
        &rows,
        DPI,
    );
    save(out, "flow_examples", &fig)
}

/// The width of each of `columns` image cells: the thumbnails' own, or
/// less so that the row (and its scene names) fits the text width.
fn cell_width(columns: usize, thumb_px: f64) -> f64 {
    let labels_px = 0.25 * TEXT_WIDTH_IN * DPI;
    ((TEXT_WIDTH_IN * DPI - labels_px) / columns.max(1) as f64).min(thumb_px)
}

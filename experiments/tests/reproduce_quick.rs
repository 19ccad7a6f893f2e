//! `reproduce --quick`: every output exists and parses; an interrupted run
//! resumes without losing or redoing episodes; `--jobs 1` and `--jobs 2` give
//! the same numbers except timings.

mod common;
use common::table_without_timings;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::SystemTime;

fn mpcvs(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_mpcvs"))
        .args(args)
        .output()
        .expect("run mpcvs");
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mpcvs-repro-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn summaries(dir: &Path) -> Vec<(PathBuf, SystemTime)> {
    let mut v = Vec::new();
    let runs = dir.join("runs");
    for agent in std::fs::read_dir(&runs).into_iter().flatten().flatten() {
        for scene in std::fs::read_dir(agent.path())
            .into_iter()
            .flatten()
            .flatten()
        {
            let s = scene.path().join("summary.json");
            if let Ok(m) = std::fs::metadata(&s) {
                v.push((s, m.modified().unwrap()));
            }
        }
    }
    v.sort();
    v
}

/// The figure's SVG is beside its PNG, parses, spans the same pixels and
/// draws its text with glyph outlines it defines.
fn assert_svg_beside(png: &Path, width_px: u32) {
    let path = png.with_extension("svg");
    let svg = std::fs::read_to_string(&path).expect("an SVG beside the PNG");
    let doc = roxmltree::Document::parse(&svg).expect("well-formed XML");
    let view_box = doc.root_element().attribute("viewBox").unwrap_or("");
    assert!(
        view_box.starts_with(&format!("0 0 {width_px} ")),
        "{}: viewBox {view_box}",
        path.display()
    );
    let glyphs = doc
        .descendants()
        .filter(|n| n.has_tag_name("path") && n.attribute("id").is_some())
        .count();
    assert!(glyphs > 5, "{}: {glyphs} glyphs defined", path.display());
}

#[test]
fn quick_reproduce_writes_everything_and_resumes() {
    let dir = temp_dir("resume");
    let d = dir.to_str().unwrap();
    // "Killed" after 5 episodes: they are finished and kept.
    mpcvs(&[
        "reproduce",
        "--quick",
        "--out",
        d,
        "--no-progress",
        "--stop-after",
        "5",
    ]);
    let first = summaries(&dir);
    assert_eq!(first.len(), 5);
    // An episode killed before its summary was written is rerun, not trusted.
    let (unfinished, _) = &first[0];
    std::fs::remove_file(unfinished).unwrap();
    mpcvs(&["reproduce", "--quick", "--out", d, "--no-progress"]);
    let second = summaries(&dir);
    assert!(second.len() > first.len(), "the rest ran");
    assert!(
        second.iter().any(|(p, _)| p == unfinished),
        "the unfinished episode reran"
    );
    for (path, t) in &first[1..] {
        let again = second.iter().find(|(p, _)| p == path).expect("kept");
        assert_eq!(&again.1, t, "{} was not redone", path.display());
    }
    for f in [
        "table.md",
        "table.csv",
        "config.toml",
        "photometric_error.png",
        "trajectories.png",
        "final_error_grid.png",
        "flow_examples.png",
    ] {
        assert!(dir.join(f).exists(), "{f}");
    }
    for png in [
        "photometric_error.png",
        "trajectories.png",
        "final_error_grid.png",
        "flow_examples.png",
    ] {
        let img = mpcvs_env::io::load_png(&dir.join(png)).unwrap();
        assert!(img.width > 100 && img.height > 50, "{png}");
        assert_svg_beside(&dir.join(png), img.width);
    }
    let config = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(config.parse::<toml::Table>().is_ok());
    let rows = table_without_timings(&dir);
    assert!(rows.len() >= 5, "one row per agent");
    for (path, _) in &second {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        for key in [
            "agent",
            "scene",
            "converged",
            "reason",
            "iterations",
            "t_error_m",
            "r_error_deg",
            "traj_length_m",
            "ms_per_iter_controller",
            "ms_per_iter_total",
        ] {
            assert!(s.get(key).is_some(), "{}: {key}", path.display());
        }
        let steps = path.with_file_name("steps.csv");
        let n = csv::Reader::from_path(&steps).unwrap().records().count();
        assert_eq!(n as u64, s["iterations"].as_u64().unwrap());
    }
    // `report` rebuilds the same table from the runs alone.
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    std::fs::remove_file(dir.join("table.md")).unwrap();
    let out = mpcvs(&["report", "--out", d]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("table.md"));
    assert_eq!(
        std::fs::read_to_string(dir.join("table.md")).unwrap(),
        table
    );
    // Another configuration into the same directory is refused.
    let out = Command::new(env!("CARGO_BIN_EXE_mpcvs"))
        .args([
            "reproduce",
            "--quick",
            "--out",
            d,
            "--no-progress",
            "--noise",
            "0.1",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn jobs_do_not_change_the_numbers() {
    let a = temp_dir("jobs1");
    let b = temp_dir("jobs2");
    mpcvs(&[
        "reproduce",
        "--quick",
        "--out",
        a.to_str().unwrap(),
        "--no-progress",
        "--jobs",
        "1",
    ]);
    mpcvs(&[
        "reproduce",
        "--quick",
        "--out",
        b.to_str().unwrap(),
        "--no-progress",
        "--jobs",
        "2",
    ]);
    assert_eq!(table_without_timings(&a), table_without_timings(&b));
    for ((pa, _), (pb, _)) in summaries(&a).iter().zip(summaries(&b).iter()) {
        let strip = |p: &Path| {
            let mut v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
            if let Some(map) = v.as_object_mut() {
                // Times and where/when the episode ran differ by nature.
                map.retain(|key, _| !key.contains("ms_per_iter") && key != "provenance");
            }
            v
        };
        assert_eq!(strip(pa), strip(pb));
    }
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

#[test]
fn quick_noise_sweep_writes_its_table_and_plot() {
    let dir = temp_dir("noise");
    let d = dir.to_str().unwrap();
    let common = [
        "--quick",
        "--seeds",
        "1",
        "--agents",
        "dfvs",
        "--no-progress",
        "--out",
        d,
    ];
    // `--sigmas` is `--model iid --levels`.
    let mut args = vec!["noise-sweep", "--sigmas", "0,0.1"];
    args.extend(common);
    mpcvs(&args);
    assert!(dir.join("iid-0.1/seed-0/runs/dfvs").is_dir());
    // Two more models into the same directory: the report covers all three.
    let mut args = vec![
        "noise-sweep",
        "--model",
        "latency",
        "--levels",
        "2",
        "--model",
        "image",
        "--levels",
        "10",
    ];
    args.extend(common);
    let out = mpcvs(&args);
    let md = std::fs::read_to_string(dir.join("noise.md")).unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), md.trim());
    for section in ["## iid (", "## latency (", "## image ("] {
        assert!(md.contains(section), "{section}: {md}");
    }
    assert!(md.contains("| 0.1 | dfvs | "), "{md}");
    assert!(md.contains("95% Wilson score interval"));
    let mut r = csv::Reader::from_path(dir.join("noise.csv")).unwrap();
    let headers = r.headers().unwrap().clone();
    for h in [
        "model",
        "level",
        "rate_ci95_lo",
        "rate_ci95_hi",
        "iterations_ci95",
    ] {
        assert!(headers.iter().any(|x| x == h), "{h}");
    }
    let rows: Vec<_> = r.records().map(|x| x.unwrap()).collect();
    assert_eq!(rows.len(), 4, "one row per agent, model and level");
    for row in &rows {
        assert_eq!(&row[3], "2", "two scenes per cell: {row:?}");
    }
    // The image cell perceives from the images alone.
    let config = std::fs::read_to_string(dir.join("image-10/seed-0/config.toml")).unwrap();
    assert!(config.contains("flow = \"dis\""), "{config}");
    assert!(config.contains("image_noise_std_grey = 10.0"), "{config}");
    // An unperturbed cell's configuration lists no perturbation.
    let config = std::fs::read_to_string(dir.join("iid-0/seed-0/config.toml")).unwrap();
    assert!(!config.contains("perturb"), "{config}");
    // Three panels side by side.
    let png = mpcvs_env::io::load_png(&dir.join("noise.png")).unwrap();
    assert!(png.width > 1000, "{}", png.width);
    assert_svg_beside(&dir.join("noise.png"), png.width);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn paper_preset_runs_the_paper_rows_and_compares_them_with_table_1() {
    let dir = temp_dir("paper");
    let d = dir.to_str().unwrap();
    mpcvs(&[
        "reproduce",
        "--quick",
        "--preset",
        "paper",
        "--out",
        d,
        "--no-progress",
    ]);
    let mut labels: Vec<String> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    labels.sort();
    assert_eq!(
        labels,
        [
            "cem-mpc-paper",
            "dfvs-paper",
            "mpc-lstm-paper",
            "mpc-mlp-paper"
        ]
    );
    let table = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(
        table
            .lines()
            .any(|l| l.starts_with("| mpc-lstm-paper | paper | ")),
        "the main table says whose settings: {table}"
    );
    assert!(table.contains("## Paper vs mpcvs"));
    assert!(table.contains("| LSTM + MPC | paper (Table 1) | paper | - | 0.0296 |"));
    assert!(table.contains("- the paper: 557.4 / 1009.2 = 0.55"));
    let csv = std::fs::read_to_string(dir.join("paper_vs_mpcvs.csv")).unwrap();
    assert!(csv.lines().count() > 4);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn quick_fidelity_runs_both_sides_of_an_item() {
    let dir = temp_dir("fidelity");
    let out = mpcvs(&[
        "fidelity",
        "--quick",
        "--items",
        "executed velocity,scenes",
        "--no-progress",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("2 deviations, 2 runs"));
    let md = std::fs::read_to_string(dir.join("fidelity.md")).unwrap();
    assert!(md.contains("| MPC executed velocity | mpc-lstm | "), "{md}");
    assert!(md.contains("| Scenes | - |"), "{md}");
    assert!(md.contains("### MPC executed velocity"));
    let rows = csv::Reader::from_path(dir.join("fidelity.csv"))
        .unwrap()
        .records()
        .count();
    assert_eq!(rows, 2);
    let _ = std::fs::remove_dir_all(&dir);
}

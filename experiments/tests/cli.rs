//! The command line as a user meets it: outputs exist and parse, bad input
//! exits non-zero with a message naming what was wrong.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn mpcvs(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mpcvs"))
        .args(args)
        .output()
        .expect("run mpcvs")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("mpcvs-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn first_test_scene() -> String {
    mpcvs_scenes_first_test()
}

fn mpcvs_scenes_first_test() -> String {
    let out = mpcvs(&["scenes", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .find(|r| r["split"] == "test")
        .unwrap()["name"]
        .as_str()
        .unwrap()
        .to_string()
}

#[test]
fn scenes_json_lists_the_suite() {
    let out = mpcvs(&["scenes", "--json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v.as_array().unwrap();
    let tests: Vec<_> = rows.iter().filter(|r| r["split"] == "test").collect();
    assert_eq!(tests.len(), 10);
    assert!(rows.iter().filter(|r| r["split"] == "train").count() >= 20);
    for r in &tests {
        assert!(r["init_error_m"].as_f64().unwrap() > 1.0);
        assert!(r["init_error_deg"].as_f64().unwrap() > 10.0);
        assert!(r["name"].as_str().is_some());
    }
    let text = mpcvs(&["scenes"]);
    assert!(text.status.success());
    let lines = String::from_utf8_lossy(&text.stdout).lines().count();
    assert_eq!(lines, rows.len(), "one line per scene");
}

#[test]
fn render_flow_and_episode_write_their_files() {
    let scene = first_test_scene();
    let dir = temp_dir("render");
    let out = mpcvs(&[
        "render",
        "--scene",
        &scene,
        "--view",
        "goal",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["rgb.png", "depth.pfm", "depth.png", "pose.json"] {
        assert!(dir.join(f).exists(), "{f}");
    }
    let pose: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("pose.json")).unwrap()).unwrap();
    assert_eq!(pose["width"], 512);
    assert!((pose["fx"].as_f64().unwrap() - 256.0).abs() < 1e-9);
    assert_eq!(pose["world_from_camera"][3][3], 1.0);
    let depth = mpcvs_env::io::read_pfm(&dir.join("depth.pfm")).unwrap();
    assert_eq!((depth.width, depth.height), (512, 384));
    assert!(depth.valid.iter().filter(|v| **v).count() > 512 * 384 / 2);
    let rgb = mpcvs_env::io::load_png(&dir.join("rgb.png")).unwrap();
    assert_eq!((rgb.width, rgb.height), (512, 384));

    let out = mpcvs(&["flow", "--scene", &scene, "--out", dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let flow = mpcvs_env::io::read_flo(&dir.join("flow.flo")).unwrap();
    assert_eq!((flow.width, flow.height), (512, 384));
    assert!(flow.valid.iter().any(|v| *v));
    assert!(dir.join("flow.png").exists() && dir.join("valid.png").exists());

    let out = mpcvs(&["episode", "--scene", &scene, "--out", dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let grid = mpcvs_env::io::load_png(&dir.join("episode.png")).unwrap();
    assert!(grid.width >= 3 * 512);
}

/// An estimator's `flow.flo` holds its estimate at every pixel (what the
/// benchmark scores); its confidence goes to `valid.png` only.
#[test]
fn estimated_flow_file_is_dense_and_close_to_the_exact_one() {
    let scene = first_test_scene();
    let dir = temp_dir("flow-dis");
    let (exact_dir, dis_dir) = (dir.join("exact"), dir.join("dis"));
    for (estimator, out_dir) in [("exact", &exact_dir), ("dis", &dis_dir)] {
        let out = mpcvs(&[
            "flow",
            "--scene",
            &scene,
            "--estimator",
            estimator,
            "--out",
            out_dir.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let exact = mpcvs_env::io::read_flo(&exact_dir.join("flow.flo")).unwrap();
    let dis = mpcvs_env::io::read_flo(&dis_dir.join("flow.flo")).unwrap();
    assert!(
        dis.valid.iter().all(|v| *v),
        "every estimated pixel is known"
    );
    assert!(dis_dir.join("valid.png").exists());
    let errors: Vec<f64> = (0..exact.flow_px.len())
        .filter(|&i| exact.valid[i])
        .map(|i| {
            let (e, d) = (exact.flow_px[i], dis.flow_px[i]);
            f64::from(e[0] - d[0]).hypot(f64::from(e[1] - d[1]))
        })
        .collect();
    let epe_px = errors.iter().sum::<f64>() / errors.len() as f64;
    // Zero flow scores over 100 px on these pairs; the estimate about 7.
    assert!(epe_px < 15.0, "mean EPE {epe_px:.2} px");
}

fn assert_fails_mentioning(args: &[&str], needles: &[&str]) {
    let out = mpcvs(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = String::from_utf8_lossy(&out.stderr);
    for n in needles {
        assert!(
            err.contains(n),
            "{args:?}: stderr `{err}` should mention `{n}`"
        );
    }
}

#[test]
fn bad_input_exits_non_zero_with_a_message() {
    let dir = temp_dir("bad");
    let d = dir.to_str().unwrap();
    assert_fails_mentioning(
        &["render", "--scene", "no-such-room", "--out", d],
        &["no-such-room"],
    );
    assert_fails_mentioning(
        &["render", "--scene", "x", "--view", "sideways", "--out", d],
        &["sideways"],
    );
    let missing = dir.join("missing.toml");
    assert_fails_mentioning(
        &["render", "--scene", missing.to_str().unwrap(), "--out", d],
        &["missing.toml"],
    );
    let garbage = dir.join("garbage.toml");
    std::fs::write(&garbage, "this is [not toml").unwrap();
    assert_fails_mentioning(
        &["flow", "--scene", garbage.to_str().unwrap(), "--out", d],
        &["garbage.toml"],
    );
    assert_fails_mentioning(&["scenes", "--bogus"], &["--bogus"]);
    assert_fails_mentioning(&["report", "--out", d], &["no finished episode"]);
    let _ = Path::new(d);
}

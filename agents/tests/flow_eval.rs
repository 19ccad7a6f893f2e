//! Accuracy report on synthetic pairs (and, when the renderer renders, the
//! benchmark pairs). Run with
//! `cargo test -p mpcvs-agents --release --test flow_eval -- --ignored --nocapture`.

use std::time::Instant;

use mpcvs_agents::perception::synthetic::{self, Scene, pose, render_pair};
use mpcvs_agents::perception::{DisConfig, DisFlow, FlowEstimator, flow_error};
use mpcvs_env::Intrinsics;
use nalgebra::Point3;

/// CPU time of the whole process (all threads), ns: immune to other load.
fn process_cpu_ns() -> u64 {
    std::fs::read_dir("/proc/self/task")
        .map(|tasks| {
            tasks
                .filter_map(|t| t.ok())
                .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
                .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
                .sum()
        })
        .unwrap_or(0)
}

/// Estimate, returning (estimate, wall ms, CPU ms).
fn timed(
    dis: &mut DisFlow,
    pair: &synthetic::SyntheticPair,
    warm: Option<&mpcvs_env::FlowField>,
) -> (mpcvs_agents::perception::FlowEstimate, f64, f64) {
    let c = process_cpu_ns();
    let t = Instant::now();
    let est = dis.estimate(&pair.a, &pair.b, warm).unwrap();
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let cpu_ms = (process_cpu_ns() - c) as f64 * 1e-6;
    (est, ms, cpu_ms)
}

/// The default configuration, with overrides from `FLOW_CONFIG` (JSON).
fn config() -> DisConfig {
    match std::env::var("FLOW_CONFIG") {
        Ok(json) => serde_json::from_str(&json).unwrap(),
        Err(_) => DisConfig::default(),
    }
}

fn brief(s: &mpcvs_agents::perception::DisStats) -> String {
    format!(
        "start {} matches {} inl {} models {} its {} | pyr {:.1} feat {:.1} (det {:.1} match {:.1}) patch {:.1} var {:.1} valid {:.1} ms",
        s.start_level,
        s.matches,
        s.inlier_matches,
        s.models,
        s.patch_iterations,
        s.pyramid_ms,
        s.features_ms,
        s.detect_ms,
        s.match_ms,
        s.patch_ms,
        s.variational_ms,
        s.validity_ms
    )
}

fn report(
    name: &str,
    dis: &mut DisFlow,
    pair: &synthetic::SyntheticPair,
) -> mpcvs_agents::perception::FlowErrorStats {
    let (est, ms, cpu_ms) = timed(dis, pair, None);
    let e = flow_error(&est.flow, &pair.truth).unwrap();
    println!(
        "{name:>12}: |gt| {:6.1} px  EPE {:6.2} px  Fl {:5.1}%  masked EPE {:6.2}  coverage {:5.1}%  {ms:6.1} ms (cpu {cpu_ms:6.1})  {}",
        e.mean_gt_magnitude_px,
        e.mean_epe_px,
        100.0 * e.fl_all,
        e.mean_epe_masked_px,
        100.0 * e.coverage,
        brief(dis.last_stats())
    );
    e
}

#[test]
#[ignore]
fn synthetic_report() {
    let k = Intrinsics::default();
    let mut dis = DisFlow::new(config()).unwrap();
    let scene = Scene::background(2.0, 5);
    let a = pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0);
    let pair = render_pair(
        &scene,
        &a,
        &pose([0.0; 3], 0.0, 0.0, 6.0f64.to_radians()),
        &k,
    );
    report("roll 6 deg", &mut dis, &pair);
    let (mut epe, mut fl) = (0.0, 0.0);
    let rooms = 6;
    for seed in 0..rooms {
        let pair = synthetic::room_pair(&k, seed);
        let e = report(&format!("room {seed}"), &mut dis, &pair);
        epe += e.mean_epe_px / rooms as f64;
        fl += e.fl_all / rooms as f64;
    }
    println!("rooms mean: EPE {epe:.2} px Fl-all {:.1}%", 100.0 * fl);
    for seed in 0..3 {
        let pair = synthetic::large_motion_pair(&k, seed);
        report(&format!("large {seed}"), &mut dis, &pair);
    }
    let scene = Scene::background(2.0, 7).with_square(Point3::new(0.1, 0.1, 1.3), 0.35, 8);
    let a = pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0);
    for (name, b) in [
        ("tiny", pose([0.004, 0.002, 0.003], 0.002, -0.001, 0.001)),
        ("near goal", pose([0.06, -0.05, 0.05], 0.03, 0.02, -0.02)),
        ("medium", pose([0.3, -0.1, 0.2], 0.1, 0.05, 0.05)),
    ] {
        let pair = render_pair(&scene, &a, &b, &k);
        report(name, &mut dis, &pair);
    }
}

#[test]
#[ignore]
fn warm_timing_report() {
    let k = Intrinsics::default();
    let mut dis = DisFlow::new(DisConfig::default()).unwrap();
    let scene = Scene::background(2.0, 7).with_square(Point3::new(0.1, 0.1, 1.3), 0.35, 8);
    let a = pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0);
    let b = pose([0.004, 0.002, 0.003], 0.002, -0.001, 0.001);
    let pair = render_pair(&scene, &a, &b, &k);
    let (cold, _, _) = timed(&mut dis, &pair, None);
    for _ in 0..3 {
        let (est, ms, cpu_ms) = timed(&mut dis, &pair, Some(&cold.flow));
        let e = flow_error(&est.flow, &pair.truth).unwrap();
        println!(
            "warm: EPE {:.3} px  {ms:.1} ms (cpu {cpu_ms:.1})  {}",
            e.mean_epe_px,
            brief(dis.last_stats())
        );
    }
}

/// For profilers: one render, many estimates.
#[test]
#[ignore]
fn profile_loop() {
    let k = Intrinsics::default();
    let mut dis = DisFlow::new(DisConfig::default()).unwrap();
    let pair = synthetic::large_motion_pair(&k, 0);
    let warm_mode = std::env::var("FLOW_PROFILE_WARM").is_ok();
    let cold = dis.estimate(&pair.a, &pair.b, None).unwrap();
    let c = process_cpu_ns();
    let reps = 10;
    for _ in 0..reps {
        let warm = warm_mode.then_some(&cold.flow);
        dis.estimate(&pair.a, &pair.b, warm).unwrap();
    }
    println!(
        "{} cpu per call {:.1} ms: {}",
        if warm_mode { "warm" } else { "cold" },
        (process_cpu_ns() - c) as f64 * 1e-6 / reps as f64,
        brief(dis.last_stats())
    );
}

/// The 10 benchmark initial-goal pairs (a = initial, b = goal), plus pairs near
/// the goal (0.07 m, 2 deg) and consecutive frames (2 mm, 0.1 deg).
#[test]
#[ignore]
fn benchmark_report() {
    use mpcvs_env::episodes::builtin_episode;
    use mpcvs_env::{Renderer, exact_flow};
    use mpcvs_scenes::builtin::{Split, suite};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    let k = Intrinsics::default();
    let mut dis = DisFlow::new(config()).unwrap();
    let tests: Vec<_> = suite()
        .into_iter()
        .filter(|s| s.split == Split::Test)
        .collect();
    let only = std::env::var("FLOW_SCENES").ok();
    let mut sums = [[0.0f64; 3]; 3];
    let mut n = 0.0;
    for info in &tests {
        if only
            .as_ref()
            .is_some_and(|o| !o.split(',').any(|s| s == info.name))
        {
            continue;
        }
        let ep = builtin_episode(&info.name, 0, &k).unwrap();
        let r = Renderer::new(&ep.scene).unwrap();
        let pi = ep.episode.poses.world_from_initial;
        let pg = ep.episode.poses.world_from_goal;
        let perturb = |p: &Isometry3<f64>, t_m: f64, r_deg: f64| {
            let d = Isometry3::from_parts(
                Translation3::from(Vector3::new(0.6, -0.5, 0.62).normalize() * t_m),
                UnitQuaternion::from_axis_angle(
                    &nalgebra::Unit::new_normalize(Vector3::new(0.3, 1.0, -0.4)),
                    r_deg.to_radians(),
                ),
            );
            p * d
        };
        let cases = [
            ("initial-goal", pi, pg),
            ("near-goal", perturb(&pg, 0.07, 2.0), pg),
            ("consecutive", pi, perturb(&pi, 0.002, 0.1)),
        ];
        for (ci, (label, pa, pb)) in cases.iter().enumerate() {
            let fa = r.render(pa, &k);
            let fb = r.render(pb, &k);
            let truth = exact_flow(&fa.depth, pa, &fb.depth, pb, &k).unwrap();
            let pair = synthetic::SyntheticPair {
                a: fa.rgb,
                b: fb.rgb,
                truth,
            };
            let e = report(&format!("{} {label}", info.name), &mut dis, &pair);
            sums[ci][0] += e.mean_epe_px;
            sums[ci][1] += e.fl_all;
            sums[ci][2] += dis.last_stats().total_ms;
        }
        n += 1.0;
    }
    for (ci, label) in ["initial-goal", "near-goal", "consecutive"]
        .iter()
        .enumerate()
    {
        println!(
            "MEAN {label}: EPE {:.2} px  Fl-all {:.1}%  {:.0} ms/call",
            sums[ci][0] / n,
            100.0 * sums[ci][1] / n,
            sums[ci][2] / n
        );
    }
}

//! Accuracy report on synthetic pairs (and, when the renderer renders, the
//! benchmark pairs). Run with
//! `cargo test -p mpcvs-agents --release --test flow_eval -- --ignored --nocapture`.

use std::time::Instant;

use mpcvs_agents::perception::synthetic::{self, Scene, pose, render_pair};
use mpcvs_agents::perception::{DisConfig, DisFlow, FlowEstimator, flow_error};
use mpcvs_env::Intrinsics;
use nalgebra::Point3;

fn report(name: &str, dis: &mut DisFlow, pair: &synthetic::SyntheticPair) {
    let t = Instant::now();
    let est = dis.estimate(&pair.a, &pair.b, None).unwrap();
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let e = flow_error(&est.flow, &pair.truth).unwrap();
    println!(
        "{name:>12}: |gt| {:6.1} px  EPE {:6.2} px  Fl {:5.1}%  masked EPE {:6.2}  coverage {:5.1}%  {ms:6.1} ms  {:?}",
        e.mean_gt_magnitude_px,
        e.mean_epe_px,
        100.0 * e.fl_all,
        e.mean_epe_masked_px,
        100.0 * e.coverage,
        dis.last_stats()
    );
}

#[test]
#[ignore]
fn synthetic_report() {
    let k = Intrinsics::default();
    let mut dis = DisFlow::new(DisConfig::default()).unwrap();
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

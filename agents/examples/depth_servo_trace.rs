//! Trace the `flow-depth` estimate inside a DFVS servo loop on `dis` flow:
//! per step, the median of `ln(Z_est / Z_true)` (its bias) and of
//! `|Z_est / Z_true - 1|` over the pixels both call valid, with the pose
//! error and the photometric error.
//!
//! `cargo run --release --example depth_servo_trace -- [SCENE] [STEPS]`
//!
//! `DEPTH_CONFIG` (JSON) overrides `DepthConfig` fields
//! (`{"fusion_retention": 0.9}`).

use mpcvs_agents::agents::dfvs::DfvsConfig;
use mpcvs_agents::control::damped_solve;
use mpcvs_env::episodes::builtin_episode;
use mpcvs_env::{Env, EnvConfig, Intrinsics, Twist};
use mpcvs_perception::depth::DepthConfig;
use mpcvs_perception::servo::{FlowKind, Perception, PerceptionConfig};

/// Print every this many steps.
const PRINT_EVERY: usize = 10;

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scene = args.get(1).map_or("test-office-a", String::as_str);
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(600);
    let k = Intrinsics::default();
    let ep = builtin_episode(scene, 0, &k)?;
    let mut env = Env::new(&ep.scene, ep.episode.poses, EnvConfig::default())?;
    let dfvs = DfvsConfig::default();
    let depth: DepthConfig = match std::env::var("DEPTH_CONFIG") {
        Ok(json) => serde_json::from_str(&json)?,
        Err(_) => DepthConfig::default(),
    };
    let mut perception = Perception::new(PerceptionConfig {
        flow: FlowKind::Dis,
        depth,
        ..PerceptionConfig::default()
    })?;
    let (mut obs, _) = env.reset(0);
    println!("step  log_bias  rel_err  t_err_m  r_err_deg  photometric");
    for step in 0..steps {
        let p = perception.perceive(&obs)?;
        let truth = &obs.privileged.depth;
        let est = p.depth.depth_m();
        let (mut logs, mut rels) = (Vec::new(), Vec::new());
        for i in 0..est.len() {
            if p.depth.valid[i] && truth.valid[i] && est[i] > 0.0 && truth.depth_m[i] > 0.0 {
                let r = f64::from(est[i]) / f64::from(truth.depth_m[i]);
                logs.push(r.ln());
                rels.push((r - 1.0).abs());
            }
        }
        let v = damped_solve(&p.form.h, &p.form.g, dfvs.mu)? * dfvs.lambda_per_s;
        let out = env.step(&Twist::from_array([v[0], v[1], v[2], v[3], v[4], v[5]]))?;
        let done = out.terminated || out.truncated;
        if step.is_multiple_of(PRINT_EVERY) || done {
            println!(
                "{step:4} {:+9.4} {:8.4} {:8.4} {:9.3} {:11.1}",
                median(logs),
                median(rels),
                out.info.t_error_m,
                out.info.r_error_deg,
                out.info.photometric_error,
            );
        }
        obs = out.observation;
        if done {
            println!("{:?} after {} steps", out.info.reason, step + 1);
            break;
        }
    }
    Ok(())
}

//! Run one agent through one episode and record everything a table or a plot
//! needs. Files are written atomically (temporary name, then rename), so an
//! interrupted experiment never leaves a half-written episode behind.

use std::path::Path;
use std::time::Instant;

use mpcvs_agents::Agent;
use mpcvs_env::se3::pose_error;
use mpcvs_env::{Env, EnvError, StopReason};
use serde::{Deserialize, Serialize};

use crate::error::CliError;

/// One row of `steps.csv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    pub step: usize,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub qw: f64,
    pub qx: f64,
    pub qy: f64,
    pub qz: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    pub vz_mps: f64,
    pub wx_radps: f64,
    pub wy_radps: f64,
    pub wz_radps: f64,
    pub photometric_error: f64,
    pub t_error_m: f64,
    pub r_error_deg: f64,
    pub saturated: bool,
    pub controller_ms: f64,
    pub total_ms: f64,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub agent: String,
    pub scene: String,
    pub converged: bool,
    pub reason: String,
    pub iterations: usize,
    pub t_error_m: f64,
    pub r_error_deg: f64,
    pub traj_length_m: f64,
    pub ms_per_iter_controller: f64,
    pub ms_per_iter_total: f64,
    pub init_t_error_m: f64,
    pub init_r_error_deg: f64,
    pub final_photometric_error: f64,
    /// The fewest control steps that cover the initial error at the actuator
    /// limits (see [`lower_bound_steps`]).
    pub lower_bound_steps: usize,
    pub seed: u64,
}

pub struct EpisodeResult {
    pub steps: Vec<StepRecord>,
    pub summary: Summary,
    /// The last observed image, for figures.
    pub final_rgb: mpcvs_env::RgbImage,
}

/// Run until the episode ends. An agent error ends the episode with reason
/// `agent-error` (the message goes to the summary's reason).
pub fn run_episode(agent: &mut dyn Agent, env: &mut Env, scene: &str, seed: u64) -> EpisodeResult {
    agent.reset(seed);
    let (mut obs, info) = env.reset(seed);
    let (init_t, init_r) = pose_error(
        &env.poses().world_from_initial,
        &env.poses().world_from_goal,
    );
    let mut steps = Vec::new();
    let mut traj_length_m = 0.0;
    let mut last = info;
    let mut reason = String::from("running");
    let (mut controller_total_ms, mut total_ms) = (0.0, 0.0);
    loop {
        let t0 = Instant::now();
        let command = agent.act(&obs);
        let controller_ms = t0.elapsed().as_secs_f64() * 1e3;
        let command = match command {
            Ok(c) => c,
            Err(e) => {
                reason = format!("agent-error: {e}");
                break;
            }
        };
        let step = match env.step(&command) {
            Ok(s) => s,
            Err(EnvError::NonFiniteCommand(_)) => {
                reason = StopReason::NonFiniteCommand.as_str().into();
                break;
            }
            Err(e) => {
                reason = format!("env-error: {e}");
                break;
            }
        };
        let step_ms = t0.elapsed().as_secs_f64() * 1e3;
        controller_total_ms += controller_ms;
        total_ms += step_ms;
        let i = &step.info;
        traj_length_m += i.displacement_m;
        let p = i.world_from_camera;
        let q = p.rotation;
        let a = i.limited.to_array();
        steps.push(StepRecord {
            step: i.step,
            x_m: p.translation.x,
            y_m: p.translation.y,
            z_m: p.translation.z,
            qw: q.w,
            qx: q.i,
            qy: q.j,
            qz: q.k,
            vx_mps: a[0],
            vy_mps: a[1],
            vz_mps: a[2],
            wx_radps: a[3],
            wy_radps: a[4],
            wz_radps: a[5],
            photometric_error: i.photometric_error,
            t_error_m: i.t_error_m,
            r_error_deg: i.r_error_deg,
            saturated: i.saturated,
            controller_ms,
            total_ms: step_ms,
        });
        let done = step.terminated || step.truncated;
        if let Some(r) = i.reason {
            reason = r.as_str().into();
        }
        last = step.info.clone();
        obs = step.observation;
        if done {
            break;
        }
    }
    let iterations = steps.len();
    let per = |t: f64| {
        if iterations > 0 {
            t / iterations as f64
        } else {
            0.0
        }
    };
    EpisodeResult {
        summary: Summary {
            agent: agent.name().to_string(),
            scene: scene.to_string(),
            converged: reason == StopReason::Converged.as_str(),
            reason,
            iterations,
            t_error_m: last.t_error_m,
            r_error_deg: last.r_error_deg,
            traj_length_m,
            ms_per_iter_controller: per(controller_total_ms),
            ms_per_iter_total: per(total_ms),
            init_t_error_m: init_t,
            init_r_error_deg: init_r,
            final_photometric_error: last.photometric_error,
            lower_bound_steps: lower_bound_steps(env),
            seed,
        },
        steps,
        final_rgb: obs.rgb,
    }
}

/// The actuator-limited lower bound on the iterations of an episode: the
/// relative pose `initial^-1 * goal` as a translation and an axis-angle vector
/// in the initial camera frame; each component moves at most at its limit, so
/// at least `max(|t|_inf / v_max, |theta u|_inf / w_max) / dt` steps are needed.
pub fn lower_bound_steps(env: &Env) -> usize {
    let p = env.poses();
    let rel = p.world_from_initial.inverse() * p.world_from_goal;
    let c = env.config();
    let t = rel.translation.vector.amax() / c.linear_limit_mps;
    let r = rel.rotation.scaled_axis().amax() / c.angular_limit_radps;
    (t.max(r) / c.dt_s).ceil() as usize
}

/// Write `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), CliError> {
    let tmp = path.with_extension("partial");
    std::fs::write(&tmp, bytes).map_err(|e| CliError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| CliError::io(path, e))
}

/// Write `steps.csv`, `final.png` and, last, `summary.json` into `dir`: a
/// directory with a `summary.json` holds a finished episode.
pub fn write_episode(dir: &Path, result: &EpisodeResult) -> Result<(), CliError> {
    std::fs::create_dir_all(dir).map_err(|e| CliError::io(dir, e))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for s in &result.steps {
        w.serialize(s)
            .map_err(|e| CliError::Usage(format!("cannot encode steps: {e}")))?;
    }
    let csv_bytes = w
        .into_inner()
        .map_err(|e| CliError::Usage(format!("cannot encode steps: {e}")))?;
    write_atomic(&dir.join("steps.csv"), &csv_bytes)?;
    let png = dir.join("final.png");
    mpcvs_env::io::save_png(&dir.join("final.partial.png"), &result.final_rgb)?;
    std::fs::rename(dir.join("final.partial.png"), &png).map_err(|e| CliError::io(&png, e))?;
    let json = serde_json::to_vec_pretty(&result.summary)
        .map_err(|e| CliError::Usage(format!("cannot encode summary: {e}")))?;
    write_atomic(&dir.join("summary.json"), &json)
}

/// Read a finished episode's summary, if there is one.
pub fn read_summary(dir: &Path) -> Option<Summary> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    serde_json::from_str(&text).ok()
}

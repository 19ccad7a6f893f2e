//! Run a controller through an episode and record everything a table or a
//! plot needs; run a list of episodes, resumably and in parallel. Files are
//! written atomically (temporary name, then rename), so an interrupted
//! experiment never leaves a half-written episode behind.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use mpcvs_agents::Agent;
use mpcvs_env::clock::Stopwatch;
use mpcvs_env::se3::pose_error;
use mpcvs_env::{
    Env, EnvConfig, EnvError, FlowField, Info, Intrinsics, Observation, PrivilegedInputs,
    StopReason, Twist,
};
use mpcvs_perception::servo::PerceptionTiming;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::CliError;
use crate::provenance::Provenance;
use crate::resolve::resolve;
use crate::video::{EpisodeVideo, VIDEO_FILE, check_every_steps};

/// One row of `steps.csv`: the state after one control step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Steps taken so far, this one included (1 for the first row).
    pub step: usize,
    /// Camera centre after the step, x of `world_from_camera`, metres.
    pub x_m: f64,
    /// Camera centre, y in the world frame, metres.
    pub y_m: f64,
    /// Camera centre, z in the world frame, metres.
    pub z_m: f64,
    /// Rotation of `world_from_camera` as a unit quaternion: w (scalar part).
    pub qw: f64,
    /// Quaternion x component.
    pub qx: f64,
    /// Quaternion y component.
    pub qy: f64,
    /// Quaternion z component.
    pub qz: f64,
    /// Linear x of the command after the actuator limits, before noise
    /// (the body twist the camera was told to fly), m/s.
    pub vx_mps: f64,
    /// Linear y of the limited command, m/s.
    pub vy_mps: f64,
    /// Linear z of the limited command, m/s.
    pub vz_mps: f64,
    /// Angular x of the limited command, rad/s.
    pub wx_radps: f64,
    /// Angular y of the limited command, rad/s.
    pub wy_radps: f64,
    /// Angular z of the limited command, rad/s.
    pub wz_radps: f64,
    /// Photometric error to the goal image after the step: the squared RGB
    /// difference summed over the channels and averaged over the pixels
    /// (intensities 0..255).
    pub photometric_error: f64,
    /// Distance from the camera centre to the goal's, metres.
    pub t_error_m: f64,
    /// Rotation angle between the camera and the goal orientation, degrees.
    pub r_error_deg: f64,
    /// True if any component of the command hit its actuator limit.
    pub saturated: bool,
    /// CPU time of rendering the new view, ms. The CPU times are those of
    /// the thread that runs the episode (see [`mpcvs_env::clock`]): all of
    /// the work with `RAYON_NUM_THREADS=1`, its own share otherwise.
    pub render_ms: f64,
    /// CPU time of the controller's flow estimate to the goal, ms (0 for a
    /// controller that estimates none).
    pub flow_ms: f64,
    /// CPU time of the controller's depth estimate, ms; for flow depth its
    /// flow to the previous frame included.
    pub depth_ms: f64,
    /// CPU time of the controller's decision once it has perceived (the
    /// control law or the MPC optimisation), ms.
    pub controller_ms: f64,
    /// CPU time of the whole step (controller and environment), ms.
    pub cpu_ms: f64,
    /// Wall-clock time the controller took to compute the command,
    /// perception included, ms.
    pub act_wall_ms: f64,
    /// Wall-clock time of the whole step (controller and environment), ms.
    pub total_ms: f64,
}

/// `summary.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The approach's label (the controller's name, or the job's label).
    pub agent: String,
    /// The scene's label: a built-in name or an episode file's stem.
    pub scene: String,
    /// True if the episode ended by convergence (`reason` is `converged`).
    pub converged: bool,
    /// Why the episode ended: `converged`, `collision`, `step-limit`,
    /// `non-finite-command`, `agent-error: <message>` or `env-error: <message>`.
    pub reason: String,
    /// Control steps taken (the rows of `steps.csv`).
    pub iterations: usize,
    /// Final distance from the camera centre to the goal's, metres.
    pub t_error_m: f64,
    /// Final rotation angle between the camera and the goal, degrees.
    pub r_error_deg: f64,
    /// Length of the camera centre's path: the sum of its per-step
    /// displacements, metres.
    pub traj_length_m: f64,
    /// Mean wall-clock time of the controller per step, perception included,
    /// ms (0 without steps).
    pub ms_per_iter_controller: f64,
    /// Mean wall-clock time of a whole step (controller and environment), ms.
    pub ms_per_iter_total: f64,
    /// Mean of [`StepRecord::render_ms`] (CPU time), ms.
    #[serde(default)]
    pub cpu_ms_per_iter_render: f64,
    /// Mean of [`StepRecord::flow_ms`] (CPU time), ms.
    #[serde(default)]
    pub cpu_ms_per_iter_flow: f64,
    /// Mean of [`StepRecord::depth_ms`] (CPU time), ms.
    #[serde(default)]
    pub cpu_ms_per_iter_depth: f64,
    /// Mean of [`StepRecord::controller_ms`] (CPU time), ms.
    #[serde(default)]
    pub cpu_ms_per_iter_controller: f64,
    /// Mean of [`StepRecord::cpu_ms`]: CPU time of a whole step, ms.
    #[serde(default)]
    pub cpu_ms_per_iter_total: f64,
    /// Distance from the initial camera centre to the goal's, metres.
    pub init_t_error_m: f64,
    /// Rotation angle between the initial and the goal orientation, degrees.
    pub init_r_error_deg: f64,
    /// Photometric error of the last observation (as [`StepRecord::photometric_error`]).
    pub final_photometric_error: f64,
    /// The fewest control steps that cover the initial error at the actuator
    /// limits (see [`lower_bound_steps`]).
    pub lower_bound_steps: usize,
    /// The episode's seed: the controller's randomness; the environment's
    /// noise and perturbations draw from [`env_seed`] of it and the scene.
    pub seed: u64,
    /// The seed the environment was reset with, [`env_seed`]`(seed, scene)`.
    #[serde(default)]
    pub env_seed: u64,
    /// The scene as it was given: a built-in name or an episode file's path
    /// (what [`crate::resolve::resolve`] takes), so reports can render it.
    #[serde(default)]
    pub scene_source: String,
    /// The flow the controller was given (`exact`, `dis`), if it perceives.
    #[serde(default)]
    pub flow: String,
    /// The depth source the controller was given, if it perceives.
    #[serde(default)]
    pub depth: String,
    /// Standard deviation of the actuation noise, per twist component.
    #[serde(default)]
    pub noise_sigma: f64,
    /// The camera of the episode.
    #[serde(default)]
    pub intrinsics: Option<Intrinsics>,
    /// Whose settings the controller ran with: `paper`, `mpcvs`, or
    /// `python` for a Python policy (the table's `settings` column).
    #[serde(default)]
    pub origin: String,
    /// The build, machine, thread count and start time of the episode.
    #[serde(default)]
    pub provenance: Provenance,
}

/// Everything [`run_episode`] records of one episode.
pub struct EpisodeResult {
    /// One record per control step, in order (`steps.csv`).
    pub steps: Vec<StepRecord>,
    /// The outcome (`summary.json`).
    pub summary: Summary,
    /// The last observed image, for figures.
    pub final_rgb: mpcvs_env::RgbImage,
    /// The episode as an animated GIF (`episode.gif`), if one was asked for
    /// (see [`run_episode_with_video`]).
    pub video_gif: Option<Vec<u8>>,
}

/// Why a controller gave no command.
#[derive(Debug)]
pub enum ActError {
    /// The controller failed on this input: the episode ends and is recorded
    /// with reason `agent-error: <message>`, as a benchmark result.
    Episode(String),
    /// The run must stop (an exception in user code, an interrupt): nothing
    /// of this episode is recorded.
    Abort(String),
}

/// What the runner drives: every Rust [`Agent`], and controllers from
/// elsewhere (the Python package's policies), which also see the step's
/// [`Info`] as a Gymnasium policy sees `info`.
pub trait Controller {
    /// The registered or chosen name, written to `summary.json`.
    fn name(&self) -> String;
    /// A new episode begins; `seed` seeds any randomness.
    fn reset(&mut self, seed: u64) -> Result<(), ActError>;
    /// The next command for `observation`; `info` is what the environment
    /// reported with it (after `reset` or the last step).
    fn act(&mut self, observation: &Observation, info: &Info) -> Result<Twist, ActError>;
    /// What the controller reads of `Observation::privileged`. The runner
    /// computes the exact flow to the goal (a full exact-flow pass per step)
    /// only for a controller that reads it. Everything, unless overridden.
    fn privileged_inputs(&self) -> PrivilegedInputs {
        PrivilegedInputs {
            depth: true,
            flow_to_goal: true,
            pose: true,
        }
    }
    /// What the last `act` spent perceiving, for the per-stage timing.
    /// Zero, unless overridden.
    fn perception_timing(&self) -> PerceptionTiming {
        PerceptionTiming::default()
    }
    /// The flow to the goal the last `act` perceived, shown in episode
    /// videos when the observation carries no exact flow. `None`, unless
    /// overridden.
    fn perceived_flow_to_goal(&self) -> Option<&FlowField> {
        None
    }
}

/// A Rust agent sees the observation only.
impl Controller for Box<dyn Agent> {
    fn name(&self) -> String {
        self.as_ref().name().to_string()
    }

    fn reset(&mut self, seed: u64) -> Result<(), ActError> {
        self.as_mut().reset(seed);
        Ok(())
    }

    fn act(&mut self, observation: &Observation, _info: &Info) -> Result<Twist, ActError> {
        self.as_mut()
            .act(observation)
            .map_err(|e| ActError::Episode(e.to_string()))
    }

    fn privileged_inputs(&self) -> PrivilegedInputs {
        self.as_ref().privileged_inputs()
    }

    fn perception_timing(&self) -> PerceptionTiming {
        self.as_ref().perception_timing()
    }

    fn perceived_flow_to_goal(&self) -> Option<&FlowField> {
        self.as_ref().perceived_flow_to_goal()
    }
}

/// The seed an episode's environment is reset with (its actuation noise and
/// perturbations): the run's `seed` mixed with the scene's label (FNV-1a,
/// then SplitMix64's finaliser). Every agent on one scene and seed meets the
/// same noise, a paired comparison, while the scenes of a run meet
/// independent noise, so that pooling them does not count one noise
/// realisation ten times. Noise-free episodes do not depend on it.
pub fn env_seed(seed: u64, scene: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in scene.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = (seed ^ h).wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Run until the episode ends. A controller's [`ActError::Episode`] ends the
/// episode with reason `agent-error` (the message goes to the summary's
/// reason); an [`ActError::Abort`] is returned as [`CliError::Aborted`].
///
/// The per-stage CPU times of [`StepRecord`] are those of the calling
/// thread: call this on a rayon pool thread (as [`run_jobs`] and `mpcvs run`
/// do) so that the work the flow estimator hands to the pool is counted.
///
/// # Example
///
/// A built-in agent with its default configuration on a built-in test
/// episode, at a small resolution and for at most five steps:
///
/// ```
/// use mpcvs_env::episodes::builtin_episode;
/// use mpcvs_env::{Env, EnvConfig, Intrinsics};
/// use mpcvs_experiments::runner::run_episode;
///
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let mut agent = mpcvs_agents::build_agent("dfvs", &toml::Table::new())?;
/// let k = Intrinsics::from_hfov(64, 48, 90.0)?;
/// let e = builtin_episode("test-kitchen-b", 0, &k)?;
/// let config = EnvConfig { intrinsics: k, max_steps: 5, ..EnvConfig::default() };
/// let mut env = Env::new(&e.scene, e.episode.poses, config)?;
/// let result = run_episode(&mut agent, &mut env, "test-kitchen-b", 0)?;
/// let s = &result.summary;
/// assert_eq!(s.agent, "dfvs");
/// assert_eq!(result.steps.len(), s.iterations);
/// // Five steps are too few to converge: the step limit ends the episode.
/// assert_eq!((s.iterations, s.reason.as_str()), (5, "step-limit"));
/// # Ok(())
/// # }
/// ```
pub fn run_episode<C: Controller + ?Sized>(
    controller: &mut C,
    env: &mut Env,
    scene: &str,
    seed: u64,
) -> Result<EpisodeResult, CliError> {
    run_episode_with_video(controller, env, scene, seed, None)
}

/// [`run_episode`], and with `video_every_steps` also a video of the
/// episode in [`EpisodeResult::video_gif`]: a frame every that many steps,
/// the first and the last (see [`crate::video`]). Frames are taken outside
/// the timed part of each step, and the controller and the environment see
/// nothing of them: the episode is the same with and without a video.
pub fn run_episode_with_video<C: Controller + ?Sized>(
    controller: &mut C,
    env: &mut Env,
    scene: &str,
    seed: u64,
    video_every_steps: Option<usize>,
) -> Result<EpisodeResult, CliError> {
    let abort = |e: ActError| match e {
        ActError::Abort(m) | ActError::Episode(m) => CliError::Aborted(m),
    };
    controller.reset(seed).map_err(abort)?;
    let provenance = Provenance::here_and_now();
    let env_seed = env_seed(seed, scene);
    let (mut obs, info) = env.reset(env_seed);
    let mut video = video_every_steps
        .map(|k| EpisodeVideo::new(k, obs.rgb.width, obs.rgb.height, obs.dt_s))
        .transpose()?;
    let (init_t, init_r) = pose_error(
        &env.poses().world_from_initial,
        &env.poses().world_from_goal,
    );
    let mut steps = Vec::new();
    let mut traj_length_m = 0.0;
    let mut last = info;
    let mut reason = String::from("running");
    let (mut controller_total_ms, mut total_ms) = (0.0, 0.0);
    let mut cpu_sums = [0.0; 5];
    loop {
        let clock = Stopwatch::start();
        let command = controller.act(&obs, &last);
        let act_time = clock.elapsed();
        let perceived = controller.perception_timing();
        let command = match command {
            Ok(c) => c,
            Err(ActError::Episode(e)) => {
                reason = format!("agent-error: {e}");
                break;
            }
            Err(e @ ActError::Abort(_)) => return Err(abort(e)),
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
        let step_time = clock.elapsed();
        let (flow_ms, depth_ms) = (perceived.flow.cpu_ms, perceived.depth.cpu_ms);
        let stage_ms = [
            env.last_render_time().cpu_ms,
            flow_ms,
            depth_ms,
            (act_time.cpu_ms - flow_ms - depth_ms).max(0.0),
            step_time.cpu_ms,
        ];
        for (sum, t) in cpu_sums.iter_mut().zip(stage_ms) {
            *sum += t;
        }
        controller_total_ms += act_time.wall_ms;
        total_ms += step_time.wall_ms;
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
            render_ms: stage_ms[0],
            flow_ms,
            depth_ms,
            controller_ms: stage_ms[3],
            cpu_ms: stage_ms[4],
            act_wall_ms: act_time.wall_ms,
            total_ms: step_time.wall_ms,
        });
        let done = step.terminated || step.truncated;
        if let Some(r) = i.reason {
            reason = r.as_str().into();
        }
        if let Some(v) = video.as_mut() {
            // `obs` is the observation the controller just acted on.
            v.observe(&obs, &last, controller.perceived_flow_to_goal())?;
        }
        last = step.info;
        obs = step.observation;
        if done {
            break;
        }
    }
    let video_gif = video.map(|v| v.finish(&obs, &last, &reason)).transpose()?;
    let iterations = steps.len();
    let per = |t: f64| {
        if iterations > 0 {
            t / iterations as f64
        } else {
            0.0
        }
    };
    Ok(EpisodeResult {
        summary: Summary {
            agent: controller.name(),
            scene: scene.to_string(),
            converged: reason == StopReason::Converged.as_str(),
            reason,
            iterations,
            t_error_m: last.t_error_m,
            r_error_deg: last.r_error_deg,
            traj_length_m,
            ms_per_iter_controller: per(controller_total_ms),
            ms_per_iter_total: per(total_ms),
            cpu_ms_per_iter_render: per(cpu_sums[0]),
            cpu_ms_per_iter_flow: per(cpu_sums[1]),
            cpu_ms_per_iter_depth: per(cpu_sums[2]),
            cpu_ms_per_iter_controller: per(cpu_sums[3]),
            cpu_ms_per_iter_total: per(cpu_sums[4]),
            init_t_error_m: init_t,
            init_r_error_deg: init_r,
            final_photometric_error: last.photometric_error,
            lower_bound_steps: lower_bound_steps(env),
            seed,
            env_seed,
            scene_source: scene.to_string(),
            flow: String::new(),
            depth: String::new(),
            noise_sigma: env.config().noise_sigma,
            intrinsics: Some(env.config().intrinsics),
            origin: String::new(),
            provenance,
        },
        steps,
        final_rgb: obs.rgb,
        video_gif,
    })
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
    let tmp = unique_temporary(path);
    std::fs::write(&tmp, bytes).map_err(|e| CliError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CliError::io(path, e)
    })
}

/// A temporary name beside `path` that no other writer uses: shards on
/// several machines may write the same directory (the same `config.toml`)
/// at once, so the name carries the host, the process and a counter.
pub fn unique_temporary(path: &Path) -> PathBuf {
    use std::sync::atomic::AtomicU64;
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let host: String = crate::provenance::host_name()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let stem = path
        .file_stem()
        .map(|f| f.to_string_lossy().to_string())
        .unwrap_or_default();
    // The extension stays last: image writers choose the format by it.
    let ext = path
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    path.with_file_name(format!(
        ".{stem}.{host}-{}-{n}.partial{ext}",
        std::process::id()
    ))
}

/// Write `steps.csv`, `final.png`, `episode.gif` if the result has a video,
/// and, last, `summary.json` into `dir`: a directory with a `summary.json`
/// holds a finished episode. Without a video, an `episode.gif` left there
/// by an earlier run is removed, as it shows another episode.
pub fn write_episode(dir: &Path, result: &EpisodeResult) -> Result<(), CliError> {
    std::fs::create_dir_all(dir).map_err(|e| CliError::io(dir, e))?;
    let mut w = csv::Writer::from_writer(Vec::new());
    for s in &result.steps {
        w.serialize(s).map_err(|e| CliError::encode("steps", e))?;
    }
    let csv_bytes = w.into_inner().map_err(|e| CliError::encode("steps", e))?;
    write_atomic(&dir.join("steps.csv"), &csv_bytes)?;
    let png = dir.join("final.png");
    let tmp = unique_temporary(&png);
    mpcvs_env::io::save_png(&tmp, &result.final_rgb)?;
    std::fs::rename(&tmp, &png).map_err(|e| CliError::io(&png, e))?;
    let gif = dir.join(VIDEO_FILE);
    match &result.video_gif {
        Some(bytes) => write_atomic(&gif, bytes)?,
        None if gif.exists() => std::fs::remove_file(&gif).map_err(|e| CliError::io(&gif, e))?,
        None => {}
    }
    let json =
        serde_json::to_vec_pretty(&result.summary).map_err(|e| CliError::encode("summary", e))?;
    write_atomic(&dir.join("summary.json"), &json)
}

/// Read a finished episode's summary, if there is one.
pub fn read_summary(dir: &Path) -> Option<Summary> {
    let text = std::fs::read_to_string(dir.join("summary.json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// One episode of a benchmark run: the approach's label (its row in the
/// table), the scene and the directory its files go to.
#[derive(Clone, Debug)]
pub struct Job {
    /// The approach's label: its row in the table and its directory under `runs/`.
    pub label: String,
    /// A built-in scene name or an episode file.
    pub scene: String,
    /// The directory the episode's files are written to.
    pub dir: PathBuf,
    /// Whose settings the controller runs with (see [`Summary::origin`]).
    pub origin: String,
}

/// The directory name of a scene: a built-in name, or an episode file's stem.
pub fn scene_dir_name(scene: &str) -> String {
    Path::new(scene)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| scene.to_string())
}

impl Job {
    /// The job of `label` on `scene`, under `out/runs/<label>/<scene>`.
    pub fn new(out: &Path, label: &str, scene: &str) -> Self {
        Job {
            label: label.to_string(),
            scene: scene.to_string(),
            dir: out.join("runs").join(label).join(scene_dir_name(scene)),
            origin: String::new(),
        }
    }

    /// The same job, recording whose settings it runs with.
    pub fn with_origin(mut self, origin: &str) -> Self {
        self.origin = origin.to_string();
        self
    }

    /// True if the episode finished in an earlier run.
    pub fn finished(&self) -> bool {
        read_summary(&self.dir).is_some()
    }
}

/// What every episode of a run shares.
#[derive(Clone, Debug)]
pub struct RunSettings {
    /// The environment of every episode. Its intrinsics are the camera of the
    /// built-in scenes and of episode files that name none; the exact flow is
    /// computed only for controllers that read it.
    pub env: EnvConfig,
    /// The seed of every episode (controller and actuation noise).
    pub seed: u64,
    /// The flow the controllers perceive with (`exact`, `dis`), for the records.
    pub flow: String,
    /// The depth source the controllers perceive with, for the records.
    pub depth: String,
    /// Draw progress bars on stderr.
    pub progress: bool,
    /// Write a video of each episode (`episode.gif`), a frame every this
    /// many steps (at least 1); `None` for no video.
    pub video_every_steps: Option<usize>,
}

/// Builds the controller of a job.
pub type MakeController<'a> =
    dyn Fn(&Job) -> Result<Box<dyn Controller + Send>, CliError> + Sync + 'a;

/// Run `jobs` and write each episode to its directory. With `workers` > 1 the
/// episodes run in parallel on a pool of that many threads (each episode's
/// own parallel loops then share it); with 1 they run one after another on
/// the calling thread's pool. The results do not depend on either. The first
/// error stops the jobs not yet started and is returned.
pub fn run_jobs(
    jobs: &[Job],
    settings: &RunSettings,
    workers: usize,
    make: &MakeController<'_>,
) -> Result<usize, CliError> {
    if let Some(k) = settings.video_every_steps {
        check_every_steps(k)?;
    }
    let multi = MultiProgress::new();
    if !settings.progress {
        multi.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let overall = multi.add(ProgressBar::new(jobs.len() as u64));
    overall.set_style(
        ProgressStyle::with_template("episodes {bar:30} {pos}/{len} [{elapsed_precise}] eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let multi = Arc::new(multi);
    let failed = AtomicBool::new(false);
    let one = |job: &Job| -> Result<(), CliError> {
        if failed.load(Ordering::Relaxed) {
            return Ok(());
        }
        let bar = multi.add(ProgressBar::new(settings.env.max_steps as u64));
        bar.set_style(
            ProgressStyle::with_template("{msg:40} {bar:20} {pos} steps")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.set_message(format!("{} / {}", job.label, job.scene));
        let r = run_job(job, settings, make);
        bar.finish_and_clear();
        overall.inc(1);
        if r.is_err() {
            failed.store(true, Ordering::Relaxed);
        }
        r
    };
    let results: Vec<Result<(), CliError>> = if workers <= 1 {
        // On a pool thread, so that the estimator's parallel loops start on
        // the thread whose CPU time the per-stage timing reads.
        rayon::scope(|_| {
            let mut out = Vec::new();
            for job in jobs {
                let r = one(job);
                let stop = r.is_err();
                out.push(r);
                if stop {
                    break;
                }
            }
            out
        })
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(workers)
            .build()
            .map_err(|e| CliError::Usage(format!("cannot start {workers} workers: {e}")))?;
        pool.install(|| jobs.par_iter().map(one).collect())
    };
    overall.finish();
    for r in results {
        r?;
    }
    Ok(jobs.len())
}

fn run_job(job: &Job, settings: &RunSettings, make: &MakeController<'_>) -> Result<(), CliError> {
    let r = resolve(&job.scene, &settings.env.intrinsics)?;
    let mut controller = make(job)?;
    let config = EnvConfig {
        intrinsics: r.intrinsics,
        ..settings.env.clone()
    }
    .for_inputs(controller.privileged_inputs());
    let mut env = Env::new(&r.scene, r.poses, config)?;
    let mut result = run_episode_with_video(
        controller.as_mut(),
        &mut env,
        &r.label,
        settings.seed,
        settings.video_every_steps,
    )?;
    let s = &mut result.summary;
    s.agent.clone_from(&job.label);
    s.scene_source.clone_from(&job.scene);
    s.flow.clone_from(&settings.flow);
    s.depth.clone_from(&settings.depth);
    s.origin.clone_from(&job.origin);
    write_episode(&job.dir, &result)
}

/// Refuse approach labels that are not one directory name.
pub fn check_label(label: &str) -> Result<(), CliError> {
    let ok = !label.is_empty()
        && label != "."
        && label != ".."
        && !label.contains(['/', '\\', '\0'])
        && label.trim() == label;
    if ok {
        Ok(())
    } else {
        Err(CliError::Usage(format!(
            "approach name `{label}` must be one directory name (no slashes, not empty)"
        )))
    }
}

/// The jobs of one approach, `label`, on `scenes` under `out`, for a
/// controller the runner cannot rebuild from a configuration file (a Python
/// policy). `record` describes the run's settings and is kept beside the
/// episodes in `runs/<label>/settings.json`. With `resume`, finished
/// episodes are kept, provided the record matches the one they ran with;
/// without, every episode of `label` on these scenes runs again, and their
/// old summaries are removed first, so that an interrupted rerun never
/// mixes old and new results.
pub fn approach_jobs(
    out: &Path,
    label: &str,
    scenes: &[String],
    record: &serde_json::Value,
    resume: bool,
) -> Result<Vec<Job>, CliError> {
    check_label(label)?;
    let dir = out.join("runs").join(label);
    std::fs::create_dir_all(&dir).map_err(|e| CliError::io(&dir, e))?;
    let path = dir.join("settings.json");
    let text =
        serde_json::to_string_pretty(record).map_err(|e| CliError::encode("the settings", e))?;
    let jobs: Vec<Job> = scenes
        .iter()
        .map(|s| Job::new(out, label, s).with_origin("python"))
        .collect();
    if resume {
        if let Ok(old) = std::fs::read_to_string(&path)
            && old != text
            && jobs.iter().any(Job::finished)
        {
            return Err(CliError::Usage(format!(
                "{} holds episodes of `{label}` run with other settings ({}); rerun without resume, or use another name",
                dir.display(),
                path.display()
            )));
        }
    } else {
        for j in &jobs {
            let s = j.dir.join("summary.json");
            if s.exists() {
                std::fs::remove_file(&s).map_err(|e| CliError::io(&s, e))?;
            }
        }
    }
    write_atomic(&path, text.as_bytes())?;
    Ok(jobs.into_iter().filter(|j| !j.finished()).collect())
}

//! The gym-like environment: `reset(seed)` and `step(&Twist)`, with
//! Gymnasium's meaning of the step's flags.
//!
//! - `terminated`: the episode reached a terminal state of the task: the
//!   photometric error fell below the convergence threshold, or the camera
//!   collided with the scene. [`Info::reason`] says which.
//! - `truncated`: the step limit cut the episode short.
//! - `reward`: the decrease of the photometric error `E` (mean squared RGB
//!   difference to the goal image, in grey levels squared) over the step,
//!   in units of the convergence threshold:
//!   `r_t = (E_{t-1} - E_t) / convergence_threshold`. An episode's return is
//!   the error it removed, so a controller that converges from `E_0` earns
//!   a little more than `E_0 / convergence_threshold - 1`; it is the same
//!   number in Rust and in the Python package.
//! - The action is a body twist `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s);
//!   each component is clamped to [`Env::action_bounds`] before it is
//!   applied, and [`Info::saturated`] says when that happened.
//!
//! # Example
//!
//! One episode with a constant command, until it ends:
//!
//! ```
//! use mpcvs_env::episodes::builtin_episode;
//! use mpcvs_env::{Env, EnvConfig, Intrinsics, Twist};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let k = Intrinsics::from_hfov(64, 48, 90.0)?;
//! let e = builtin_episode("test-kitchen-b", 0, &k)?;
//! let config = EnvConfig { intrinsics: k, max_steps: 20, ..EnvConfig::default() };
//! let mut env = Env::new(&e.scene, e.episode.poses, config)?;
//! let bounds = env.action_bounds();
//! assert_eq!(bounds.high.to_array(), [1.0; 6]);
//! let (_observation, info) = env.reset(0);
//! assert_eq!(info.step, 0);
//! let forward = Twist::from_array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0]);
//! let last = loop {
//!     let step = env.step(&forward)?;
//!     if step.terminated || step.truncated {
//!         break step;
//!     }
//! };
//! // 20 steps of 1/240 s at 0.1 m/s: 8.3 mm forward, no collision.
//! assert!(last.truncated && last.info.step == 20);
//! # Ok(())
//! # }
//! ```

use std::sync::Arc;

use mpcvs_scenes::Scene;
use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::clock::{Elapsed, Stopwatch};
use crate::dynamics::{CameraBody, DynamicsConfig};
use crate::metrics::photometric_error;
use crate::perturb::{PerturbConfig, Perturbation};
use crate::se3::pose_error;
use crate::{DepthImage, EnvError, FlowField, Intrinsics, Renderer, RgbImage, Twist, exact_flow};

/// Control period of the benchmark protocol: Habitat's 1/240 s physics step.
pub const DEFAULT_DT_S: f64 = 1.0 / 240.0;
/// Episodes are truncated after this many steps.
pub const DEFAULT_MAX_STEPS: usize = 1500;
/// Converged when the photometric error falls below this.
pub const DEFAULT_CONVERGENCE_THRESHOLD: f64 = 500.0;

/// Every parameter of the environment (the benchmark protocol by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// The camera the observations are rendered with.
    pub intrinsics: Intrinsics,
    /// Control period, seconds.
    pub dt_s: f64,
    /// Steps after which an episode is truncated.
    pub max_steps: usize,
    /// Actuator limit per linear component, m/s.
    pub linear_limit_mps: f64,
    /// Actuator limit per angular component, rad/s.
    pub angular_limit_radps: f64,
    /// Standard deviation of the i.i.d. Gaussian actuation noise added to each
    /// of the six commanded components (m/s, rad/s) at every control period,
    /// after the actuator limits. Default 0 (off).
    pub noise_sigma: f64,
    /// The episode converges when the photometric error falls below this
    /// (0..255 intensities squared, see [`crate::metrics::photometric_error`]).
    pub convergence_threshold: f64,
    /// Compute the privileged exact flow to the goal at every step.
    pub privileged_flow: bool,
    /// A collision ends the episode (terminated, reason `collision`).
    /// Default true; with false the camera, which cannot enter the geometry,
    /// slides along it and the episode goes on (as in the original code,
    /// whose kinematic camera never stopped).
    pub terminate_on_collision: bool,
    /// The camera body's physics parameters.
    pub dynamics: DynamicsConfig,
    /// Perturbations of the actuation, the images and the calibration (see
    /// [`crate::perturb`]). Default: none. A configuration file of an
    /// unperturbed run does not list it.
    #[serde(skip_serializing_if = "PerturbConfig::is_default")]
    pub perturb: PerturbConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            intrinsics: Intrinsics::default(),
            dt_s: DEFAULT_DT_S,
            max_steps: DEFAULT_MAX_STEPS,
            linear_limit_mps: 1.0,
            angular_limit_radps: 1.0,
            noise_sigma: 0.0,
            convergence_threshold: DEFAULT_CONVERGENCE_THRESHOLD,
            privileged_flow: true,
            terminate_on_collision: true,
            dynamics: DynamicsConfig::default(),
            perturb: PerturbConfig::default(),
        }
    }
}

/// The box the actuators clamp each command into: component by component,
/// `low <= twist <= high` (m/s for the linear part, rad/s for the angular).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionBounds {
    /// The smallest command each component executes.
    pub low: Twist,
    /// The largest command each component executes.
    pub high: Twist,
}

impl EnvConfig {
    /// This configuration, computing the privileged exact flow to the goal (a
    /// full exact-flow pass per step) only if `needs` reads it.
    pub fn for_inputs(mut self, needs: PrivilegedInputs) -> Self {
        self.privileged_flow &= needs.flow_to_goal;
        self
    }

    /// The actuator limits as a box of twists.
    pub fn action_bounds(&self) -> ActionBounds {
        let (v, w) = (self.linear_limit_mps, self.angular_limit_radps);
        ActionBounds {
            low: Twist::from_array([-v, -v, -v, -w, -w, -w]),
            high: Twist::from_array([v, v, v, w, w, w]),
        }
    }

    /// Reject values no experiment can mean.
    pub fn validate(&self) -> Result<(), EnvError> {
        self.intrinsics.validate()?;
        let bad = |field: &str, message: String| {
            Err(EnvError::Config {
                field: field.to_string(),
                message,
            })
        };
        if !(self.dt_s.is_finite() && self.dt_s > 0.0 && self.dt_s <= 1.0) {
            return bad("dt_s", format!("{} must be in (0, 1] s", self.dt_s));
        }
        if self.max_steps == 0 {
            return bad("max_steps", "must be at least 1".into());
        }
        for (f, v) in [
            ("linear_limit_mps", self.linear_limit_mps),
            ("angular_limit_radps", self.angular_limit_radps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("{v} must be finite and > 0"));
            }
        }
        if !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0) {
            return bad(
                "noise_sigma",
                format!("{} must be finite and >= 0", self.noise_sigma),
            );
        }
        if !(self.convergence_threshold.is_finite() && self.convergence_threshold > 0.0) {
            return bad(
                "convergence_threshold",
                format!("{} must be finite and > 0", self.convergence_threshold),
            );
        }
        self.perturb.validate()
    }
}

/// Initial and goal camera poses in a scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodePoses {
    /// Where the episode starts (`world_from_camera` at reset).
    pub world_from_initial: Isometry3<f64>,
    /// Where the goal image is rendered from.
    pub world_from_goal: Isometry3<f64>,
}

/// What an agent may not see on a real robot: depth, exact flow, poses.
#[derive(Clone, Debug)]
pub struct Privileged {
    /// The rendered depth of the current view.
    pub depth: DepthImage,
    /// The rendered depth of the goal view.
    pub goal_depth: Arc<DepthImage>,
    /// Exact flow `F(I_t, I*)` from the current to the goal view, if enabled.
    pub flow_to_goal: Option<FlowField>,
    /// The current camera pose.
    pub world_from_camera: Isometry3<f64>,
    /// The goal camera pose.
    pub world_from_goal: Isometry3<f64>,
}

/// Which parts of [`Privileged`] a controller reads. The simulator always
/// provides them; a caller that does not (the Python package's environment
/// without `privileged=True`, a robot) asks a controller this before giving
/// it an observation, and the environment computes the exact flow only when
/// it is asked for ([`EnvConfig::privileged_flow`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PrivilegedInputs {
    /// The rendered depth of the current view (`privileged.depth`).
    pub depth: bool,
    /// The exact flow to the goal (`privileged.flow_to_goal`).
    pub flow_to_goal: bool,
    /// The camera pose (`privileged.world_from_camera`).
    pub pose: bool,
}

impl PrivilegedInputs {
    /// True if the agent reads nothing privileged.
    pub fn none(&self) -> bool {
        !(self.depth || self.flow_to_goal || self.pose)
    }
}

/// What the agent sees.
#[derive(Clone, Debug)]
pub struct Observation {
    /// The current view.
    pub rgb: RgbImage,
    /// The goal view.
    pub goal_rgb: Arc<RgbImage>,
    /// The camera both views are rendered with, as the agent is told it is:
    /// off from the true one under `perturb.calibration_error`.
    pub intrinsics: Intrinsics,
    /// The control period the next command will be applied for, seconds.
    pub dt_s: f64,
    /// Steps taken so far in this episode.
    pub step: usize,
    /// The previous command as the actuator executed it: clamped to the
    /// limits, without the actuation noise or any other actuation
    /// perturbation (which a robot cannot know). None right after reset.
    /// Flow depth and warm starts need this, not the raw command: a
    /// saturated command overstates the motion.
    pub executed: Option<Twist>,
    /// What only a simulator knows (see [`Privileged`]).
    pub privileged: Privileged,
}

/// Why an episode ended. `Converged` and `Collision` terminate it,
/// `StepLimit` truncates it; `NonFiniteCommand` is what a runner records
/// when it stops on a command the environment refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// The photometric error fell below the convergence threshold.
    Converged,
    /// The episode reached its step limit.
    StepLimit,
    /// The camera touched the scene (with `terminate_on_collision`).
    Collision,
    /// The agent gave a command with a NaN or infinite component.
    NonFiniteCommand,
}

impl StopReason {
    /// The kebab-case spelling used in results files.
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::Converged => "converged",
            StopReason::StepLimit => "step-limit",
            StopReason::Collision => "collision",
            StopReason::NonFiniteCommand => "non-finite-command",
        }
    }
}

/// Diagnostics after `reset` or a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Info {
    /// Steps taken so far in this episode (0 after reset).
    pub step: usize,
    /// The camera pose after the step.
    pub world_from_camera: Isometry3<f64>,
    /// Distance between the camera and goal centres, metres.
    pub t_error_m: f64,
    /// Angle of the rotation between the camera and goal, degrees.
    pub r_error_deg: f64,
    /// Photometric error of the current view against the goal view
    /// (see [`crate::metrics::photometric_error`]).
    pub photometric_error: f64,
    /// The command as the agent gave it.
    pub commanded: Twist,
    /// The command after actuator limits, before noise.
    pub limited: Twist,
    /// What the body actually flew: the limited command after the actuation
    /// perturbations (latency, gain and bias, correlated noise) and the
    /// i.i.d. noise.
    pub applied: Twist,
    /// True if any component hit its actuator limit.
    pub saturated: bool,
    /// True if the camera touched the scene during the step.
    pub collided: bool,
    /// Camera-centre displacement of this step, metres.
    pub displacement_m: f64,
    /// Why the episode ended, if it did.
    pub reason: Option<StopReason>,
}

/// The result of one `step`.
#[derive(Clone, Debug)]
pub struct Step {
    /// What the agent sees after the step.
    pub observation: Observation,
    /// `(E_{t-1} - E_t) / convergence_threshold` (see the module docs).
    pub reward: f64,
    /// A terminal state: converged or collided ([`Info::reason`] says which).
    pub terminated: bool,
    /// The step limit ended the episode.
    pub truncated: bool,
    /// Diagnostics of the step.
    pub info: Info,
}

/// A visual-servoing episode in one scene.
pub struct Env {
    config: EnvConfig,
    renderer: Renderer,
    body: CameraBody,
    poses: EpisodePoses,
    goal_rgb: Arc<RgbImage>,
    goal_depth: Arc<DepthImage>,
    /// The goal image as the agent sees it (the rendered one unless the
    /// images are perturbed).
    goal_seen: Arc<RgbImage>,
    noise: Normal<f64>,
    perturbation: Perturbation,
    rng: ChaCha12Rng,
    step: usize,
    /// The photometric error of the last observation, for the reward; None
    /// before the first reset.
    last_photometric: Option<f64>,
    done: bool,
    /// What rendering the last observation took.
    last_render: Elapsed,
}

impl Env {
    /// Build the environment: prepares the renderer and the physics world and
    /// renders the goal view.
    pub fn new(scene: &Scene, poses: EpisodePoses, config: EnvConfig) -> Result<Self, EnvError> {
        config.validate()?;
        let renderer = Renderer::new(scene)?;
        let body = CameraBody::new(scene, poses.world_from_initial, &config.dynamics)?;
        let goal = renderer.render(&poses.world_from_goal, &config.intrinsics);
        let noise = Normal::new(0.0, config.noise_sigma).map_err(|e| EnvError::Config {
            field: "noise_sigma".into(),
            message: e.to_string(),
        })?;
        let perturbation = Perturbation::new(&config.perturb, config.dt_s, &config.intrinsics);
        let goal_rgb = Arc::new(goal.rgb);
        Ok(Env {
            config,
            renderer,
            body,
            poses,
            goal_seen: Arc::clone(&goal_rgb),
            goal_rgb,
            goal_depth: Arc::new(goal.depth),
            noise,
            perturbation,
            rng: ChaCha12Rng::seed_from_u64(0),
            step: 0,
            last_photometric: None,
            done: false,
            last_render: Elapsed::default(),
        })
    }

    /// The box the actuators clamp each command into.
    pub fn action_bounds(&self) -> ActionBounds {
        self.config.action_bounds()
    }

    /// The environment's configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The episode's initial and goal poses.
    pub fn poses(&self) -> &EpisodePoses {
        &self.poses
    }

    /// The renderer of the episode's scene.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// What rendering the last observation took (RGB and depth, and the
    /// privileged exact flow when configured): CPU time of the calling
    /// thread and wall time, ms. Zero before the first reset.
    pub fn last_render_time(&self) -> Elapsed {
        self.last_render
    }

    /// Start the episode again from the initial pose; `seed` seeds the
    /// actuation noise and every perturbation.
    pub fn reset(&mut self, seed: u64) -> (Observation, Info) {
        self.body.set_pose(self.poses.world_from_initial);
        self.rng = ChaCha12Rng::seed_from_u64(seed);
        let c = &self.config;
        let bounds = c.action_bounds().high.to_array();
        self.perturbation.reset(seed, bounds, &c.intrinsics);
        self.goal_seen = if self.perturbation.perturbs_images() {
            Arc::new(self.perturbation.goal_image(&self.goal_rgb))
        } else {
            Arc::clone(&self.goal_rgb)
        };
        self.step = 0;
        self.done = false;
        let (observation, photometric) = self.observe(None);
        self.last_photometric = Some(photometric);
        let pose = self.body.pose();
        let (t_error_m, r_error_deg) = pose_error(&pose, &self.poses.world_from_goal);
        let info = Info {
            step: 0,
            world_from_camera: pose,
            t_error_m,
            r_error_deg,
            photometric_error: photometric,
            commanded: Twist::ZERO,
            limited: Twist::ZERO,
            applied: Twist::ZERO,
            saturated: false,
            collided: false,
            displacement_m: 0.0,
            reason: None,
        };
        (observation, info)
    }

    /// Apply a body twist for one control period. A non-finite command is an
    /// error and leaves the state unchanged.
    pub fn step(&mut self, command: &Twist) -> Result<Step, EnvError> {
        let Some(previous_photometric) = self.last_photometric else {
            return Err(EnvError::State(
                "the episode has not started; call reset before the first step".into(),
            ));
        };
        if self.done {
            return Err(EnvError::State(
                "the episode has ended; call reset before step".into(),
            ));
        }
        if !command.is_finite() {
            return Err(EnvError::NonFiniteCommand(command.to_array()));
        }
        let (limited, saturated) = command.clamped(
            self.config.linear_limit_mps,
            self.config.angular_limit_radps,
        );
        let flown = self.perturbation.actuate(limited);
        let applied = if self.config.noise_sigma > 0.0 {
            let mut a = flown.to_array();
            for v in a.iter_mut() {
                *v += self.noise.sample(&mut self.rng);
            }
            Twist::from_array(a)
        } else {
            flown
        };
        let before = self.body.pose();
        let outcome = self.body.step(&applied, self.config.dt_s)?;
        self.step += 1;
        let (observation, photometric) = self.observe(Some(limited));
        let pose = outcome.world_from_camera;
        let (t_error_m, r_error_deg) = pose_error(&pose, &self.poses.world_from_goal);
        let reason = if photometric < self.config.convergence_threshold {
            Some(StopReason::Converged)
        } else if outcome.collided && self.config.terminate_on_collision {
            Some(StopReason::Collision)
        } else if self.step >= self.config.max_steps {
            Some(StopReason::StepLimit)
        } else {
            None
        };
        let terminated = matches!(reason, Some(StopReason::Converged | StopReason::Collision));
        let truncated = reason == Some(StopReason::StepLimit);
        self.done = reason.is_some();
        let reward = (previous_photometric - photometric) / self.config.convergence_threshold;
        self.last_photometric = Some(photometric);
        Ok(Step {
            observation,
            reward,
            terminated,
            truncated,
            info: Info {
                step: self.step,
                world_from_camera: pose,
                t_error_m,
                r_error_deg,
                photometric_error: photometric,
                commanded: *command,
                limited,
                applied,
                saturated,
                collided: outcome.collided,
                displacement_m: (pose.translation.vector - before.translation.vector).norm(),
                reason,
            },
        })
    }

    fn observe(&mut self, executed: Option<Twist>) -> (Observation, f64) {
        let clock = Stopwatch::start();
        let pose = self.body.pose();
        let k = &self.config.intrinsics;
        let frame = self.renderer.render(&pose, k);
        let flow_to_goal = if self.config.privileged_flow {
            exact_flow(
                &frame.depth,
                &pose,
                &self.goal_depth,
                &self.poses.world_from_goal,
                k,
            )
            .ok()
        } else {
            None
        };
        self.last_render = clock.elapsed();
        // Both images come from the same intrinsics, so sizes always match.
        // The clean views decide convergence: the task stays the benchmark's
        // whatever the agent sees.
        let photometric = photometric_error(&frame.rgb, &self.goal_rgb).unwrap_or(f64::INFINITY);
        let rgb = if self.perturbation.perturbs_images() {
            self.perturbation.view(&frame.rgb)
        } else {
            frame.rgb
        };
        (
            Observation {
                rgb,
                goal_rgb: Arc::clone(&self.goal_seen),
                intrinsics: self.perturbation.seen_intrinsics(),
                dt_s: self.config.dt_s,
                step: self.step,
                executed,
                privileged: Privileged {
                    depth: frame.depth,
                    goal_depth: Arc::clone(&self.goal_depth),
                    flow_to_goal,
                    world_from_camera: pose,
                    world_from_goal: self.poses.world_from_goal,
                },
            },
            photometric,
        )
    }
}

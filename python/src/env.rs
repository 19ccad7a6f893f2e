//! `mpcvs._core.Env`: the Rust environment for the Gymnasium wrapper
//! (`mpcvs.ServoEnv`), which adds the spaces, seeding and input checks.

use std::sync::{Arc, Mutex};

use mpcvs_env::io::{abs_diff, image_grid};
use mpcvs_env::{Env, EnvConfig, Info, Intrinsics, RgbImage, Step, Twist};
use mpcvs_experiments::resolve::{is_episode_file, resolve_episode};
use numpy::{PyArray3, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{PrivilegedView, info_dict, intrinsics_dict, observation_dict, rgb_array};
use crate::errors::{cli_error, env_error, guard, parse_perturb};
use crate::pool::pool;

/// An episode ready to run: the environment and where it came from.
struct Episode {
    env: Env,
    /// The scene as given (a built-in name or an episode file).
    source: String,
    /// The scene's name (the file's stem for episode files).
    label: String,
    index: u32,
}

/// What a reset or a step returns before it becomes Python objects.
struct Outcome {
    rgb: RgbImage,
    goal_rgb: Arc<RgbImage>,
    world_from_goal: nalgebra::Isometry3<f64>,
    /// The camera as the agent is told it is (off the true one under a
    /// calibration error).
    intrinsics: Intrinsics,
    executed: Option<Twist>,
    privileged: Option<PrivilegedView>,
    info: Info,
    reward: f64,
    terminated: bool,
    truncated: bool,
}

struct State {
    episode: Episode,
    /// The last observed image and the goal, kept for `render` when
    /// rendering is on.
    frame: Option<(RgbImage, Arc<RgbImage>)>,
}

/// The intrinsics for `width` x `height` (512x384 by default) at 90 deg.
fn camera(width: Option<u32>, height: Option<u32>) -> PyResult<Intrinsics> {
    Intrinsics::from_hfov(
        width.unwrap_or(mpcvs_env::camera::DEFAULT_WIDTH),
        height.unwrap_or(mpcvs_env::camera::DEFAULT_HEIGHT),
        mpcvs_env::camera::DEFAULT_HFOV_DEG,
    )
    .map_err(env_error)
}

fn load(scene: &str, index: u32, config: &EnvConfig) -> PyResult<Episode> {
    let r = resolve_episode(scene, index, &config.intrinsics).map_err(cli_error)?;
    let k = config.intrinsics;
    if r.intrinsics.width != k.width || r.intrinsics.height != k.height {
        return Err(PyValueError::new_err(format!(
            "{scene} sets a {}x{} camera, this environment is {}x{}: its observation space cannot change",
            r.intrinsics.width, r.intrinsics.height, k.width, k.height
        )));
    }
    let config = EnvConfig {
        intrinsics: r.intrinsics,
        ..config.clone()
    };
    let env = Env::new(&r.scene, r.poses, config).map_err(env_error)?;
    Ok(Episode {
        env,
        source: scene.to_string(),
        label: r.label,
        index,
    })
}

/// A visual-servoing episode (the Rust `mpcvs_env::Env`) seen from Python.
#[pyclass(module = "mpcvs._core", name = "Env")]
pub struct PyEnv {
    state: Mutex<State>,
    config: EnvConfig,
    privileged: bool,
    keep_frames: bool,
}

impl PyEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn outcome_from_step(&self, s: Step) -> Outcome {
        let o = s.observation;
        Outcome {
            privileged: self.privileged.then_some(PrivilegedView {
                depth: o.privileged.depth,
                goal_depth: Some(o.privileged.goal_depth),
                flow_to_goal: o.privileged.flow_to_goal,
                flow_zeroed: true,
            }),
            rgb: o.rgb,
            goal_rgb: o.goal_rgb,
            world_from_goal: o.privileged.world_from_goal,
            intrinsics: o.intrinsics,
            executed: o.executed,
            info: s.info,
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
        }
    }

    fn to_python<'py>(
        &self,
        py: Python<'py>,
        o: Outcome,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let info = info_dict(
            py,
            &o.info,
            &self.config,
            &o.intrinsics,
            self.privileged.then_some(&o.world_from_goal),
        )?;
        let obs = observation_dict(py, o.rgb, &o.goal_rgb, o.executed, o.privileged)?;
        Ok((obs, info))
    }
}

#[pymethods]
impl PyEnv {
    /// `Env(scene, privileged=False, width=None, height=None, noise_sigma=0.0,
    /// max_steps=1500, episode=0, render=False, perturb=None)`; `perturb` is
    /// the JSON text of the environment's perturbations.
    ///
    /// `scene`: a built-in scene name or an episode `.toml` file. `width` and
    /// `height` default to the file's camera, else 512x384 (90 deg). `render`
    /// keeps the last image for `render()`.
    #[new]
    #[pyo3(signature = (scene, privileged=false, width=None, height=None, noise_sigma=0.0, max_steps=mpcvs_env::env::DEFAULT_MAX_STEPS, episode=0, render=false, perturb=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        scene: String,
        privileged: bool,
        width: Option<u32>,
        height: Option<u32>,
        noise_sigma: f64,
        max_steps: usize,
        episode: u32,
        render: bool,
        perturb: Option<String>,
    ) -> PyResult<Self> {
        let mut k = camera(width, height)?;
        if is_episode_file(&scene) && width.is_none() && height.is_none() {
            // The file's own camera, if it sets one.
            let r = resolve_episode(&scene, episode, &k).map_err(cli_error)?;
            k = r.intrinsics;
        }
        let config = EnvConfig {
            intrinsics: k,
            noise_sigma,
            max_steps,
            privileged_flow: privileged,
            perturb: parse_perturb(perturb.as_deref())?,
            ..EnvConfig::default()
        };
        config.validate().map_err(env_error)?;
        let pool = pool()?;
        let loaded = py.detach(|| pool.install(|| guard(|| load(&scene, episode, &config))))??;
        Ok(PyEnv {
            state: Mutex::new(State {
                episode: loaded,
                frame: None,
            }),
            config,
            privileged,
            keep_frames: render,
        })
    }

    /// Start an episode: `(obs, info)`. `scene` and `episode` switch to
    /// another episode first (same image size); on any error the
    /// environment stays as it was.
    #[pyo3(signature = (seed, scene=None, episode=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: u64,
        scene: Option<String>,
        episode: Option<u32>,
    ) -> PyResult<(Bound<'py, PyDict>, Bound<'py, PyDict>)> {
        let pool = pool()?;
        let outcome = py.detach(|| {
            pool.install(|| {
                guard(|| -> PyResult<_> {
                    let mut state = self.lock();
                    let current = &state.episode;
                    // A scene named starts at its episode 0 unless another
                    // is asked for; no scene keeps the current one.
                    let index = match (&scene, episode) {
                        (_, Some(k)) => k,
                        (Some(_), None) => 0,
                        (None, None) => current.index,
                    };
                    let source = scene.unwrap_or_else(|| current.source.clone());
                    if source != current.source || index != current.index {
                        state.episode = load(&source, index, &self.config)?;
                    }
                    let (obs, info) = state.episode.env.reset(seed);
                    state.frame = self
                        .keep_frames
                        .then(|| (obs.rgb.clone(), Arc::clone(&obs.goal_rgb)));
                    Ok(Outcome {
                        privileged: self.privileged.then_some(PrivilegedView {
                            depth: obs.privileged.depth,
                            goal_depth: Some(obs.privileged.goal_depth),
                            flow_to_goal: obs.privileged.flow_to_goal,
                            flow_zeroed: true,
                        }),
                        rgb: obs.rgb,
                        goal_rgb: obs.goal_rgb,
                        world_from_goal: obs.privileged.world_from_goal,
                        intrinsics: obs.intrinsics,
                        executed: None,
                        info,
                        reward: 0.0,
                        terminated: false,
                        truncated: false,
                    })
                })
            })
        })??;
        guard(|| self.to_python(py, outcome))?
    }

    /// One control period with the body twist `action` (float64, shape (6,)):
    /// `(obs, reward, terminated, truncated, info)`. A non-finite action is
    /// a `ValueError` and changes nothing; a step after the episode ended is
    /// a `RuntimeError`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(Bound<'py, PyDict>, f64, bool, bool, Bound<'py, PyDict>)> {
        let a: [f64; 6] = action.as_slice()?.try_into().map_err(|_| {
            PyValueError::new_err(format!(
                "the action must have shape (6,), got {:?}",
                action.shape()
            ))
        })?;
        let pool = pool()?;
        let outcome = py.detach(|| {
            pool.install(|| {
                guard(|| -> PyResult<_> {
                    let mut state = self.lock();
                    let s = state
                        .episode
                        .env
                        .step(&Twist::from_array(a))
                        .map_err(env_error)?;
                    if self.keep_frames {
                        let o = &s.observation;
                        state.frame = Some((o.rgb.clone(), Arc::clone(&o.goal_rgb)));
                    }
                    Ok(self.outcome_from_step(s))
                })
            })
        })??;
        let (reward, terminated, truncated) =
            (outcome.reward, outcome.terminated, outcome.truncated);
        let (obs, info) = self.to_python(py, outcome)?;
        Ok((obs, reward, terminated, truncated, info))
    }

    /// The current image, the goal image and their absolute difference side
    /// by side, `(H, 3W, 3)` uint8; `None` unless made with `render=True` or
    /// before the first reset.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray3<u8>>>> {
        let pool = pool()?;
        let strip = py.detach(|| {
            pool.install(|| {
                guard(|| -> PyResult<Option<RgbImage>> {
                    let state = self.lock();
                    let Some((frame, goal)) = state.frame.as_ref() else {
                        return Ok(None);
                    };
                    let diff = abs_diff(frame, goal).map_err(env_error)?;
                    Ok(Some(image_grid(&[frame, goal, &diff], 3, 0)))
                })
            })
        })??;
        strip.map(|s| rgb_array(py, s)).transpose()
    }

    /// `n` steps with `action` timed inside Rust (`Env::step` alone, no
    /// conversion to Python), resetting with `seed` 0 when an episode ends:
    /// seconds per step. For the package's step-overhead benchmark.
    fn _bench_rust_steps(
        &self,
        py: Python<'_>,
        action: PyReadonlyArray1<'_, f64>,
        n: usize,
    ) -> PyResult<Vec<f64>> {
        let a: [f64; 6] = action
            .as_slice()?
            .try_into()
            .map_err(|_| PyValueError::new_err("the action must have shape (6,)"))?;
        let pool = pool()?;
        py.detach(|| {
            pool.install(|| {
                guard(|| -> PyResult<Vec<f64>> {
                    let mut state = self.lock();
                    let env = &mut state.episode.env;
                    let mut times = Vec::with_capacity(n);
                    for _ in 0..n {
                        let t0 = std::time::Instant::now();
                        let s = env.step(&Twist::from_array(a)).map_err(env_error)?;
                        times.push(t0.elapsed().as_secs_f64());
                        if s.terminated || s.truncated {
                            env.reset(0);
                        }
                    }
                    Ok(times)
                })
            })
        })?
    }

    /// The camera: `{"fx", "fy", "cx", "cy", "width", "height"}`.
    #[getter]
    fn intrinsics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        intrinsics_dict(py, &self.config.intrinsics)
    }

    /// The box the actuators clamp each command into, `(low, high)`: two
    /// lists `[vx, vy, vz, wx, wy, wz]` in m/s and rad/s.
    #[getter]
    fn action_bounds(&self) -> ([f64; 6], [f64; 6]) {
        let b = self.config.action_bounds();
        (b.low.to_array(), b.high.to_array())
    }

    /// Actuator limit per linear component, m/s.
    #[getter]
    fn linear_limit_mps(&self) -> f64 {
        self.config.linear_limit_mps
    }

    /// Actuator limit per angular component, rad/s.
    #[getter]
    fn angular_limit_radps(&self) -> f64 {
        self.config.angular_limit_radps
    }

    /// Control period, s.
    #[getter]
    fn dt_s(&self) -> f64 {
        self.config.dt_s
    }

    #[getter]
    fn max_steps(&self) -> usize {
        self.config.max_steps
    }

    #[getter]
    fn noise_sigma(&self) -> f64 {
        self.config.noise_sigma
    }

    /// The photometric error below which an episode has converged.
    #[getter]
    fn convergence_threshold(&self) -> f64 {
        self.config.convergence_threshold
    }

    #[getter]
    fn privileged(&self) -> bool {
        self.privileged
    }

    /// The scene as given (a built-in name or an episode file).
    #[getter]
    fn scene(&self) -> String {
        self.lock().episode.source.clone()
    }

    /// The scene's name (an episode file's stem).
    #[getter]
    fn scene_name(&self) -> String {
        self.lock().episode.label.clone()
    }

    /// The index of the episode among the scene's sampled ones.
    #[getter]
    fn episode(&self) -> u32 {
        self.lock().episode.index
    }

    fn __repr__(&self) -> String {
        let k = self.config.intrinsics;
        format!(
            "mpcvs._core.Env(scene={:?}, episode={}, {}x{}, privileged={})",
            self.scene(),
            self.episode(),
            k.width,
            k.height,
            if self.privileged { "True" } else { "False" }
        )
    }
}

//! `mpcvs._core.benchmark`: a Python policy through the benchmark's runner,
//! and `report`, the table of everything a results directory holds.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

use mpcvs_env::{DepthImage, EnvConfig, Info, Observation, PrivilegedInputs, Twist};
use mpcvs_experiments::CliError;
use mpcvs_experiments::commands::shared::test_scenes;
use mpcvs_experiments::report::write_reports;
use mpcvs_experiments::resolve::is_episode_file;
use mpcvs_experiments::runner::{
    ActError, Controller, Job, RunSettings, approach_jobs, read_summary, run_jobs,
};
use mpcvs_experiments::video::check_every_steps;
use mpcvs_perception::depth::{DepthConfig, DepthKind};
use mpcvs_perception::servo::{FlowKind, Perception, PerceptionConfig};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::convert::{PrivilegedView, info_dict, observation_dict};
use crate::errors::{cli_error, env_error, guard, perception_error, scene_error};
use crate::pool::pool;

/// What the policies of one benchmark share with the call that runs them.
struct Shared {
    /// Set when the caller was interrupted: the next `act` stops the run.
    cancel: AtomicBool,
    /// The first Python exception, re-raised when the run has stopped.
    error: Mutex<Option<PyErr>>,
}

impl Shared {
    fn abort(&self, e: PyErr) -> ActError {
        let message = e.to_string();
        let mut slot = self.error.lock().unwrap_or_else(|p| p.into_inner());
        slot.get_or_insert(e);
        ActError::Abort(message)
    }
}

/// A Python object with `reset(seed)` and `act(obs, info)`, as a runner
/// controller. With an estimated flow or depth, the observation's
/// `flow_to_goal` and `depth` hold what the agents' perception estimates.
struct PyPolicy {
    policy: Py<PyAny>,
    name: String,
    perception: Option<Perception>,
    config: EnvConfig,
    shared: Arc<Shared>,
}

/// Metric depth from an estimate of inverse depth (0 where invalid).
fn depth_from_estimate(
    k: &mpcvs_env::Intrinsics,
    e: &mpcvs_perception::depth::DepthEstimate,
) -> DepthImage {
    let depth_m = e
        .inverse_depth_per_m
        .iter()
        .zip(&e.valid)
        .map(|(&rho, &ok)| if ok && rho > 0.0 { 1.0 / rho } else { 0.0 })
        .collect::<Vec<f32>>();
    DepthImage {
        width: k.width,
        height: k.height,
        valid: depth_m.iter().map(|&z| z > 0.0).collect(),
        depth_m,
    }
}

impl Controller for PyPolicy {
    fn name(&self) -> String {
        self.name.clone()
    }

    /// The policy sees every privileged observation; the exact flow to the
    /// goal is computed only when no estimator stands in for it.
    fn privileged_inputs(&self) -> PrivilegedInputs {
        PrivilegedInputs {
            depth: true,
            flow_to_goal: self
                .perception
                .as_ref()
                .is_none_or(|p| p.privileged_inputs().flow_to_goal),
            pose: true,
        }
    }

    fn reset(&mut self, seed: u64) -> Result<(), ActError> {
        if let Some(p) = self.perception.as_mut() {
            p.reset();
        }
        Python::attach(|py| {
            let policy = self.policy.bind(py);
            if policy.hasattr("reset")? {
                policy.call_method1("reset", (seed,))?;
            }
            Ok(())
        })
        .map_err(|e| self.shared.abort(e))
    }

    fn act(&mut self, obs: &Observation, info: &Info) -> Result<Twist, ActError> {
        if self.shared.cancel.load(Ordering::Relaxed) {
            return Err(ActError::Abort("interrupted".into()));
        }
        let view = match self.perception.as_mut() {
            Some(p) => {
                let percept = p
                    .perceive(obs)
                    .map_err(|e| ActError::Episode(e.to_string()))?;
                PrivilegedView {
                    depth: depth_from_estimate(&obs.intrinsics, &percept.depth),
                    goal_depth: None,
                    flow_to_goal: Some(percept.flow_to_goal),
                    flow_zeroed: false,
                }
            }
            None => PrivilegedView {
                depth: obs.privileged.depth.clone(),
                goal_depth: Some(Arc::clone(&obs.privileged.goal_depth)),
                flow_to_goal: obs.privileged.flow_to_goal.clone(),
                flow_zeroed: true,
            },
        };
        Python::attach(|py| {
            let o = observation_dict(py, obs.rgb.clone(), &obs.goal_rgb, obs.executed, Some(view))?;
            let i = info_dict(
                py,
                info,
                &self.config,
                &obs.intrinsics,
                Some(&obs.privileged.world_from_goal),
            )?;
            let r = self.policy.bind(py).call_method1("act", (o, i))?;
            let v: Vec<f64> = r.extract().map_err(|_| {
                PyValueError::new_err(format!(
                    "{}.act returned {}, not 6 numbers",
                    self.name,
                    r.repr().map(|s| s.to_string()).unwrap_or_default()
                ))
            })?;
            let a: [f64; 6] = v.try_into().map_err(|v: Vec<f64>| {
                PyValueError::new_err(format!(
                    "{}.act returned {} numbers, not 6 (vx, vy, vz, wx, wy, wz)",
                    self.name,
                    v.len()
                ))
            })?;
            Ok(Twist::from_array(a))
        })
        .map_err(|e| self.shared.abort(e))
    }

    /// With estimated flow, the video shows the estimate the policy got.
    fn perceived_flow_to_goal(&self) -> Option<&mpcvs_env::FlowField> {
        self.perception.as_ref().and_then(|p| p.last_flow_to_goal())
    }
}

/// A JSON value as a Python object.
fn from_json<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let json = py.import("json")?;
    let text = serde_json::to_string(v)
        .map_err(|e| PyValueError::new_err(format!("cannot encode a summary: {e}")))?;
    json.call_method1("loads", (text,))
}

fn check_scene(scene: &str) -> PyResult<()> {
    if is_episode_file(scene) {
        mpcvs_scenes::episode::load_episode(std::path::Path::new(scene))
            .map(|_| ())
            .map_err(scene_error)
    } else {
        mpcvs_scenes::builtin::find(scene)
            .map(|_| ())
            .map_err(scene_error)
    }
}

/// Run `make_policy()`'s policies on the benchmark episodes and write
/// `out/runs/<name>/<scene>/` as `mpcvs reproduce` does; returns the
/// episodes' summaries. Ctrl-C stops the run after the current step.
#[pyfunction]
#[pyo3(signature = (make_policy, name, out, scenes=None, flow="exact".to_string(), depth="exact".to_string(), width=None, height=None, noise_sigma=0.0, max_steps=mpcvs_env::env::DEFAULT_MAX_STEPS, seed=0, resume=false, progress=true, perturb=None, video_every_steps=None))]
#[allow(clippy::too_many_arguments)]
pub fn benchmark<'py>(
    py: Python<'py>,
    make_policy: Py<PyAny>,
    name: String,
    out: PathBuf,
    scenes: Option<Vec<String>>,
    flow: String,
    depth: String,
    width: Option<u32>,
    height: Option<u32>,
    noise_sigma: f64,
    max_steps: usize,
    seed: u64,
    resume: bool,
    progress: bool,
    perturb: Option<String>,
    video_every_steps: Option<usize>,
) -> PyResult<Bound<'py, PyList>> {
    if !make_policy.bind(py).is_callable() {
        return Err(PyValueError::new_err(
            "make_policy must be callable: a class or function that returns an object with reset(seed) and act(obs, info)",
        ));
    }
    // The runner's own check, before anything is written.
    if let Some(k) = video_every_steps {
        check_every_steps(k).map_err(cli_error)?;
    }
    let flow_kind = FlowKind::parse(&flow).map_err(perception_error)?;
    let depth_kind = DepthKind::parse(&depth).map_err(perception_error)?;
    let scenes = scenes.unwrap_or_else(test_scenes);
    if scenes.is_empty() {
        return Err(PyValueError::new_err("scenes is empty"));
    }
    for s in &scenes {
        check_scene(s)?;
    }
    let k = mpcvs_env::Intrinsics::from_hfov(
        width.unwrap_or(mpcvs_env::camera::DEFAULT_WIDTH),
        height.unwrap_or(mpcvs_env::camera::DEFAULT_HEIGHT),
        mpcvs_env::camera::DEFAULT_HFOV_DEG,
    )
    .map_err(env_error)?;
    let env = EnvConfig {
        intrinsics: k,
        noise_sigma,
        max_steps,
        perturb: crate::errors::parse_perturb(perturb.as_deref())?,
        ..EnvConfig::default()
    };
    env.validate().map_err(env_error)?;
    let perception_config =
        (flow_kind != FlowKind::Exact || depth_kind != DepthKind::Exact).then(|| {
            PerceptionConfig {
                flow: flow_kind,
                depth: DepthConfig {
                    kind: depth_kind,
                    ..DepthConfig::default()
                },
                ..PerceptionConfig::default()
            }
        });
    let mut record = serde_json::json!({
        "controller": "python",
        "flow": flow,
        "depth": depth,
        "width": k.width,
        "height": k.height,
        "noise_sigma": noise_sigma,
        "max_steps": max_steps,
        "seed": seed,
    });
    // Listed only when set, so that an unperturbed run's record is as before.
    if !env.perturb.is_default()
        && let Some(r) = record.as_object_mut()
    {
        r.insert("perturb".into(), serde_json::json!(env.perturb));
    }
    let jobs = approach_jobs(&out, &name, &scenes, &record, resume).map_err(cli_error)?;
    let settings = RunSettings {
        env,
        seed,
        flow,
        depth,
        progress,
        video_every_steps,
    };
    let shared = Arc::new(Shared {
        cancel: AtomicBool::new(false),
        error: Mutex::new(None),
    });
    let make = |_: &Job| -> Result<Box<dyn Controller + Send>, CliError> {
        let policy = Python::attach(|py| make_policy.call0(py))
            .map_err(|e| CliError::Aborted(shared_abort_message(&shared, e)))?;
        let perception = perception_config.clone().map(Perception::new).transpose()?;
        Ok(Box::new(PyPolicy {
            policy,
            name: name.clone(),
            perception,
            config: settings.env.clone(),
            shared: Arc::clone(&shared),
        }))
    };
    let pool = pool()?;
    let result = std::thread::scope(|s| {
        let (done_tx, done_rx) = mpsc::channel::<()>();
        let done_rx = Mutex::new(done_rx);
        let (jobs, settings, make, pool) = (&jobs, &settings, &make, &pool);
        let worker = s.spawn(move || {
            let r = pool.install(|| guard(|| run_jobs(jobs, settings, 1, make)));
            let _ = done_tx.send(());
            r
        });
        // Wait without the GIL, waking to let Python see Ctrl-C.
        loop {
            let finished = py.detach(|| {
                let rx = done_rx.lock().unwrap_or_else(|p| p.into_inner());
                rx.recv_timeout(Duration::from_millis(100)).is_ok()
            });
            if finished {
                break;
            }
            if let Err(e) = py.check_signals() {
                shared.cancel.store(true, Ordering::Relaxed);
                let mut slot = shared.error.lock().unwrap_or_else(|p| p.into_inner());
                slot.get_or_insert(e);
            }
        }
        worker.join()
    });
    let stashed = shared
        .error
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .take();
    if let Some(e) = stashed {
        return Err(e);
    }
    match result {
        Ok(r) => {
            r?.map_err(cli_error)?;
        }
        Err(_) => {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "internal error in mpcvs (a bug; please report it): the benchmark thread panicked",
            ));
        }
    }
    let list = PyList::empty(py);
    for scene in &scenes {
        if let Some(s) = read_summary(&Job::new(&out, &name, scene).dir) {
            let v = serde_json::to_value(&s)
                .map_err(|e| PyValueError::new_err(format!("cannot encode a summary: {e}")))?;
            list.append(from_json(py, &v)?)?;
        }
    }
    Ok(list)
}

fn shared_abort_message(shared: &Shared, e: PyErr) -> String {
    match shared.abort(e) {
        ActError::Abort(m) | ActError::Episode(m) => m,
    }
}

/// Rebuild `table.md`, `table.csv` and the figures of `out` from every
/// finished episode under `out/runs/`.
#[pyfunction]
pub fn report<'py>(py: Python<'py>, out: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let pool = pool()?;
    let r = py
        .detach(|| pool.install(|| guard(|| write_reports(&out))))?
        .map_err(cli_error)?;
    let d = PyDict::new(py);
    d.set_item("approaches", r.approaches)?;
    d.set_item("scenes", r.scenes)?;
    d.set_item("episodes", r.episodes)?;
    d.set_item("table_md", out.join("table.md"))?;
    d.set_item("table_csv", out.join("table.csv"))?;
    Ok(d)
}

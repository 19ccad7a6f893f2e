//! Rust errors as Python exceptions, and panics kept on the Rust side.
//!
//! Bad input of every kind (unknown names, malformed files, out-of-range
//! settings, non-finite commands) is a `ValueError`; a call in the wrong
//! state (a step after the episode ended) is a `RuntimeError`; a panic is
//! caught before it reaches Python and becomes a `RuntimeError` that says
//! it is a bug.

use std::panic::{AssertUnwindSafe, catch_unwind};

use mpcvs_agents::AgentError;
use mpcvs_env::EnvError;
use mpcvs_experiments::CliError;
use mpcvs_scenes::SceneError;
use pyo3::PyErr;
use pyo3::exceptions::{PyRuntimeError, PyValueError};

/// The Python exception for an environment error.
pub fn env_error(e: EnvError) -> PyErr {
    match e {
        EnvError::State(m) => PyRuntimeError::new_err(m),
        EnvError::Physics(_) | EnvError::Write { .. } => PyRuntimeError::new_err(e.to_string()),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// The Python exception for an agent error: all of them name an input or a
/// setting that is wrong.
pub fn agent_error(e: AgentError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The Python exception for a perception error: all of them name an input or
/// a setting that is wrong.
pub fn perception_error(e: mpcvs_perception::PerceptionError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The Python exception for a scene error (unknown name, unreadable file).
pub fn scene_error(e: SceneError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The Python exception for an error of the experiment runner.
pub fn cli_error(e: CliError) -> PyErr {
    match e {
        CliError::Env(e) => env_error(e),
        CliError::Scene(e) => scene_error(e),
        CliError::Agent { .. } | CliError::Flow(_) | CliError::Perception(_) => {
            PyValueError::new_err(e.to_string())
        }
        CliError::Io { .. }
        | CliError::Aborted(_)
        | CliError::Encode { .. }
        | CliError::Training(_) => PyRuntimeError::new_err(e.to_string()),
        CliError::Usage(m) => PyValueError::new_err(m),
    }
}

/// Run `f`, turning a panic into an error message instead of unwinding
/// through the interpreter.
pub fn guard<R>(f: impl FnOnce() -> R) -> Result<R, PyErr> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|payload| {
        let what = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown panic".to_string());
        PyRuntimeError::new_err(format!(
            "internal error in mpcvs (a bug; please report it): {what}"
        ))
    })
}

/// The perturbations from their JSON text (the Python package turns its
/// `perturb` dict into it): unknown fields and wrong types are refused by
/// name, then the values are checked.
pub fn parse_perturb(json: Option<&str>) -> pyo3::PyResult<mpcvs_env::PerturbConfig> {
    let Some(text) = json else {
        return Ok(mpcvs_env::PerturbConfig::default());
    };
    let p: mpcvs_env::PerturbConfig =
        serde_json::from_str(text).map_err(|e| PyValueError::new_err(format!("perturb: {e}")))?;
    p.validate().map_err(env_error)?;
    Ok(p)
}

//! `mpcvs._core.Agent`: a registered Rust agent, driven with the dicts the
//! Python environment returns.

use std::sync::Mutex;

use mpcvs_agents::{Agent, PrivilegedInputs, agent_names, build_agent};
use mpcvs_experiments::config::with_perception_defaults;
use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::convert::observation_from_dicts;
use crate::errors::{agent_error, guard};
use crate::pool::pool;

/// A Python value as TOML, naming the key that cannot be one.
pub fn to_toml(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    if v.is_instance_of::<PyInt>() {
        let i: i64 = v.extract().map_err(|_| {
            PyValueError::new_err(format!("config `{key}`: {v} does not fit in 64 bits"))
        })?;
        return Ok(toml::Value::Integer(i));
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if let Ok(d) = v.cast::<PyDict>() {
        return Ok(toml::Value::Table(to_table(key, d)?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.try_iter()?.collect::<PyResult<_>>()?;
        let values = items
            .iter()
            .enumerate()
            .map(|(i, x)| to_toml(&format!("{key}[{i}]"), x))
            .collect::<PyResult<_>>()?;
        return Ok(toml::Value::Array(values));
    }
    // numpy scalars and anything else that is a number.
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    Err(PyValueError::new_err(format!(
        "config `{key}`: a {} is not a setting (bool, int, float, str, list or dict)",
        v.get_type().name()?
    )))
}

/// A dict of settings as a TOML table.
pub fn to_table(prefix: &str, d: &Bound<'_, PyDict>) -> PyResult<toml::Table> {
    let mut t = toml::Table::new();
    for (k, v) in d.iter() {
        let k: String = k.extract().map_err(|_| {
            PyValueError::new_err(format!("config `{prefix}`: keys must be strings, got {k}"))
        })?;
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        t.insert(k, to_toml(&path, &v)?);
    }
    Ok(t)
}

/// A TOML value as a Python object.
pub fn from_toml<'py>(py: Python<'py>, v: &toml::Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match v {
        toml::Value::String(s) => PyString::new(py, s).into_any(),
        toml::Value::Integer(i) => i.into_pyobject(py)?.into_any(),
        toml::Value::Float(f) => PyFloat::new(py, *f).into_any(),
        toml::Value::Boolean(b) => PyBool::new(py, *b).to_owned().into_any(),
        toml::Value::Datetime(d) => PyString::new(py, &d.to_string()).into_any(),
        toml::Value::Array(a) => {
            let items = a
                .iter()
                .map(|x| from_toml(py, x))
                .collect::<PyResult<Vec<_>>>()?;
            PyList::new(py, items)?.into_any()
        }
        toml::Value::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t {
                d.set_item(k, from_toml(py, x)?)?;
            }
            d.into_any()
        }
    })
}

/// The table an agent is built from: `config`, with `flow` and `depth` for
/// the agents that perceive where `config` does not set them (as
/// `mpcvs reproduce` fills in its `flow` and `depth`).
pub fn agent_table(
    name: &str,
    flow: &str,
    depth: &str,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<toml::Table> {
    let table = match config {
        Some(d) => to_table("", d)?,
        None => toml::Table::new(),
    };
    if let Some(p) = table.get("perception")
        && !p.is_table()
    {
        return Err(PyValueError::new_err("config `perception` must be a dict"));
    }
    let defaults = build_agent(name, &toml::Table::new()).map_err(agent_error)?;
    Ok(if defaults.config().contains_key("perception") {
        with_perception_defaults(&table, flow, depth)
    } else {
        table
    })
}

/// What to enable for each privileged input an observation lacks.
fn check_inputs(
    name: &str,
    needs: &PrivilegedInputs,
    obs: &Bound<'_, PyDict>,
    info: &Bound<'_, PyDict>,
) -> PyResult<()> {
    let mut lacking = Vec::new();
    if needs.flow_to_goal && !(obs.contains("flow_to_goal")? && obs.contains("flow_valid")?) {
        lacking.push("the exact flow to the goal (flow=\"exact\"; or build it with flow=\"dis\")");
    }
    if needs.depth && !obs.contains("depth")? {
        lacking.push("the rendered depth (depth=\"exact\"; or build it with depth=\"flow-depth\")");
    }
    if needs.pose && !info.contains("position_m")? {
        lacking.push("the camera pose");
    }
    if lacking.is_empty() {
        return Ok(());
    }
    Err(PyValueError::new_err(format!(
        "agent `{name}` reads {}, which this observation does not carry: make the environment with privileged=True",
        lacking.join(" and ")
    )))
}

/// A registered Rust agent (`mpcvs agents` lists them).
#[pyclass(module = "mpcvs._core", name = "Agent")]
pub struct PyAgent {
    agent: Mutex<Box<dyn Agent>>,
    name: String,
    needs: PrivilegedInputs,
    config: toml::Table,
}

#[pymethods]
impl PyAgent {
    /// `Agent(name, flow="exact", depth="exact", config=None)`: `config`
    /// overrides the agent's defaults key by key (nested dicts for nested
    /// tables); `flow` (`exact`, `dis`) and `depth` (`exact`, `flow-depth`,
    /// `heuristic`, `constant`) choose its perception where `config` does
    /// not.
    #[new]
    #[pyo3(signature = (name, flow="exact".to_string(), depth="exact".to_string(), config=None))]
    fn new(
        py: Python<'_>,
        name: String,
        flow: String,
        depth: String,
        config: Option<Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        if !agent_names().contains(&name.as_str()) {
            return Err(PyValueError::new_err(format!(
                "unknown agent `{name}`; known: {}",
                agent_names().join(", ")
            )));
        }
        let table = agent_table(&name, &flow, &depth, config.as_ref())?;
        let pool = pool()?;
        let agent = py
            .detach(|| pool.install(|| guard(|| build_agent(&name, &table))))?
            .map_err(agent_error)?;
        Ok(PyAgent {
            needs: agent.privileged_inputs(),
            config: agent.config(),
            name,
            agent: Mutex::new(agent),
        })
    }

    /// Forget the previous goal; `seed` seeds the agent's randomness.
    #[pyo3(signature = (seed=0))]
    fn reset(&self, py: Python<'_>, seed: u64) -> PyResult<()> {
        let pool = pool()?;
        py.detach(|| {
            pool.install(|| {
                guard(|| {
                    self.agent
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .reset(seed)
                })
            })
        })
    }

    /// The body twist `(vx, vy, vz, wx, wy, wz)` (m/s, rad/s; float64) for
    /// the observation and info the environment returned.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: &Bound<'py, PyDict>,
        info: &Bound<'py, PyDict>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        check_inputs(&self.name, &self.needs, obs, info)?;
        let observation = guard(|| observation_from_dicts(obs, info, &self.needs))??;
        let pool = pool()?;
        let twist = py
            .detach(|| {
                pool.install(|| {
                    guard(|| {
                        self.agent
                            .lock()
                            .unwrap_or_else(|e| e.into_inner())
                            .act(&observation)
                    })
                })
            })?
            .map_err(agent_error)?;
        Ok(PyArray1::from_slice(py, &twist.to_array()))
    }

    /// The registered name.
    #[getter]
    fn name(&self) -> String {
        self.name.clone()
    }

    /// The configuration in effect, defaults included.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        from_toml(py, &toml::Value::Table(self.config.clone()))
    }

    /// Which privileged observations the agent reads:
    /// `{"depth", "flow_to_goal", "pose"}` -> bool.
    #[getter]
    fn privileged_inputs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("depth", self.needs.depth)?;
        d.set_item("flow_to_goal", self.needs.flow_to_goal)?;
        d.set_item("pose", self.needs.pose)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!("mpcvs.Agent({:?})", self.name)
    }
}

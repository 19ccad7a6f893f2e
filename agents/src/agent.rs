//! The one interface every agent implements, and the helpers agents share to
//! read their configuration.
//!
//! Adding an agent: write `agents/src/agents/<name>.rs` with a type that
//! implements [`Agent`] and a `pub const ENTRY: AgentEntry`, then add one line
//! to [`crate::REGISTRY`] in `agents/src/agents/mod.rs`.

use mpcvs_env::{FlowField, Observation, PrivilegedInputs, Twist};

use mpcvs_perception::servo::{PerceptionConfig, PerceptionTiming};

use crate::AgentError;

/// A visual-servoing controller: one command per observation.
///
/// # Example
///
/// A new agent is a type with these five methods; here one that flies
/// slowly forward, run for a few steps of a built-in test episode:
///
/// ```
/// use mpcvs_agents::{Agent, AgentError};
/// use mpcvs_env::episodes::builtin_episode;
/// use mpcvs_env::{Env, EnvConfig, Intrinsics, Observation, Twist};
///
/// struct Forward;
///
/// impl Agent for Forward {
///     fn name(&self) -> &'static str {
///         "forward"
///     }
///     fn reset(&mut self, _seed: u64) {}
///     fn act(&mut self, _observation: &Observation) -> Result<Twist, AgentError> {
///         // Body twist [vx, vy, vz, wx, wy, wz] in m/s and rad/s.
///         Ok(Twist::from_array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
///     }
///     fn config(&self) -> toml::Table {
///         toml::Table::new()
///     }
/// }
///
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// let k = Intrinsics::from_hfov(64, 48, 90.0)?;
/// let e = builtin_episode("test-kitchen-b", 0, &k)?;
/// let config = EnvConfig { intrinsics: k, ..EnvConfig::default() };
/// let mut env = Env::new(&e.scene, e.episode.poses, config)?;
/// let mut agent = Forward;
/// let (mut observation, _info) = env.reset(0);
/// agent.reset(0);
/// for _ in 0..3 {
///     let step = env.step(&agent.act(&observation)?)?;
///     if step.terminated || step.truncated {
///         break;
///     }
///     observation = step.observation;
/// }
/// # Ok(())
/// # }
/// ```
pub trait Agent: Send {
    /// The registered name, e.g. `"dfvs"`.
    fn name(&self) -> &'static str;
    /// Forget everything about the previous goal; `seed` seeds any randomness.
    fn reset(&mut self, seed: u64);
    /// The body twist to apply next. Never NaN: degenerate input is an error.
    fn act(&mut self, observation: &Observation) -> Result<Twist, AgentError>;
    /// The configuration in effect (for writing beside results).
    fn config(&self) -> toml::Table;
    /// What the agent reads of `Observation::privileged`; an agent that reads
    /// any of it must say so here. Nothing, unless overridden.
    fn privileged_inputs(&self) -> PrivilegedInputs {
        PrivilegedInputs::default()
    }
    /// What the last `act` spent perceiving (flow and depth), for the
    /// runner's per-stage timing. Zero, unless overridden.
    fn perception_timing(&self) -> PerceptionTiming {
        PerceptionTiming::default()
    }
    /// The flow to the goal the last `act` perceived, for visualisation
    /// (episode videos). `None`, unless overridden.
    fn perceived_flow_to_goal(&self) -> Option<&FlowField> {
        None
    }
}

/// How to build an agent from a (possibly partial) TOML configuration.
pub struct AgentEntry {
    /// The registered name the agent is built by, e.g. `"dfvs"`.
    pub name: &'static str,
    /// A one-line description, listed by `mpcvs agents`.
    pub summary: &'static str,
    /// Builds the agent; keys missing from the table take the agent's defaults.
    pub build: fn(&toml::Table) -> Result<Box<dyn Agent>, AgentError>,
}

/// `patch` written over `base`, key by key, into nested tables.
pub fn merge_tables(base: &mut toml::Table, patch: &toml::Table) {
    for (k, v) in patch {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(p)) => merge_tables(b, p),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Deserialize an agent's config from a TOML table written over the agent's
/// defaults, naming the agent and the offending key (with its table, e.g.
/// `perception.flow`) on error. Over the defaults, so that a nested table
/// given in part keeps the agent's other values: `[mpc] horizon = 7` leaves
/// MPC-LSTM's learning rate at its own default, not at the one `MpcConfig`
/// has on its own.
pub fn parse_config<C>(agent: &str, table: &toml::Table) -> Result<C, AgentError>
where
    C: serde::de::DeserializeOwned + serde::Serialize + Default,
{
    let mut full = toml::Table::try_from(C::default()).unwrap_or_default();
    merge_tables(&mut full, table);
    // Through text, so that an error carries the position of its key.
    let text = toml::to_string(&full).map_err(|e| AgentError::Config {
        field: agent.to_string(),
        message: e.to_string(),
    })?;
    toml::from_str(&text).map_err(|e: toml::de::Error| {
        let key = e.span().map(|span| key_at(&text, span.start));
        AgentError::Config {
            field: match key {
                Some(k) if !k.is_empty() => format!("{agent}.{k}"),
                _ => agent.to_string(),
            },
            message: e.message().to_string(),
        }
    })
}

/// The dotted key whose line holds byte `at` of TOML `text`: the last
/// `[table]` header before it and the line's own key.
fn key_at(text: &str, at: usize) -> String {
    let before = &text[..at.min(text.len())];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    let own = line.split('=').next().unwrap_or("").trim();
    let own = if own.starts_with('[') { "" } else { own };
    let table = before[..line_start]
        .lines()
        .rev()
        .find_map(|l| {
            let l = l.trim();
            l.strip_prefix('[')
                .and_then(|l| l.strip_suffix(']'))
                .map(str::to_string)
        })
        .unwrap_or_default();
    match (table.is_empty(), own.is_empty()) {
        (true, _) => own.to_string(),
        (false, true) => table,
        (false, false) => format!("{table}.{own}"),
    }
}

/// An agent's config as the TOML table written beside its results: only
/// what the agent reads (with exact flow, none of the flow estimator's
/// settings), and every `f32` as it was typed (`0.005`, not the `f64` image
/// `0.004999999888241291`). Parsed back, it builds the same agent.
pub fn config_table<C: serde::Serialize>(config: &C) -> toml::Table {
    let mut table = toml::Table::try_from(config).unwrap_or_default();
    if let Some(toml::Value::Table(p)) = table.get_mut("perception")
        && p.get("flow").and_then(toml::Value::as_str) == Some("exact")
    {
        for key in PerceptionConfig::ESTIMATOR_KEYS {
            p.remove(key);
        }
    }
    tidy_floats(&mut table);
    table
}

/// Replace every float that is exactly an `f32` by the shortest decimal that
/// reads back as that `f32`. `f64` values are left alone, except those that
/// are exactly an `f32` already, whose shortest `f32` decimal is read back
/// as the same `f32` too.
fn tidy_floats(table: &mut toml::Table) {
    fn tidy(v: &mut toml::Value) {
        match v {
            toml::Value::Float(x) => {
                let single = *x as f32;
                if single.is_finite()
                    && f64::from(single) == *x
                    && let Ok(short) = single.to_string().parse::<f64>()
                    && short as f32 == single
                {
                    *x = short;
                }
            }
            toml::Value::Array(items) => items.iter_mut().for_each(tidy),
            toml::Value::Table(t) => t.iter_mut().for_each(|(_, v)| tidy(v)),
            _ => {}
        }
    }
    table.iter_mut().for_each(|(_, v)| tidy(v));
}

/// Refuse to return a command with a non-finite component.
pub fn finite_command(t: Twist, agent: &str) -> Result<Twist, AgentError> {
    if t.is_finite() {
        Ok(t)
    } else {
        Err(AgentError::Degenerate(format!(
            "{agent} computed a non-finite command"
        )))
    }
}

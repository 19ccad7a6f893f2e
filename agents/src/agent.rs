//! The one interface every agent implements, and the registry of agents.
//!
//! Adding an agent: write `agents/src/agents/<name>.rs` with a type that
//! implements [`Agent`] and a `pub const ENTRY: AgentEntry`, then add one line
//! to [`REGISTRY`].

use mpcvs_env::{Observation, Twist};

use crate::AgentError;
use crate::agents;

/// A visual-servoing controller: one command per observation.
pub trait Agent: Send {
    /// The registered name, e.g. `"dfvs"`.
    fn name(&self) -> &'static str;
    /// Forget everything about the previous goal; `seed` seeds any randomness.
    fn reset(&mut self, seed: u64);
    /// The body twist to apply next. Never NaN: degenerate input is an error.
    fn act(&mut self, observation: &Observation) -> Result<Twist, AgentError>;
    /// The configuration in effect (for writing beside results).
    fn config(&self) -> toml::Table;
}

/// How to build an agent from a (possibly partial) TOML configuration.
pub struct AgentEntry {
    pub name: &'static str,
    pub summary: &'static str,
    pub build: fn(&toml::Table) -> Result<Box<dyn Agent>, AgentError>,
}

/// Every agent, by name.
pub const REGISTRY: &[AgentEntry] = &[
    agents::mpc_lstm::ENTRY,
    agents::mpc_mlp::ENTRY,
    agents::cem_mpc::ENTRY,
    agents::dfvs::ENTRY,
    agents::photovs::ENTRY,
    agents::pose_regression::ENTRY,
];

/// The names of all registered agents.
pub fn agent_names() -> Vec<&'static str> {
    REGISTRY.iter().map(|e| e.name).collect()
}

/// Build an agent by name; keys missing from `config` take their defaults.
pub fn build_agent(name: &str, config: &toml::Table) -> Result<Box<dyn Agent>, AgentError> {
    let entry = REGISTRY
        .iter()
        .find(|e| e.name == name)
        .ok_or_else(|| AgentError::Config {
            field: "agent".into(),
            message: format!(
                "unknown agent `{name}`; known: {}",
                agent_names().join(", ")
            ),
        })?;
    (entry.build)(config)
}

/// Deserialize an agent's config from a TOML table, naming the agent on error.
pub fn parse_config<C: serde::de::DeserializeOwned>(
    agent: &str,
    table: &toml::Table,
) -> Result<C, AgentError> {
    toml::Value::Table(table.clone())
        .try_into()
        .map_err(|e: toml::de::Error| AgentError::Config {
            field: agent.to_string(),
            message: e.message().to_string(),
        })
}

/// Serialize an agent's config into a TOML table.
pub fn config_table<C: serde::Serialize>(config: &C) -> toml::Table {
    toml::Table::try_from(config).unwrap_or_default()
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

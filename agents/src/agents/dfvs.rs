//! `dfvs`: flow-based IBVS with Levenberg-Marquardt damping (DFVS, Harish et
//! al., ICRA 2020, the first baseline of Katara et al., DeepMPCVS, CoRL 2020):
//! `v = lambda * (H + mu diag(H))^-1 L^T F(I_t, I*)`, `H = L^T L`.

use mpcvs_env::{Observation, Twist};
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, AgentEntry, config_table, finite_command, parse_config};
use crate::control::damped_solve;
use crate::{AgentError, PrivilegedInputs};
use mpcvs_perception::servo::{Perception, PerceptionConfig};

/// The registered name of this agent.
pub const NAME: &str = "dfvs";

/// The registry entry of this agent.
pub const ENTRY: AgentEntry = AgentEntry {
    name: NAME,
    summary: "flow IBVS with Levenberg-Marquardt damping (DFVS)",
    build: |table| Ok(Box::new(Dfvs::new(parse_config(NAME, table)?)?)),
};

/// The configuration of [`Dfvs`]; missing keys take these defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DfvsConfig {
    /// Gain, 1/s: the flow error decays as `exp(-lambda t)` while unsaturated.
    /// Default 30.
    pub lambda_per_s: f64,
    /// Levenberg-Marquardt damping on the diagonal of `H`. Default 0.05.
    pub mu: f64,
    /// The flow and depth the agent perceives with (the `[perception]` table).
    /// Default [`PerceptionConfig::default`].
    pub perception: PerceptionConfig,
}

impl Default for DfvsConfig {
    fn default() -> Self {
        DfvsConfig {
            // Tuned on training scenes (`mpcvs tune`): 30 needed the fewest
            // iterations of {1, 3, 10, 30}, converging on every episode.
            lambda_per_s: 30.0,
            mu: 0.05,
            perception: PerceptionConfig::default(),
        }
    }
}

/// The DFVS agent (`dfvs`).
pub struct Dfvs {
    config: DfvsConfig,
    perception: Perception,
}

impl Dfvs {
    /// Build the agent; an error if `lambda_per_s` is not finite and > 0,
    /// `mu` not finite and >= 0, or the perception cannot be built.
    pub fn new(config: DfvsConfig) -> Result<Self, AgentError> {
        if !(config.lambda_per_s.is_finite() && config.lambda_per_s > 0.0) {
            return Err(AgentError::Config {
                field: "lambda_per_s".into(),
                message: format!("{} must be finite and > 0", config.lambda_per_s),
            });
        }
        if !(config.mu.is_finite() && config.mu >= 0.0) {
            return Err(AgentError::Config {
                field: "mu".into(),
                message: format!("{} must be finite and >= 0", config.mu),
            });
        }
        let perception = Perception::new(config.perception.clone())?;
        Ok(Dfvs { config, perception })
    }
}

impl Agent for Dfvs {
    fn name(&self) -> &'static str {
        NAME
    }

    fn reset(&mut self, _seed: u64) {
        self.perception.reset();
    }

    fn act(&mut self, obs: &Observation) -> Result<Twist, AgentError> {
        let p = self.perception.perceive(obs)?;
        let s = damped_solve(&p.form.h, &p.form.g, self.config.mu)?;
        let v = s * self.config.lambda_per_s;
        let t = finite_command(
            Twist::from_array([v[0], v[1], v[2], v[3], v[4], v[5]]),
            NAME,
        )?;
        Ok(t)
    }

    fn config(&self) -> toml::Table {
        config_table(&self.config)
    }

    fn privileged_inputs(&self) -> PrivilegedInputs {
        self.perception.privileged_inputs()
    }

    fn perception_timing(&self) -> mpcvs_perception::servo::PerceptionTiming {
        self.perception.last_timing()
    }

    fn perceived_flow_to_goal(&self) -> Option<&mpcvs_env::FlowField> {
        self.perception.last_flow_to_goal()
    }
}

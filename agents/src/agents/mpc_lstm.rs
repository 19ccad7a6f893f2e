//! `mpc-lstm`: the paper's method. An autoregressive LSTM, trained online at
//! every step through the flow-based predictive model (SPEC section 3).

use mpcvs_env::{Observation, Twist};
use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::agent::{Agent, AgentEntry, config_table, parse_config};
use crate::mpc::{MpcAgent, MpcConfig};
use crate::nn::adam::AdamConfig;
use crate::nn::lstm::Lstm;
use crate::percept::PerceptionConfig;

pub const NAME: &str = "mpc-lstm";

pub const ENTRY: AgentEntry = AgentEntry {
    name: NAME,
    summary: "MPC with an LSTM control network trained online (DeepMPCVS)",
    build: |table| Ok(Box::new(MpcLstm::new(parse_config(NAME, table)?)?)),
};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcLstmConfig {
    /// Stacked LSTM layers (the original code: 5).
    pub layers: usize,
    /// Hidden units per layer (the original code: 6).
    pub hidden: usize,
    pub mpc: MpcConfig,
    pub perception: PerceptionConfig,
}

impl Default for MpcLstmConfig {
    fn default() -> Self {
        MpcLstmConfig {
            layers: 5,
            hidden: 6,
            // Adam 1e-3 converged on 3/3 training episodes (1e-4: 2/3, 1e-2: 1/3).
            mpc: MpcConfig {
                adam: AdamConfig {
                    learning_rate: 1e-3,
                    ..AdamConfig::default()
                },
                ..MpcConfig::default()
            },
            perception: PerceptionConfig::default(),
        }
    }
}

pub struct MpcLstm {
    config: MpcLstmConfig,
    inner: MpcAgent<Lstm>,
}

impl MpcLstm {
    pub fn new(config: MpcLstmConfig) -> Result<Self, AgentError> {
        if config.layers == 0 || config.hidden == 0 || config.layers > 16 || config.hidden > 512 {
            return Err(AgentError::Config {
                field: "layers/hidden".into(),
                message: format!(
                    "{} layers of {} units: expected 1..=16 of 1..=512",
                    config.layers, config.hidden
                ),
            });
        }
        let (layers, hidden, horizon) = (config.layers, config.hidden, config.mpc.horizon);
        let inner = MpcAgent::new(
            NAME,
            config.mpc.clone(),
            config.perception.clone(),
            Box::new(move |seed| Lstm::new(layers, hidden, horizon, seed)),
        )?;
        Ok(MpcLstm { config, inner })
    }

    /// The last MPC plan (velocities and losses), for diagnostics.
    pub fn last_plan(&self) -> Option<&crate::mpc::Plan> {
        self.inner.last_plan.as_ref()
    }
}

impl Agent for MpcLstm {
    fn name(&self) -> &'static str {
        NAME
    }

    fn reset(&mut self, seed: u64) {
        self.inner.reset(seed);
    }

    fn act(&mut self, obs: &Observation) -> Result<Twist, AgentError> {
        self.inner.act(obs)
    }

    fn config(&self) -> toml::Table {
        config_table(&self.config)
    }
}

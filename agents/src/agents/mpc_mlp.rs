//! `mpc-mlp`: the MPC loop of `mpc-lstm` with a feed-forward control network
//! that outputs the whole horizon at once (the paper's "NN + MPC" baseline).

use mpcvs_env::{Observation, Twist};
use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::agent::{Agent, AgentEntry, config_table, parse_config};
use crate::mpc::{MpcAgent, MpcConfig};
use crate::nn::mlp::Mlp;
use crate::percept::PerceptionConfig;

pub const NAME: &str = "mpc-mlp";

pub const ENTRY: AgentEntry = AgentEntry {
    name: NAME,
    summary: "MPC with a feed-forward control network trained online",
    build: |table| Ok(Box::new(MpcMlp::new(parse_config(NAME, table)?)?)),
};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcMlpConfig {
    /// Hidden layers.
    pub layers: usize,
    /// Units per hidden layer.
    pub hidden: usize,
    pub mpc: MpcConfig,
    pub perception: PerceptionConfig,
}

impl Default for MpcMlpConfig {
    fn default() -> Self {
        MpcMlpConfig {
            layers: 2,
            hidden: 32,
            mpc: MpcConfig::default(),
            perception: PerceptionConfig::default(),
        }
    }
}

pub struct MpcMlp {
    config: MpcMlpConfig,
    inner: MpcAgent<Mlp>,
}

impl MpcMlp {
    pub fn new(config: MpcMlpConfig) -> Result<Self, AgentError> {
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
            Box::new(move |seed| Mlp::new(layers, hidden, horizon, seed)),
        )?;
        Ok(MpcMlp { config, inner })
    }

    /// The last MPC plan (velocities and losses), for diagnostics.
    pub fn last_plan(&self) -> Option<&crate::mpc::Plan> {
        self.inner.last_plan.as_ref()
    }
}

impl Agent for MpcMlp {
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

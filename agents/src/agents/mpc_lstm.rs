//! `mpc-lstm`: the paper's method. An autoregressive LSTM, trained online at
//! every step through the flow-based predictive model (Katara et al.,
//! DeepMPCVS, CoRL 2020, Sec. 3).

use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::agent::{AgentEntry, config_table, parse_config};
use crate::mpc::{MpcAgent, MpcConfig, validate_network_size};
use crate::nn::adam::AdamConfig;
use crate::nn::lstm::Lstm;
use mpcvs_perception::depth::TUNED_FUSION_RETENTION;
use mpcvs_perception::servo::PerceptionConfig;

/// The registered name of this agent.
pub const NAME: &str = "mpc-lstm";

/// The registry entry of this agent.
pub const ENTRY: AgentEntry = AgentEntry {
    name: NAME,
    summary: "MPC with an LSTM control network trained online (DeepMPCVS)",
    build: |table| Ok(Box::new(new(parse_config(NAME, table)?)?)),
};

/// The configuration of [`MpcLstm`]; missing keys take these defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcLstmConfig {
    /// Stacked LSTM layers (the paper, Sec. 3.3, and the original code: 5).
    /// Default 5.
    pub layers: usize,
    /// Hidden units per layer (the original code: 6). Default 6.
    pub hidden: usize,
    /// The MPC optimisation (the `[mpc]` table): [`MpcConfig::default`] with
    /// an Adam learning rate of 1e-3.
    pub mpc: MpcConfig,
    /// The flow and depth the agent perceives with (the `[perception]` table).
    /// Default [`PerceptionConfig::default`] with `flow-depth` fused over
    /// frames (`depth.fusion_retention` = [`TUNED_FUSION_RETENTION`]).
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
            perception: {
                let mut p = PerceptionConfig::default();
                p.depth.fusion_retention = TUNED_FUSION_RETENTION;
                p
            },
        }
    }
}

/// The agent: the shared MPC loop around this file's network.
pub type MpcLstm = MpcAgent<Lstm>;

/// Build the agent from its configuration.
pub fn new(config: MpcLstmConfig) -> Result<MpcLstm, AgentError> {
    validate_network_size(config.layers, config.hidden)?;
    let (layers, hidden, horizon) = (config.layers, config.hidden, config.mpc.horizon);
    MpcAgent::new(
        NAME,
        config_table(&config),
        config.mpc.clone(),
        config.perception.clone(),
        Box::new(move |seed| Lstm::new(layers, hidden, horizon, seed)),
    )
}

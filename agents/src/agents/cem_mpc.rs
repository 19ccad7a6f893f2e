//! `cem-mpc`: the cross-entropy method over velocity sequences on the same
//! predictive model as `mpc-lstm` (the original: 10 samples, 5 elites, 3
//! iterations, mean 0, std 1, clipped to the actuator range).
//!
//! One deliberate difference from the original: the sampling mean starts from
//! the previous step's plan shifted by one step (`warm_start`, default on), as
//! `mpc-lstm` keeps its weights and optimiser state between steps; with only
//! 3 x 10 samples per step a cold start throws away all earlier search.
//! `warm_start = false` restores the original.

use mpcvs_env::{Observation, Twist};
use nalgebra::Vector6;
use rand::SeedableRng;
use rand_chacha::ChaCha12Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::agent::{Agent, AgentEntry, config_table, finite_command, parse_config};
use crate::mpc::LossMetric;
use crate::{AgentError, PrivilegedInputs};
use mpcvs_perception::depth::TUNED_FUSION_RETENTION;
use mpcvs_perception::interaction::FlowQuadraticForm;
use mpcvs_perception::servo::{Perception, PerceptionConfig};

/// The registered name of this agent.
pub const NAME: &str = "cem-mpc";

/// The registry entry of this agent.
pub const ENTRY: AgentEntry = AgentEntry {
    name: NAME,
    summary: "cross-entropy-method MPC on the flow predictive model",
    build: |table| Ok(Box::new(CemMpc::new(parse_config(NAME, table)?)?)),
};

/// The configuration of [`CemMpc`]; missing keys take these defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CemConfig {
    /// Control steps in each sampled velocity sequence. Default 5.
    pub horizon: usize,
    /// Velocity sequences sampled per CEM iteration. Default 10.
    pub samples: usize,
    /// Lowest-cost samples the next mean and standard deviation are fitted
    /// to; at most `samples`. Default 5.
    pub elites: usize,
    /// CEM iterations per control step. Default 3.
    pub iterations: usize,
    /// Initial sampling standard deviation (fraction of the velocity scale).
    /// Default 0.5.
    pub initial_std: f64,
    /// Start each step from the previous step's mean (shifted by one) instead
    /// of 0. Default true.
    pub warm_start: bool,
    /// Samples are clipped to ±scale: m/s for the three linear components,
    /// rad/s for the angular ones. Default 1.0 each.
    pub velocity_scale: [f64; 6],
    /// The cost of a sample: the flow loss (the original) or the same
    /// minimiser in the twist metric (as `mpc-lstm`'s option). Default `twist`.
    pub loss_metric: LossMetric,
    /// The flow and depth the agent perceives with (the `[perception]` table).
    /// Default [`PerceptionConfig::default`] with `flow-depth` fused over
    /// frames (`depth.fusion_retention` = [`TUNED_FUSION_RETENTION`]).
    pub perception: PerceptionConfig,
}

impl Default for CemConfig {
    fn default() -> Self {
        CemConfig {
            horizon: 5,
            samples: 10,
            elites: 5,
            iterations: 3,
            // Tuned on training scenes (docs/tuning.md); the original used 1.0.
            initial_std: 0.5,
            warm_start: true,
            velocity_scale: [1.0; 6],
            // Tuned on training scenes (docs/tuning.md); the original is `Flow`.
            loss_metric: LossMetric::Twist,
            perception: {
                let mut p = PerceptionConfig::default();
                p.depth.fusion_retention = TUNED_FUSION_RETENTION;
                p
            },
        }
    }
}

/// The cross-entropy-method MPC agent (`cem-mpc`).
pub struct CemMpc {
    config: CemConfig,
    perception: Perception,
    rng: ChaCha12Rng,
    mean: Vec<[f64; 6]>,
}

impl CemMpc {
    /// Build the agent; an error if the sizes, `initial_std` or
    /// `velocity_scale` are out of range or the perception cannot be built.
    pub fn new(config: CemConfig) -> Result<Self, AgentError> {
        if config.horizon == 0
            || config.samples == 0
            || config.elites == 0
            || config.elites > config.samples
        {
            return Err(AgentError::Config {
                field: NAME.into(),
                message: format!(
                    "horizon {}, samples {}, elites {}: need horizon, samples >= 1 and 1 <= elites <= samples",
                    config.horizon, config.samples, config.elites
                ),
            });
        }
        if !(config.initial_std.is_finite() && config.initial_std > 0.0)
            || config
                .velocity_scale
                .iter()
                .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return Err(AgentError::Config {
                field: NAME.into(),
                message: "initial_std and velocity_scale must be finite and > 0".into(),
            });
        }
        let perception = Perception::new(config.perception.clone())?;
        let horizon = config.horizon;
        Ok(CemMpc {
            config,
            perception,
            rng: ChaCha12Rng::seed_from_u64(0),
            mean: vec![[0.0; 6]; horizon],
        })
    }

    /// One CEM optimisation on the quadratic form; returns the final mean sequence.
    pub fn optimise(&mut self, form: &FlowQuadraticForm, dt_s: f64) -> Vec<[f64; 6]> {
        let c = &self.config;
        let t = c.horizon;
        let form = c.loss_metric.form(form);
        let form = form.as_ref();
        let mut mean = if c.warm_start {
            let mut m = self.mean[1.min(t - 1)..].to_vec();
            m.resize(t, [0.0; 6]);
            m
        } else {
            vec![[0.0; 6]; t]
        };
        let mut std = vec![[c.initial_std; 6]; t];
        let mut samples = vec![vec![[0.0; 6]; t]; c.samples];
        let mut costs = vec![(0.0, 0usize); c.samples];
        for _ in 0..c.iterations {
            for (n, sample) in samples.iter_mut().enumerate() {
                let mut s = Vector6::zeros();
                for k in 0..t {
                    for a in 0..6 {
                        let z: f64 = StandardNormal.sample(&mut self.rng);
                        let v = (mean[k][a] + std[k][a] * z).clamp(-1.0, 1.0);
                        sample[k][a] = v;
                        s[a] += dt_s * v * c.velocity_scale[a];
                    }
                }
                costs[n] = (form.loss(&s), n);
            }
            // Sort by cost, ties by index, so the result is deterministic.
            costs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let elites: Vec<usize> = costs[..c.elites].iter().map(|e| e.1).collect();
            for k in 0..t {
                for a in 0..6 {
                    let m =
                        elites.iter().map(|&e| samples[e][k][a]).sum::<f64>() / elites.len() as f64;
                    let var = elites
                        .iter()
                        .map(|&e| (samples[e][k][a] - m).powi(2))
                        .sum::<f64>()
                        / elites.len() as f64;
                    mean[k][a] = m;
                    std[k][a] = var.sqrt();
                }
            }
        }
        self.mean.clone_from(&mean);
        mean
    }
}

impl Agent for CemMpc {
    fn name(&self) -> &'static str {
        NAME
    }

    fn reset(&mut self, seed: u64) {
        self.perception.reset();
        self.rng = ChaCha12Rng::seed_from_u64(seed);
        self.mean = vec![[0.0; 6]; self.config.horizon];
    }

    fn act(&mut self, obs: &Observation) -> Result<Twist, AgentError> {
        let p = self.perception.perceive(obs)?;
        let mean = self.optimise(&p.form, obs.dt_s);
        let first = mean.first().copied().unwrap_or([0.0; 6]);
        let scale = self.config.velocity_scale;
        let t = finite_command(
            Twist::from_array(std::array::from_fn(|a| first[a] * scale[a])),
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

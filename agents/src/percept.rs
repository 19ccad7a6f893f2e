//! What the flow-based agents perceive each step: the target flow to the goal,
//! a depth estimate, and the quadratic form of the flow loss built from both.

use mpcvs_env::{FlowField, Intrinsics, Observation, Twist, exact_flow};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::depth::{DepthConfig, DepthEstimate, DepthKind, flow_depth, heuristic_depth};
use crate::interaction::FlowQuadraticForm;

/// Which flow an agent servoes on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlowKind {
    /// The renderer's exact flow (privileged, an oracle).
    Exact,
}

impl FlowKind {
    pub fn parse(name: &str) -> Result<Self, AgentError> {
        match name {
            "exact" => Ok(FlowKind::Exact),
            other => Err(AgentError::Config {
                field: "flow".into(),
                message: format!("unknown flow estimator `{other}`; expected exact"),
            }),
        }
    }
}

/// Perception settings shared by the flow-based agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    pub flow: FlowKind,
    pub depth: DepthConfig,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            flow: FlowKind::Exact,
            depth: DepthConfig::default(),
        }
    }
}

/// One step's perception.
pub struct Percept {
    /// `F(I_t, I*)`.
    pub flow_to_goal: FlowField,
    pub depth: DepthEstimate,
    pub form: FlowQuadraticForm,
}

/// The previous frame, kept for flow depth.
struct PreviousFrame {
    depth_m: Vec<f32>,
    depth_valid: Vec<bool>,
    world_from_camera: Isometry3<f64>,
}

/// Stateful perception: remembers the previous frame and depth estimate.
pub struct Perception {
    config: PerceptionConfig,
    previous: Option<PreviousFrame>,
    previous_depth: Option<DepthEstimate>,
}

impl Perception {
    pub fn new(config: PerceptionConfig) -> Result<Self, AgentError> {
        config.depth.validate()?;
        Ok(Perception {
            config,
            previous: None,
            previous_depth: None,
        })
    }

    pub fn config(&self) -> &PerceptionConfig {
        &self.config
    }

    pub fn reset(&mut self) {
        self.previous = None;
        self.previous_depth = None;
    }

    /// Perceive `observation`; `executed` is the twist commanded since the
    /// previous observation (None on the first step).
    pub fn perceive(
        &mut self,
        obs: &Observation,
        executed: Option<&Twist>,
    ) -> Result<Percept, AgentError> {
        let k = obs.intrinsics;
        let flow_to_goal = match self.config.flow {
            FlowKind::Exact => obs.privileged.flow_to_goal.clone().ok_or_else(|| {
                AgentError::Input("exact flow requested but the environment provides none".into())
            })?,
        };
        let depth = self.depth(obs, executed, &k)?;
        let form = FlowQuadraticForm::from_flow(
            &flow_to_goal,
            &depth.inverse_depth_per_m,
            &depth.valid,
            &k,
        )?;
        if form.pixel_count == 0 {
            return Err(AgentError::Degenerate(
                "no pixel has both valid flow and valid depth".into(),
            ));
        }
        self.previous = Some(PreviousFrame {
            depth_m: obs.privileged.depth.depth_m.clone(),
            depth_valid: obs.privileged.depth.valid.clone(),
            world_from_camera: obs.privileged.world_from_camera,
        });
        self.previous_depth = Some(depth.clone());
        Ok(Percept {
            flow_to_goal,
            depth,
            form,
        })
    }

    fn depth(
        &self,
        obs: &Observation,
        executed: Option<&Twist>,
        k: &Intrinsics,
    ) -> Result<DepthEstimate, AgentError> {
        let cfg = &self.config.depth;
        match cfg.kind {
            DepthKind::Exact => {
                let d = &obs.privileged.depth;
                Ok(DepthEstimate::from_depth(&d.depth_m, &d.valid))
            }
            DepthKind::Constant => Ok(DepthEstimate::constant(k, cfg.constant_depth_m)),
            DepthKind::FlowDepth | DepthKind::Heuristic => {
                let (Some(prev), Some(v)) = (&self.previous, executed) else {
                    return Ok(DepthEstimate {
                        fallback: true,
                        ..DepthEstimate::constant(k, cfg.constant_depth_m)
                    });
                };
                let flow = self.flow_to_previous(obs, prev, k)?;
                if cfg.kind == DepthKind::Heuristic {
                    return Ok(heuristic_depth(&flow));
                }
                flow_depth(&flow, v, obs.dt_s, k, cfg, self.previous_depth.as_ref())
            }
        }
    }

    /// `F(I_t, I_{t-1})` from the configured flow source.
    fn flow_to_previous(
        &self,
        obs: &Observation,
        prev: &PreviousFrame,
        k: &Intrinsics,
    ) -> Result<FlowField, AgentError> {
        match self.config.flow {
            FlowKind::Exact => {
                let d = &obs.privileged.depth;
                let prev_depth = mpcvs_env::DepthImage {
                    width: k.width,
                    height: k.height,
                    depth_m: prev.depth_m.clone(),
                    valid: prev.depth_valid.clone(),
                };
                exact_flow(
                    d,
                    &obs.privileged.world_from_camera,
                    &prev_depth,
                    &prev.world_from_camera,
                    k,
                )
                .map_err(|e| AgentError::Input(e.to_string()))
            }
        }
    }
}

//! What the flow-based agents perceive each step: the target flow to the goal,
//! a depth estimate, and the quadratic form of the flow loss built from both.

use mpcvs_env::clock::{Elapsed, Stopwatch};
use mpcvs_env::{FlowField, Intrinsics, Observation, Twist, exact_flow};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::PerceptionError;
use crate::depth::{DepthConfig, DepthEstimate, DepthKind, heuristic_depth};
use crate::depth_filter::{FusedDepth, fuse_flow_depth};
use crate::interaction::FlowQuadraticForm;
use crate::visibility::visible_mask_from_flows;
use crate::{DisConfig, DisFlow, FlowEstimator, fuse_by_residual, grey_image};
use mpcvs_env::PrivilegedInputs;

/// Which flow an agent servoes on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FlowKind {
    /// The renderer's exact flow (privileged, an oracle).
    Exact,
    /// The DIS estimator on the images alone.
    Dis,
}

impl FlowKind {
    /// The kind named `name` (`exact`, `dis`).
    pub fn parse(name: &str) -> Result<Self, PerceptionError> {
        match name {
            "exact" => Ok(FlowKind::Exact),
            "dis" => Ok(FlowKind::Dis),
            other => Err(PerceptionError::Config {
                field: "flow".into(),
                message: format!("unknown flow estimator `{other}`; expected exact or dis"),
            }),
        }
    }
}

/// Default of [`PerceptionConfig::reanchor_every_steps`]. A re-anchoring
/// step (two cold calls with the visibility check) costs about thirty warm
/// ones far from the goal, so this adds about two thirds to the mean flow
/// time per step; every 10 or 30 steps converged as often on the test
/// episodes, in more iterations and more time per step (docs/results.md).
pub const DEFAULT_REANCHOR_EVERY_STEPS: usize = 45;

/// Perception settings shared by the flow-based agents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// The flow the agent servoes on. Default `dis`.
    pub flow: FlowKind,
    /// The depth source and its settings.
    pub depth: DepthConfig,
    /// Settings of the `dis` estimator.
    pub dis: DisConfig,
    /// Warm-start `dis` from the previous estimate moved by the executed motion.
    pub warm_start: bool,
    /// Every this many steps a warm-started `dis` also runs cold and keeps,
    /// per pixel, whichever estimate explains the images better; 0 never.
    /// Re-anchoring stops a warm-started loop settling on its own error.
    pub reanchor_every_steps: usize,
    /// On every cold `dis` call (the first step and each re-anchoring),
    /// also estimate the flow from the goal back to the current image and
    /// trust only the pixels whose round trip closes
    /// ([`crate::visibility`]); warm steps keep that mask. The
    /// photometric test alone trusts pixels that leave the goal's view,
    /// whose flow is an extrapolation. Costs one more cold call per cold
    /// call.
    pub visibility_check: bool,
}

impl PerceptionConfig {
    /// The keys only the `dis` estimator reads: an agent on exact flow
    /// leaves them out of the configuration it reports.
    pub const ESTIMATOR_KEYS: [&'static str; 4] = [
        "dis",
        "warm_start",
        "reanchor_every_steps",
        "visibility_check",
    ];
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        PerceptionConfig {
            flow: FlowKind::Dis,
            depth: DepthConfig::default(),
            dis: DisConfig::default(),
            warm_start: true,
            reanchor_every_steps: DEFAULT_REANCHOR_EVERY_STEPS,
            visibility_check: true,
        }
    }
}

/// One step's perception.
pub struct Percept {
    /// `F(I_t, I*)`.
    pub flow_to_goal: FlowField,
    /// The depth estimate of `I_t`.
    pub depth: DepthEstimate,
    /// The flow loss `|L s - F|^2` over the valid pixels as a quadratic form
    /// in the twist `s`.
    pub form: FlowQuadraticForm,
}

/// What the last [`Perception::perceive`] call spent on each stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PerceptionTiming {
    /// Estimating the flow to the goal: the warm call, and on re-anchoring
    /// steps the cold call, the fusion and the visibility check.
    pub flow: Elapsed,
    /// Estimating the depth, for flow depth its flow to the previous frame
    /// included.
    pub depth: Elapsed,
}

/// The previous frame, kept for flow depth and warm starts.
struct PreviousFrame {
    rgb: mpcvs_env::RgbImage,
    flow_to_goal: FlowField,
    depth_m: Vec<f32>,
    depth_valid: Vec<bool>,
    world_from_camera: Isometry3<f64>,
}

/// Stateful perception: remembers the previous frame and depth estimate.
pub struct Perception {
    config: PerceptionConfig,
    dis: Option<DisFlow>,
    /// The estimator of the flow to the previous frame, when its level
    /// differs from the flow to the goal's (`DepthConfig::flow_level`).
    depth_dis: Option<DisFlow>,
    previous: Option<PreviousFrame>,
    previous_depth: Option<DepthEstimate>,
    /// The variance of `previous_depth` when it came from the depth filter.
    previous_depth_variance: Option<Vec<f32>>,
    last_timing: PerceptionTiming,
}

impl Perception {
    /// A perception with `config`; refuses invalid settings.
    pub fn new(config: PerceptionConfig) -> Result<Self, PerceptionError> {
        config.depth.validate()?;
        let dis = match config.flow {
            FlowKind::Dis => Some(DisFlow::new(config.dis.clone())?),
            FlowKind::Exact => None,
        };
        let level = config.depth.flow_level;
        let depth_dis = match (config.flow, config.depth.kind) {
            (FlowKind::Dis, DepthKind::FlowDepth | DepthKind::Heuristic)
                if level != config.dis.warm_start_level =>
            {
                let mut dis = config.dis.clone();
                dis.warm_start_level = level;
                dis.patch.finest_level = level;
                dis.variational.warm_finest_level = level;
                if level >= dis.pyramid_levels {
                    return Err(PerceptionError::Config {
                        field: "depth.flow_level".into(),
                        message: format!(
                            "{level} is not a level of the {}-level pyramid",
                            dis.pyramid_levels
                        ),
                    });
                }
                Some(DisFlow::new(dis)?)
            }
            _ => None,
        };
        Ok(Perception {
            config,
            dis,
            depth_dis,
            previous: None,
            previous_depth: None,
            previous_depth_variance: None,
            last_timing: PerceptionTiming::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &PerceptionConfig {
        &self.config
    }

    /// What this perception reads of the privileged observation: the exact
    /// flow and depth when configured, and with the exact flow and a
    /// motion-based depth also the depth and pose, from which the exact flow
    /// to the previous frame is computed.
    pub fn privileged_inputs(&self) -> PrivilegedInputs {
        let exact_flow = self.config.flow == FlowKind::Exact;
        let kind = self.config.depth.kind;
        let exact_flow_to_previous =
            exact_flow && matches!(kind, DepthKind::FlowDepth | DepthKind::Heuristic);
        PrivilegedInputs {
            depth: kind == DepthKind::Exact || exact_flow_to_previous,
            flow_to_goal: exact_flow,
            pose: exact_flow_to_previous,
        }
    }

    /// What the last successful [`Perception::perceive`] spent on its flow
    /// and depth (CPU time of the calling thread and wall time).
    pub fn last_timing(&self) -> PerceptionTiming {
        self.last_timing
    }

    /// The flow to the goal of the last successful [`Perception::perceive`]
    /// (`None` before the first one of an episode), for showing what the
    /// controller saw.
    pub fn last_flow_to_goal(&self) -> Option<&FlowField> {
        self.previous.as_ref().map(|p| &p.flow_to_goal)
    }

    /// Forget the previous frame and depth, as at the start of an episode.
    pub fn reset(&mut self) {
        self.previous = None;
        self.previous_depth = None;
        self.previous_depth_variance = None;
    }

    /// Perceive `obs`. The motion since the previous observation is the
    /// executed (actuator-limited) twist the observation reports.
    pub fn perceive(&mut self, obs: &Observation) -> Result<Percept, PerceptionError> {
        let executed = obs.executed.as_ref();
        let k = obs.intrinsics;
        let clock = Stopwatch::start();
        let depth = self.depth(obs, executed, &k)?;
        let depth_time = clock.elapsed();
        let clock = Stopwatch::start();
        let flow_to_goal = match self.config.flow {
            FlowKind::Exact => obs.privileged.flow_to_goal.clone().ok_or_else(|| {
                PerceptionError::Input(
                    "exact flow requested but the environment provides none".into(),
                )
            })?,
            FlowKind::Dis => {
                // F(I_t, I*) ~ F(I_t, I_{t-1}) + F(I_{t-1}, I*): the previous
                // estimate moved by the motion the model predicts.
                let warm = match (&self.previous, executed, self.config.warm_start) {
                    (Some(prev), Some(v), true) => Some(compose_flows(
                        predicted_flow(&depth, v, -obs.dt_s, &k),
                        &prev.flow_to_goal,
                    )),
                    _ => None,
                };
                let estimate = dis_flow(
                    self.dis.as_mut(),
                    &k,
                    &obs.rgb,
                    &obs.goal_rgb,
                    warm.as_ref(),
                )?;
                let every = self.config.reanchor_every_steps;
                let reanchor = warm.is_some() && every > 0 && obs.step.is_multiple_of(every);
                let mut flow = if reanchor {
                    let cold = dis_flow(self.dis.as_mut(), &k, &obs.rgb, &obs.goal_rgb, None)?;
                    fuse_by_residual(
                        &grey_image(&obs.rgb)?,
                        &grey_image(&obs.goal_rgb)?,
                        &[&estimate, &cold],
                    )?
                    .flow
                } else {
                    estimate
                };
                if self.config.visibility_check {
                    if let (Some(w), false) = (&warm, reanchor) {
                        // A warm step keeps the last check's mask, moved
                        // with the flow (`compose_flows`).
                        for (v, &ok) in flow.valid.iter_mut().zip(&w.valid) {
                            *v &= ok;
                        }
                    } else {
                        // A cold call: check the round trip through the goal.
                        let back = dis_flow(self.dis.as_mut(), &k, &obs.goal_rgb, &obs.rgb, None)?;
                        flow.valid = visible_mask_from_flows(&flow, &back)?;
                    }
                }
                flow
            }
        };
        let flow_time = clock.elapsed();
        let form = FlowQuadraticForm::from_flow(
            &flow_to_goal,
            &depth.inverse_depth_per_m,
            &depth.valid,
            &k,
        )?;
        if form.pixel_count == 0 {
            // Say which estimate gave out: they fail for different reasons.
            let count = |m: &[bool]| m.iter().filter(|&&v| v).count();
            return Err(PerceptionError::Degenerate(format!(
                "no pixel has both valid flow and valid depth (of {} pixels, {} with valid flow, {} with valid depth)",
                depth.valid.len(),
                count(&flow_to_goal.valid),
                count(&depth.valid)
            )));
        }
        self.previous = Some(PreviousFrame {
            rgb: obs.rgb.clone(),
            flow_to_goal: flow_to_goal.clone(),
            depth_m: obs.privileged.depth.depth_m.clone(),
            depth_valid: obs.privileged.depth.valid.clone(),
            world_from_camera: obs.privileged.world_from_camera,
        });
        self.previous_depth = Some(depth.clone());
        self.last_timing = PerceptionTiming {
            flow: flow_time,
            depth: depth_time,
        };
        Ok(Percept {
            flow_to_goal,
            depth,
            form,
        })
    }

    fn depth(
        &mut self,
        obs: &Observation,
        executed: Option<&Twist>,
        k: &Intrinsics,
    ) -> Result<DepthEstimate, PerceptionError> {
        let cfg = self.config.depth.clone();
        match cfg.kind {
            DepthKind::Exact => {
                let d = &obs.privileged.depth;
                Ok(DepthEstimate::from_depth(&d.depth_m, &d.valid))
            }
            DepthKind::Constant => Ok(DepthEstimate::constant(k, cfg.constant_depth_m)),
            DepthKind::FlowDepth | DepthKind::Heuristic => {
                let (Some(_), Some(v)) = (&self.previous, executed) else {
                    return Ok(DepthEstimate {
                        fallback: true,
                        ..DepthEstimate::constant(k, cfg.constant_depth_m)
                    });
                };
                let flow = self.flow_to_previous(obs, v, k)?;
                if cfg.kind == DepthKind::Heuristic {
                    return Ok(heuristic_depth(&flow));
                }
                // An estimate not from the filter (the first frame's constant
                // depth) carries no information: infinite variance.
                let previous = self.previous_depth.take().map(|estimate| {
                    let variance_per_m2 = match self.previous_depth_variance.take() {
                        Some(v) if v.len() == estimate.inverse_depth_per_m.len() => v,
                        _ => vec![f32::INFINITY; estimate.inverse_depth_per_m.len()],
                    };
                    FusedDepth {
                        estimate,
                        variance_per_m2,
                    }
                });
                let fused = fuse_flow_depth(&flow, v, obs.dt_s, k, &cfg, previous.as_ref())?;
                self.previous_depth_variance = Some(fused.variance_per_m2);
                Ok(fused.estimate)
            }
        }
    }

    /// `F(I_t, I_{t-1})` from the configured flow source.
    fn flow_to_previous(
        &mut self,
        obs: &Observation,
        executed: &Twist,
        k: &Intrinsics,
    ) -> Result<FlowField, PerceptionError> {
        let Some(prev) = &self.previous else {
            return Err(PerceptionError::Input("no previous frame".into()));
        };
        match self.config.flow {
            FlowKind::Dis => {
                // The motion the last depth estimate predicts seeds the search.
                let warm = self
                    .previous_depth
                    .as_ref()
                    .map(|d| predicted_flow(d, executed, -obs.dt_s, k));
                let dis = self.depth_dis.as_mut().or(self.dis.as_mut());
                dis_flow(dis, k, &obs.rgb, &prev.rgb, warm.as_ref())
            }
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
                .map_err(PerceptionError::from)
            }
        }
    }
}

/// `F(a, b)` by `dis` with the camera's calibration, which makes a cold
/// call's epipolar geometry an essential matrix (see
/// `DisConfig::intrinsics`).
fn dis_flow(
    dis: Option<&mut DisFlow>,
    k: &Intrinsics,
    a: &mpcvs_env::RgbImage,
    b: &mpcvs_env::RgbImage,
    warm: Option<&FlowField>,
) -> Result<FlowField, PerceptionError> {
    let dis = dis.ok_or_else(|| PerceptionError::Config {
        field: "perception.flow".into(),
        message: "dis flow requested but no estimator was built".into(),
    })?;
    if dis.config().intrinsics != Some(*k) {
        dis.set_intrinsics(Some(*k))?;
    }
    Ok(dis.estimate(a, b, warm)?.flow)
}

/// The flow the interaction model predicts for flying `twist` for `dt_s`
/// (negative to go back in time), from a depth estimate.
pub fn predicted_flow(
    depth: &DepthEstimate,
    twist: &Twist,
    dt_s: f64,
    k: &Intrinsics,
) -> FlowField {
    let (w, h) = (k.width as usize, k.height as usize);
    let u = twist.to_array().map(|c| c * dt_s);
    let n = k.pixel_count();
    let mut flow_px = vec![[0.0f32; 2]; n];
    let mut valid = vec![false; n];
    // Per row, so that no pixel divides its index; the arithmetic per pixel
    // is that of `interaction_rows`, in the same order.
    let xs: Vec<f64> = (0..w).map(|i| k.normalized_from_pixel(i, 0).0).collect();
    for j in 0..h {
        let y = k.normalized_from_pixel(0, j).1;
        let row = j * w..(j + 1) * w;
        let (Some(rho_row), Some(ok_row)) = (
            depth.inverse_depth_per_m.get(row.clone()),
            depth.valid.get(row.clone()),
        ) else {
            continue;
        };
        let out = flow_px[row.clone()].iter_mut().zip(&mut valid[row]);
        for (((f, v), (&x, &rho)), &ok) in out.zip(xs.iter().zip(rho_row)).zip(ok_row) {
            let (lx, ly) = crate::interaction::interaction_rows(x, y, f64::from(rho), k.fx, k.fy);
            let fu: f64 = (0..6).map(|a| lx[a] * u[a]).sum();
            let fv: f64 = (0..6).map(|a| ly[a] * u[a]).sum();
            *f = [fu as f32, fv as f32];
            *v = ok;
        }
    }
    FlowField {
        width: k.width,
        height: k.height,
        flow_px,
        valid,
    }
}

/// `F(I_t, I*)` from `F(I_t, I_{t-1})` (`step`) and `F(I_{t-1}, I*)`
/// (`previous`): `step(x) + previous(x + step(x))`, bilinear. Valid where
/// `step` is and all four taps of `previous` are. Sampling `previous` at the
/// moved pixel matters: the flow to a far goal varies by a fraction of a
/// pixel per pixel, and by far more at depth edges.
fn compose_flows(step: FlowField, previous: &FlowField) -> FlowField {
    let (w, h) = (step.width as usize, step.height as usize);
    let mut out = step;
    // Row by row: a division per pixel to recover (x, y) cost as much as
    // the rest of the loop.
    let pixels = out.flow_px.iter_mut().zip(out.valid.iter_mut());
    let coords = (0..h).flat_map(|y| (0..w).map(move |x| (x, y)));
    for ((x, y), (f, valid)) in coords.zip(pixels) {
        if !*valid {
            continue;
        }
        let (sx, sy) = (x as f32 + f[0], y as f32 + f[1]);
        // All four taps inside: `0 <= floor(s) <= len - 2`, that is
        // `0 <= s < len - 1` (false for NaN). Tested before flooring, the
        // floor is a truncation: no libm call, no float-to-u64 casts.
        if !(sx >= 0.0 && sy >= 0.0 && sx < (w - 1) as f32 && sy < (h - 1) as f32) {
            *valid = false;
            continue;
        }
        let (xi, yi) = (sx as i32, sy as i32);
        let (ax, ay) = (sx - xi as f32, sy - yi as f32);
        let j = yi as usize * w + xi as usize;
        let taps = [
            (j, (1.0 - ax) * (1.0 - ay)),
            (j + 1, ax * (1.0 - ay)),
            (j + w, (1.0 - ax) * ay),
            (j + w + 1, ax * ay),
        ];
        if taps.iter().any(|&(t, _)| !previous.valid[t]) {
            *valid = false;
            continue;
        }
        for c in 0..2 {
            f[c] += taps
                .iter()
                .map(|&(t, weight)| weight * previous.flow_px[t][c])
                .sum::<f32>();
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_depth_flow_level_must_be_a_level_of_the_pyramid() {
        let mut config = PerceptionConfig::default();
        config.depth.flow_level = config.dis.pyramid_levels;
        let Err(e) = Perception::new(config.clone()) else {
            panic!("a level beyond the pyramid was accepted");
        };
        assert!(e.to_string().contains("depth.flow_level"), "{e}");
        config.depth.flow_level = config.dis.pyramid_levels - 1;
        assert!(Perception::new(config).is_ok());
    }

    #[test]
    fn the_depth_flow_has_its_own_estimator_only_at_another_level() {
        let mut config = PerceptionConfig::default();
        assert!(Perception::new(config.clone()).is_ok_and(|p| p.depth_dis.is_some()));
        config.depth.flow_level = config.dis.warm_start_level;
        assert!(Perception::new(config.clone()).is_ok_and(|p| p.depth_dis.is_none()));
        config.flow = FlowKind::Exact;
        config.depth.flow_level = 2;
        assert!(Perception::new(config).is_ok_and(|p| p.depth_dis.is_none()));
    }
}

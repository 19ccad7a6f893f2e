//! The MPC loop shared by `mpc-lstm` and `mpc-mlp` (Katara et al., DeepMPCVS,
//! CoRL 2020, Sec. 3 and Alg. 1): at every
//! control step, train the control network for M Adam iterations on the flow
//! loss `|dt * sum_k L v_k - F(I_t, I*)|^2` (the exact 6x6 quadratic form),
//! warm-starting weights and optimiser state, then execute one velocity.

use std::borrow::Cow;

use nalgebra::Vector6;
use serde::{Deserialize, Serialize};

use crate::AgentError;
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::{ControlNetwork, Velocity};
use mpcvs_perception::interaction::FlowQuadraticForm;

/// How the pixel-summed loss is scaled before differentiation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossScaling {
    /// Mean squared flow error per valid pixel (px^2): independent of resolution.
    Mean,
    /// The plain sum over pixels (as the original code).
    Sum,
}

/// What the optimiser minimises over the summed displacement `s = dt sum v_k`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LossMetric {
    /// The paper's flow loss `|L s - F|^2` (as the 6x6 quadratic form).
    Flow,
    /// The same minimiser `s* = H^-1 g`, measured as `|s - s*|^2` in
    /// metres and radians: Gauss-Newton preconditioning. The flow loss is
    /// badly conditioned along the translation-rotation ambiguity (a sideways
    /// shift looks like a pan on a far wall), where gradient descent stalls
    /// centimetres from the goal; this metric has no weak direction.
    Twist,
}

impl LossMetric {
    /// The quadratic form to minimise under this metric (borrowed for `Flow`).
    pub fn form(self, flow_form: &FlowQuadraticForm) -> Cow<'_, FlowQuadraticForm> {
        match self {
            LossMetric::Flow => Cow::Borrowed(flow_form),
            LossMetric::Twist => Cow::Owned(flow_form.in_twist_metric()),
        }
    }
}

/// Settings of the MPC optimisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MpcConfig {
    /// Planning horizon T, in control steps (the paper, Sec. 3.3: T = 5).
    /// Default 5.
    pub horizon: usize,
    /// Adam iterations per control step, M (the paper, Sec. 3.3: M = 100).
    /// Default 100.
    pub iterations: usize,
    /// The Adam optimiser the control network is trained with (the
    /// `[mpc.adam]` table). Default [`AdamConfig::default`].
    pub adam: AdamConfig,
    /// Which predicted velocity to execute: 0 is the first (the paper, Alg. 1),
    /// 1 the second (the original code). Default 0.
    pub execute_index: usize,
    /// How the pixel-summed loss is scaled. Default `mean`.
    pub loss_scaling: LossScaling,
    /// What the optimiser minimises: the paper's flow loss (eq. 6) or the
    /// same minimiser in the twist metric. Default `twist`.
    pub loss_metric: LossMetric,
    /// Network outputs in (-1, 1) are multiplied by this: m/s for the three
    /// linear components, rad/s for the angular ones. Default 1.0 each.
    pub velocity_scale: [f64; 6],
    /// Weight of the smoothness term `sum_k |v_k - v_{k-1}|^2 dt^2` inside the
    /// horizon, relative to the main loss. The main loss sees only the sum of
    /// the velocities, so without it the optimiser may push all the motion
    /// into later steps and keep the executed first velocity at zero, a stall
    /// measured on test-kitchen-a; any weight > 0 prefers even plans.
    /// Default 0.1.
    pub smoothness: f64,
    /// Magnitude of the seeded random initial velocity v0 fed to the network
    /// at the first step (in network units, i.e. a fraction of the scale; the
    /// paper, Alg. 1, line 1): each component is drawn uniformly between
    /// `-initial_velocity` and `initial_velocity`. Default 0.01.
    pub initial_velocity: f64,
}

impl Default for MpcConfig {
    fn default() -> Self {
        MpcConfig {
            horizon: 5,
            iterations: 100,
            adam: AdamConfig::default(),
            execute_index: 0,
            loss_scaling: LossScaling::Mean,
            // Chosen on training scenes: with the flow metric, MPC-LSTM stalled
            // 2 cm from the goal on train-livingroom-01 at every learning rate.
            loss_metric: LossMetric::Twist,
            velocity_scale: [1.0; 6],
            smoothness: 0.1,
            initial_velocity: 0.01,
        }
    }
}

impl MpcConfig {
    /// Reject out-of-range values; the error names the first offending key.
    pub fn validate(&self) -> Result<(), AgentError> {
        let bad = |field: &str, message: String| {
            Err(AgentError::Config {
                field: field.into(),
                message,
            })
        };
        if self.horizon == 0 || self.horizon > 100 {
            return bad("horizon", format!("{} must be in 1..=100", self.horizon));
        }
        if self.execute_index >= self.horizon {
            return bad(
                "execute_index",
                format!(
                    "{} must be below the horizon {}",
                    self.execute_index, self.horizon
                ),
            );
        }
        if self
            .velocity_scale
            .iter()
            .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return bad("velocity_scale", "components must be finite and > 0".into());
        }
        let lr = self.adam.learning_rate;
        if !(lr.is_finite() && lr > 0.0) {
            return bad("adam.learning_rate", format!("{lr} must be finite and > 0"));
        }
        if !(self.smoothness.is_finite() && self.smoothness >= 0.0) {
            return bad(
                "smoothness",
                format!("{} must be finite and >= 0", self.smoothness),
            );
        }
        if !(self.initial_velocity.is_finite() && self.initial_velocity.abs() < 1.0) {
            return bad("initial_velocity", "must be finite and in (-1, 1)".into());
        }
        Ok(())
    }
}

/// The result of one MPC step.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The optimised velocity sequence, in m/s and rad/s.
    pub velocities: Vec<Velocity>,
    /// The loss at the first iteration, before any update (smoothness term
    /// included; the loss after, if there were no iterations).
    pub loss_before: f64,
    /// The loss of the final plan (main term only, without smoothness).
    pub loss_after: f64,
}

/// A control network with its persistent optimiser.
pub struct MpcOptimizer<N: ControlNetwork> {
    /// The control network being trained.
    pub network: N,
    adam: Adam,
    grad: Vec<f64>,
    d_outputs: Vec<Velocity>,
}

impl<N: ControlNetwork> MpcOptimizer<N> {
    /// Wrap `network` with a fresh Adam state for its parameters.
    pub fn new(network: N, adam: AdamConfig) -> Self {
        let n = network.parameters().len();
        MpcOptimizer {
            adam: Adam::new(adam, n),
            grad: vec![0.0; n],
            d_outputs: vec![[0.0; 6]; network.horizon()],
            network,
        }
    }

    /// Loss of an output sequence (network units) and dLoss/ds.
    fn loss_and_gradient(
        outputs: &[Velocity],
        form: &FlowQuadraticForm,
        scale: &[f64; 6],
        dt_s: f64,
        norm: f64,
    ) -> (f64, Vector6<f64>) {
        let mut s = Vector6::zeros();
        for o in outputs {
            for a in 0..6 {
                s[a] += dt_s * o[a] * scale[a];
            }
        }
        (form.loss(&s) / norm, form.gradient(&s) / norm)
    }

    /// Train for `config.iterations` on `form` and return the plan.
    pub fn plan(
        &mut self,
        form: &FlowQuadraticForm,
        previous: &Velocity,
        dt_s: f64,
        config: &MpcConfig,
    ) -> Plan {
        let norm = match config.loss_scaling {
            LossScaling::Mean => form.pixel_count.max(1) as f64,
            LossScaling::Sum => 1.0,
        };
        let form = config.loss_metric.form(form);
        let form = form.as_ref();
        let scale = config.velocity_scale;
        // The smoothness term in the main loss's units (curvature per s^2).
        let smooth_w = config.smoothness * form.h.trace() / 6.0 / norm * dt_s * dt_s;
        let mut loss_before = f64::NAN;
        for it in 0..config.iterations {
            let outputs = self.network.forward(previous);
            let (mut loss, ds) = Self::loss_and_gradient(outputs, form, &scale, dt_s, norm);
            for d in self.d_outputs.iter_mut() {
                for a in 0..6 {
                    d[a] = dt_s * scale[a] * ds[a];
                }
            }
            for k in 1..outputs.len() {
                for a in 0..6 {
                    let diff = scale[a] * (outputs[k][a] - outputs[k - 1][a]);
                    loss += smooth_w * diff * diff;
                    self.d_outputs[k][a] += 2.0 * smooth_w * diff * scale[a];
                    self.d_outputs[k - 1][a] -= 2.0 * smooth_w * diff * scale[a];
                }
            }
            if it == 0 {
                loss_before = loss;
            }
            self.network.backward(&self.d_outputs, &mut self.grad);
            self.adam.step(self.network.parameters_mut(), &self.grad);
        }
        let outputs = self.network.forward(previous).to_vec();
        let (loss_after, _) = Self::loss_and_gradient(&outputs, form, &scale, dt_s, norm);
        if config.iterations == 0 {
            loss_before = loss_after;
        }
        Plan {
            velocities: outputs
                .iter()
                .map(|o| std::array::from_fn(|a| o[a] * scale[a]))
                .collect(),
            loss_before,
            loss_after,
        }
    }
}

/// An MPC agent around any control network: perception, planning, execution.
pub struct MpcAgent<N: ControlNetwork> {
    name: &'static str,
    /// The full configuration of the agent that wraps this loop.
    config_table: toml::Table,
    /// The MPC optimisation settings.
    pub config: MpcConfig,
    perception: mpcvs_perception::servo::Perception,
    make_network: Box<dyn Fn(u64) -> N + Send>,
    optimizer: MpcOptimizer<N>,
    last_command: Option<mpcvs_env::Twist>,
    initial_velocity: Velocity,
    /// The last plan, for diagnostics.
    pub last_plan: Option<Plan>,
}

impl<N: ControlNetwork> MpcAgent<N> {
    /// Build the loop: `name` is the agent's registered name, `config_table`
    /// the configuration it reports, `make_network` builds a fresh network
    /// from a seed. An error if `config` is out of range or the perception
    /// cannot be built.
    pub fn new(
        name: &'static str,
        config_table: toml::Table,
        config: MpcConfig,
        perception: mpcvs_perception::servo::PerceptionConfig,
        make_network: Box<dyn Fn(u64) -> N + Send>,
    ) -> Result<Self, AgentError> {
        config.validate()?;
        let perception = mpcvs_perception::servo::Perception::new(perception)?;
        let optimizer = MpcOptimizer::new(make_network(0), config.adam.clone());
        let mut agent = MpcAgent {
            name,
            config_table,
            config,
            perception,
            make_network,
            optimizer,
            last_command: None,
            initial_velocity: [0.0; 6],
            last_plan: None,
        };
        agent.reset(0);
        Ok(agent)
    }

    /// The perception settings in effect.
    pub fn perception_config(&self) -> &mpcvs_perception::servo::PerceptionConfig {
        self.perception.config()
    }

    /// Start over: fresh seeded weights, optimiser state and v0.
    pub fn reset(&mut self, seed: u64) {
        use rand::{RngExt, SeedableRng};
        use rand_chacha::ChaCha12Rng;
        self.optimizer = MpcOptimizer::new((self.make_network)(seed), self.config.adam.clone());
        self.perception.reset();
        self.last_command = None;
        self.last_plan = None;
        let mut rng = ChaCha12Rng::seed_from_u64(seed ^ 0x0F0F_F0F0);
        let m = self.config.initial_velocity;
        self.initial_velocity = std::array::from_fn(|_| {
            if m > 0.0 {
                rng.random_range(-m..m)
            } else {
                0.0
            }
        });
    }

    /// One MPC step.
    pub fn act(&mut self, obs: &mpcvs_env::Observation) -> Result<mpcvs_env::Twist, AgentError> {
        let p = self.perception.perceive(obs)?;
        let scale = self.config.velocity_scale;
        let previous: Velocity = match &self.last_command {
            Some(t) => {
                let a = t.to_array();
                std::array::from_fn(|k| (a[k] / scale[k]).clamp(-1.0, 1.0))
            }
            None => self.initial_velocity,
        };
        let plan = self
            .optimizer
            .plan(&p.form, &previous, obs.dt_s, &self.config);
        let v = plan
            .velocities
            .get(self.config.execute_index)
            .copied()
            .ok_or_else(|| AgentError::Degenerate("empty plan".into()))?;
        let t = crate::agent::finite_command(mpcvs_env::Twist::from_array(v), self.name)?;
        self.last_plan = Some(plan);
        self.last_command = Some(t);
        Ok(t)
    }
}

/// Reject network sizes no laptop should train 100 times per step.
pub fn validate_network_size(layers: usize, hidden: usize) -> Result<(), AgentError> {
    if layers == 0 || hidden == 0 || layers > 16 || hidden > 512 {
        return Err(AgentError::Config {
            field: "layers/hidden".into(),
            message: format!("{layers} layers of {hidden} units: expected 1..=16 of 1..=512"),
        });
    }
    Ok(())
}

impl<N: ControlNetwork + 'static> crate::Agent for MpcAgent<N> {
    fn name(&self) -> &'static str {
        self.name
    }

    fn reset(&mut self, seed: u64) {
        MpcAgent::reset(self, seed);
    }

    fn act(&mut self, obs: &mpcvs_env::Observation) -> Result<mpcvs_env::Twist, AgentError> {
        MpcAgent::act(self, obs)
    }

    fn config(&self) -> toml::Table {
        self.config_table.clone()
    }

    fn privileged_inputs(&self) -> crate::PrivilegedInputs {
        self.perception.privileged_inputs()
    }

    fn perception_timing(&self) -> mpcvs_perception::servo::PerceptionTiming {
        self.perception.last_timing()
    }

    fn perceived_flow_to_goal(&self) -> Option<&mpcvs_env::FlowField> {
        self.perception.last_flow_to_goal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::lstm::Lstm;
    use crate::nn::mlp::Mlp;
    use nalgebra::Matrix6;

    fn random_form(seed: u64) -> FlowQuadraticForm {
        use rand::{RngExt, SeedableRng};
        use rand_chacha::ChaCha12Rng;
        let mut rng = ChaCha12Rng::seed_from_u64(seed);
        let a = Matrix6::from_fn(|_, _| rng.random_range(-100.0..100.0));
        FlowQuadraticForm {
            h: a.transpose() * a + Matrix6::identity() * 10.0,
            g: Vector6::from_fn(|_, _| rng.random_range(-50.0..50.0)),
            c: 1000.0,
            pixel_count: 1,
        }
    }

    /// Finite differences of the full loss against backpropagation.
    fn check_gradients<N: ControlNetwork>(mut net: N) {
        let form = random_form(3);
        let scale = [1.0, 0.5, 1.0, 0.8, 1.0, 1.0];
        let dt = 0.05;
        let prev = [0.1, -0.2, 0.05, 0.0, 0.3, -0.1];
        let loss_of = |net: &mut N| {
            let o = net.forward(&prev).to_vec();
            MpcOptimizer::<N>::loss_and_gradient(&o, &form, &scale, dt, 1.0)
        };
        let (_, ds) = loss_of(&mut net);
        let d_out: Vec<Velocity> = (0..net.horizon())
            .map(|_| std::array::from_fn(|a| dt * scale[a] * ds[a]))
            .collect();
        let mut grad = vec![0.0; net.parameters().len()];
        net.backward(&d_out, &mut grad);
        let eps = 1e-6;
        // Relative to each entry, floored at a small fraction of the largest
        // gradient: finite differences cannot resolve entries far below it.
        let floor = 1e-3 * grad.iter().fold(0.0f64, |m, g| m.max(g.abs()));
        let mut worst: f64 = 0.0;
        for p in (0..grad.len()).step_by((grad.len() / 60).max(1)) {
            let orig = net.parameters()[p];
            net.parameters_mut()[p] = orig + eps;
            let (lp, _) = loss_of(&mut net);
            net.parameters_mut()[p] = orig - eps;
            let (lm, _) = loss_of(&mut net);
            net.parameters_mut()[p] = orig;
            let fd = (lp - lm) / (2.0 * eps);
            let rel = (fd - grad[p]).abs() / fd.abs().max(grad[p].abs()).max(floor);
            worst = worst.max(rel);
        }
        eprintln!("worst relative gradient error {worst:.2e} (floor {floor:.2e})");
        assert!(worst < 1e-5, "worst relative gradient error {worst}");
    }

    #[test]
    fn lstm_gradients_match_finite_differences() {
        check_gradients(Lstm::new(5, 6, 5, 1));
        check_gradients(Lstm::new(1, 16, 5, 2));
    }

    #[test]
    fn mlp_gradients_match_finite_differences() {
        check_gradients(Mlp::new(2, 16, 5, 1));
    }

    #[test]
    fn planning_reduces_the_loss() {
        let form = random_form(5);
        let mut opt = MpcOptimizer::new(
            Lstm::new(2, 16, 5, 1),
            AdamConfig {
                learning_rate: 1e-2,
                ..AdamConfig::default()
            },
        );
        let config = MpcConfig::default();
        let plan = opt.plan(&form, &[0.0; 6], 0.05, &config);
        assert!(plan.loss_after < plan.loss_before, "{plan:?}");
    }
}

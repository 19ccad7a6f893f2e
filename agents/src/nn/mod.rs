//! Tiny hand-written networks with exact backpropagation and Adam.
//!
//! The MPC agents train a control network for M iterations at every control
//! step on a 6x6 quadratic loss; at that size a general tensor library is
//! dominated by per-op overhead, so the forward and backward passes here are
//! written out (f64, no allocation per iteration after the first).

pub mod adam;
pub mod lstm;
pub mod mlp;

/// Velocities per horizon step: six components in (-1, 1) times the scale.
pub type Velocity = [f64; 6];

/// A network that maps the previous velocity to a sequence of `horizon`
/// velocities, with gradients of a loss on that sequence.
pub trait ControlNetwork: Send {
    fn horizon(&self) -> usize;
    fn parameters(&self) -> &[f64];
    fn parameters_mut(&mut self) -> &mut [f64];
    /// Predict the velocity sequence (components in (-1, 1)) from the previous
    /// velocity (also in (-1, 1) units), keeping what `backward` needs.
    fn forward(&mut self, previous: &Velocity) -> &[Velocity];
    /// Given dLoss/dOutput for each step of the last `forward`, write
    /// dLoss/dParameters into `grad` (overwritten).
    fn backward(&mut self, d_outputs: &[Velocity], grad: &mut [f64]);
}

#[inline]
pub(crate) fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

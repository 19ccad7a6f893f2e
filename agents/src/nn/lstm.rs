//! A stacked LSTM unrolled autoregressively: the previous velocity goes in,
//! each step's output is the next step's input, outputs pass through `tanh`.
//!
//! The MPC runs forward and backward 100 times per control step on a network
//! of a few thousand weights, so every buffer lives in flat vectors sized in
//! `new` and reused: no allocation per iteration.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use super::{ControlNetwork, Velocity, sigmoid};

const IO: usize = 6;

/// Per-layer offsets into the flat parameter vector and the caches.
#[derive(Clone, Debug)]
struct LayerLayout {
    input: usize,
    /// `4H x (input + H)` row-major, gate blocks in the order i, f, g, o.
    w: usize,
    b: usize,
    /// Offset of this layer's `[u; h_prev]` within one time step of `concat`.
    concat: usize,
}

#[derive(Clone, Debug)]
pub struct Lstm {
    layers: Vec<LayerLayout>,
    hidden: usize,
    horizon: usize,
    w_out: usize,
    b_out: usize,
    params: Vec<f64>,
    /// Length of one time step in `concat`: the sum of the layers' widths.
    concat_stride: usize,
    /// `[u; h_prev]` per time step and layer.
    concat: Vec<f64>,
    /// Activated gates i, f, g, o (`4H`) per `(t, l)`.
    gates: Vec<f64>,
    /// Cell state (`H`) per `(t, l)`.
    cell: Vec<f64>,
    tanh_cell: Vec<f64>,
    /// Top-layer hidden state (`H`) per step.
    top_h: Vec<f64>,
    outputs: Vec<Velocity>,
    /// dLoss/d(gate pre-activations) per `(t, l)`, kept so that the weight
    /// gradients are summed over time in one pass after the recursion.
    dz: Vec<f64>,
    /// dLoss/d(output pre-activation) per step.
    da: Vec<Velocity>,
    /// Gradients flowing back in time, per layer (`H` each).
    dh_next: Vec<f64>,
    dc_next: Vec<f64>,
    /// dLoss/d`[u; h_prev]` of the current layer, and dLoss/d(its input u).
    dconcat: Vec<f64>,
    dh_above: Vec<f64>,
}

impl Lstm {
    /// Weights uniform in ±1/sqrt(hidden) (the usual LSTM initialisation), seeded.
    pub fn new(layers: usize, hidden: usize, horizon: usize, seed: u64) -> Self {
        let layers = layers.max(1);
        let hidden = hidden.max(1);
        let horizon = horizon.max(1);
        let mut offset = 0;
        let mut concat_stride = 0;
        let mut layout = Vec::with_capacity(layers);
        for l in 0..layers {
            let input = if l == 0 { IO } else { hidden };
            let w = offset;
            offset += 4 * hidden * (input + hidden);
            let b = offset;
            offset += 4 * hidden;
            layout.push(LayerLayout {
                input,
                w,
                b,
                concat: concat_stride,
            });
            concat_stride += input + hidden;
        }
        let w_out = offset;
        offset += IO * hidden;
        let b_out = offset;
        offset += IO;
        let bound = 1.0 / (hidden as f64).sqrt();
        let mut rng = StdRng::seed_from_u64(seed);
        let params = (0..offset)
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        let cells = horizon * layers * hidden;
        let widest = IO.max(hidden) + hidden;
        Lstm {
            layers: layout,
            hidden,
            horizon,
            w_out,
            b_out,
            params,
            concat_stride,
            concat: vec![0.0; horizon * concat_stride],
            gates: vec![0.0; 4 * cells],
            cell: vec![0.0; cells],
            tanh_cell: vec![0.0; cells],
            top_h: vec![0.0; horizon * hidden],
            outputs: vec![[0.0; IO]; horizon],
            dz: vec![0.0; 4 * cells],
            da: vec![[0.0; IO]; horizon],
            dh_next: vec![0.0; layers * hidden],
            dc_next: vec![0.0; layers * hidden],
            dconcat: vec![0.0; widest],
            dh_above: vec![0.0; IO.max(hidden)],
        }
    }
}

/// `sum a_i b_i`, in index order.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `y += a x`.
#[inline]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

impl ControlNetwork for Lstm {
    fn horizon(&self) -> usize {
        self.horizon
    }

    fn parameters(&self) -> &[f64] {
        &self.params
    }

    fn parameters_mut(&mut self) -> &mut [f64] {
        &mut self.params
    }

    fn forward(&mut self, previous: &Velocity) -> &[Velocity] {
        let hd = self.hidden;
        let nl = self.layers.len();
        let stride = self.concat_stride;
        // Hidden and cell states start at zero at every MPC step.
        for lay in &self.layers {
            self.concat[lay.concat + lay.input..lay.concat + lay.input + hd].fill(0.0);
        }
        self.concat[self.layers[0].concat..][..IO].copy_from_slice(previous);
        for t in 0..self.horizon {
            for (l, lay) in self.layers.iter().enumerate() {
                let width = lay.input + hd;
                let at = (t * nl + l) * hd;
                let x = &self.concat[t * stride + lay.concat..][..width];
                let w = &self.params[lay.w..lay.w + 4 * hd * width];
                let b = &self.params[lay.b..lay.b + 4 * hd];
                let gates = &mut self.gates[4 * at..4 * (at + hd)];
                for ((z, row), bias) in gates.iter_mut().zip(w.chunks_exact(width)).zip(b) {
                    *z = bias + dot(row, x);
                }
                let (ig, rest) = gates.split_at_mut(hd);
                let (fg, rest) = rest.split_at_mut(hd);
                let (gg, og) = rest.split_at_mut(hd);
                ig.iter_mut().for_each(|v| *v = sigmoid(*v));
                fg.iter_mut().for_each(|v| *v = sigmoid(*v));
                gg.iter_mut().for_each(|v| *v = v.tanh());
                og.iter_mut().for_each(|v| *v = sigmoid(*v));
                for k in 0..hd {
                    let c_prev = if t > 0 {
                        self.cell[at - nl * hd + k]
                    } else {
                        0.0
                    };
                    let cn = fg[k] * c_prev + ig[k] * gg[k];
                    self.cell[at + k] = cn;
                    self.tanh_cell[at + k] = cn.tanh();
                }
                // h feeds the next layer now and this layer at the next step.
                let above = if l + 1 < nl {
                    t * stride + self.layers[l + 1].concat
                } else {
                    usize::MAX
                };
                let next = if t + 1 < self.horizon {
                    (t + 1) * stride + lay.concat + lay.input
                } else {
                    usize::MAX
                };
                for k in 0..hd {
                    let h = og[k] * self.tanh_cell[at + k];
                    if above != usize::MAX {
                        self.concat[above + k] = h;
                    } else {
                        self.top_h[t * hd + k] = h;
                    }
                    if next != usize::MAX {
                        self.concat[next + k] = h;
                    }
                }
            }
            let u = &self.top_h[t * hd..(t + 1) * hd];
            let w = &self.params[self.w_out..self.w_out + IO * hd];
            let b = &self.params[self.b_out..self.b_out + IO];
            let mut y = [0.0; IO];
            for ((yj, row), bias) in y.iter_mut().zip(w.chunks_exact(hd)).zip(b) {
                *yj = (bias + dot(row, u)).tanh();
            }
            self.outputs[t] = y;
            if t + 1 < self.horizon {
                self.concat[(t + 1) * stride + self.layers[0].concat..][..IO].copy_from_slice(&y);
            }
        }
        &self.outputs
    }

    fn backward(&mut self, d_outputs: &[Velocity], grad: &mut [f64]) {
        let hd = self.hidden;
        let nl = self.layers.len();
        let stride = self.concat_stride;
        self.dh_next.fill(0.0);
        self.dc_next.fill(0.0);
        // Gradient reaching step t's input, i.e. step t-1's output.
        let mut dx_in = [0.0; IO];
        let w_out = &self.params[self.w_out..self.w_out + IO * hd];
        for t in (0..self.horizon).rev() {
            let y = self.outputs[t];
            let da = &mut self.da[t];
            for j in 0..IO {
                let dy = d_outputs.get(t).map_or(0.0, |d| d[j]) + dx_in[j];
                da[j] = dy * (1.0 - y[j] * y[j]);
            }
            let dh_above = &mut self.dh_above[..hd];
            dh_above.fill(0.0);
            for (daj, row) in da.iter().zip(w_out.chunks_exact(hd)) {
                axpy(dh_above, *daj, row);
            }
            for l in (0..nl).rev() {
                let lay = &self.layers[l];
                let width = lay.input + hd;
                let at = (t * nl + l) * hd;
                let gates = &self.gates[4 * at..4 * (at + hd)];
                let (ig, rest) = gates.split_at(hd);
                let (fg, rest) = rest.split_at(hd);
                let (gg, og) = rest.split_at(hd);
                let tc = &self.tanh_cell[at..at + hd];
                let dz = &mut self.dz[4 * at..4 * (at + hd)];
                let dh_next = &mut self.dh_next[l * hd..(l + 1) * hd];
                let dc_next = &mut self.dc_next[l * hd..(l + 1) * hd];
                for k in 0..hd {
                    let c_prev = if t > 0 {
                        self.cell[at - nl * hd + k]
                    } else {
                        0.0
                    };
                    let dh = self.dh_above[k] + dh_next[k];
                    let dc = dh * og[k] * (1.0 - tc[k] * tc[k]) + dc_next[k];
                    let d_o = dh * tc[k];
                    let d_i = dc * gg[k];
                    let d_g = dc * ig[k];
                    let d_f = dc * c_prev;
                    dc_next[k] = dc * fg[k];
                    dz[k] = d_i * ig[k] * (1.0 - ig[k]);
                    dz[hd + k] = d_f * fg[k] * (1.0 - fg[k]);
                    dz[2 * hd + k] = d_g * (1.0 - gg[k] * gg[k]);
                    dz[3 * hd + k] = d_o * og[k] * (1.0 - og[k]);
                }
                let dconcat = &mut self.dconcat[..width];
                dconcat.fill(0.0);
                let w = &self.params[lay.w..lay.w + 4 * hd * width];
                for (dzr, row) in dz.iter().zip(w.chunks_exact(width)) {
                    axpy(dconcat, *dzr, row);
                }
                dh_next.copy_from_slice(&dconcat[lay.input..]);
                self.dh_above[..lay.input].copy_from_slice(&dconcat[..lay.input]);
            }
            // Layer 0's input at step t is step t-1's output.
            dx_in = [0.0; IO];
            if t > 0 {
                dx_in.copy_from_slice(&self.dh_above[..IO]);
            }
        }
        // Weight gradients: sums over time of outer products, latest step first.
        for (l, lay) in self.layers.iter().enumerate() {
            let width = lay.input + hd;
            let gw = &mut grad[lay.w..lay.w + 4 * hd * width];
            gw.fill(0.0);
            for (r, row) in gw.chunks_exact_mut(width).enumerate() {
                for t in (0..self.horizon).rev() {
                    let dzr = self.dz[4 * (t * nl + l) * hd + r];
                    axpy(row, dzr, &self.concat[t * stride + lay.concat..][..width]);
                }
            }
            for (r, gb) in grad[lay.b..lay.b + 4 * hd].iter_mut().enumerate() {
                *gb = 0.0;
                for t in (0..self.horizon).rev() {
                    *gb += self.dz[4 * (t * nl + l) * hd + r];
                }
            }
        }
        let gw = &mut grad[self.w_out..self.w_out + IO * hd];
        gw.fill(0.0);
        for (j, row) in gw.chunks_exact_mut(hd).enumerate() {
            for t in (0..self.horizon).rev() {
                axpy(row, self.da[t][j], &self.top_h[t * hd..(t + 1) * hd]);
            }
        }
        for (j, gb) in grad[self.b_out..self.b_out + IO].iter_mut().enumerate() {
            *gb = 0.0;
            for t in (0..self.horizon).rev() {
                *gb += self.da[t][j];
            }
        }
    }
}

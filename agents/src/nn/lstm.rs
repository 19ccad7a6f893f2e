//! A stacked LSTM unrolled autoregressively: the previous velocity goes in,
//! each step's output is the next step's input, outputs pass through `tanh`.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use super::{ControlNetwork, Velocity, sigmoid};

const IO: usize = 6;

/// Per-layer offsets into the flat parameter vector.
#[derive(Clone, Debug)]
struct LayerLayout {
    input: usize,
    /// `4H x (input + H)` row-major, gate blocks in the order i, f, g, o.
    w: usize,
    b: usize,
}

/// What one time step of one layer keeps for backpropagation.
#[derive(Clone, Debug, Default)]
struct StepCache {
    /// `[u; h_prev]`.
    concat: Vec<f64>,
    i: Vec<f64>,
    f: Vec<f64>,
    g: Vec<f64>,
    o: Vec<f64>,
    c: Vec<f64>,
    c_prev: Vec<f64>,
    tanh_c: Vec<f64>,
}

#[derive(Clone, Debug)]
pub struct Lstm {
    layers: Vec<LayerLayout>,
    hidden: usize,
    horizon: usize,
    w_out: usize,
    b_out: usize,
    params: Vec<f64>,
    /// `cache[t][l]`.
    cache: Vec<Vec<StepCache>>,
    /// Top-layer hidden state per step.
    top_h: Vec<Vec<f64>>,
    outputs: Vec<Velocity>,
}

impl Lstm {
    /// Weights uniform in ±1/sqrt(hidden) (the usual LSTM initialisation), seeded.
    pub fn new(layers: usize, hidden: usize, horizon: usize, seed: u64) -> Self {
        let layers = layers.max(1);
        let hidden = hidden.max(1);
        let mut offset = 0;
        let mut layout = Vec::with_capacity(layers);
        for l in 0..layers {
            let input = if l == 0 { IO } else { hidden };
            let w = offset;
            offset += 4 * hidden * (input + hidden);
            let b = offset;
            offset += 4 * hidden;
            layout.push(LayerLayout { input, w, b });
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
        Lstm {
            layers: layout,
            hidden,
            horizon: horizon.max(1),
            w_out,
            b_out,
            params,
            cache: Vec::new(),
            top_h: Vec::new(),
            outputs: Vec::new(),
        }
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
        self.cache
            .resize_with(self.horizon, || vec![StepCache::default(); nl]);
        self.top_h.resize_with(self.horizon, || vec![0.0; hd]);
        self.outputs.resize(self.horizon, [0.0; IO]);
        // Hidden and cell states start at zero at every MPC step.
        let mut h = vec![vec![0.0; hd]; nl];
        let mut c = vec![vec![0.0; hd]; nl];
        let mut x: Vec<f64> = previous.to_vec();
        for t in 0..self.horizon {
            let mut u = x.clone();
            for (l, lay) in self.layers.iter().enumerate() {
                let sc = &mut self.cache[t][l];
                let width = lay.input + hd;
                sc.concat.clear();
                sc.concat.extend_from_slice(&u);
                sc.concat.extend_from_slice(&h[l]);
                for v in [
                    &mut sc.i,
                    &mut sc.f,
                    &mut sc.g,
                    &mut sc.o,
                    &mut sc.c,
                    &mut sc.c_prev,
                    &mut sc.tanh_c,
                ] {
                    v.resize(hd, 0.0);
                }
                for k in 0..hd {
                    let mut z = [0.0; 4];
                    for (gate, zg) in z.iter_mut().enumerate() {
                        let row = gate * hd + k;
                        let w = &self.params[lay.w + row * width..lay.w + (row + 1) * width];
                        *zg = self.params[lay.b + row]
                            + w.iter()
                                .zip(sc.concat.iter())
                                .map(|(a, b)| a * b)
                                .sum::<f64>();
                    }
                    let (ig, fg, gg, og) =
                        (sigmoid(z[0]), sigmoid(z[1]), z[2].tanh(), sigmoid(z[3]));
                    sc.c_prev[k] = c[l][k];
                    let cn = fg * c[l][k] + ig * gg;
                    let tc = cn.tanh();
                    sc.i[k] = ig;
                    sc.f[k] = fg;
                    sc.g[k] = gg;
                    sc.o[k] = og;
                    sc.c[k] = cn;
                    sc.tanh_c[k] = tc;
                }
                for k in 0..hd {
                    c[l][k] = sc.c[k];
                    h[l][k] = sc.o[k] * sc.tanh_c[k];
                }
                u.clone_from(&h[l]);
            }
            self.top_h[t].clone_from(&u);
            let mut y = [0.0; IO];
            for (j, yj) in y.iter_mut().enumerate() {
                let w = &self.params[self.w_out + j * hd..self.w_out + (j + 1) * hd];
                let a = self.params[self.b_out + j]
                    + w.iter().zip(u.iter()).map(|(a, b)| a * b).sum::<f64>();
                *yj = a.tanh();
            }
            self.outputs[t] = y;
            x = y.to_vec();
        }
        &self.outputs
    }

    fn backward(&mut self, d_outputs: &[Velocity], grad: &mut [f64]) {
        let hd = self.hidden;
        let nl = self.layers.len();
        grad.iter_mut().for_each(|g| *g = 0.0);
        let mut dh_next = vec![vec![0.0; hd]; nl];
        let mut dc_next = vec![vec![0.0; hd]; nl];
        // Gradient reaching step t's input, i.e. step t-1's output.
        let mut dx_in = [0.0; IO];
        let mut dz = vec![0.0; 4 * hd];
        for t in (0..self.horizon).rev() {
            let y = self.outputs[t];
            let mut da = [0.0; IO];
            for j in 0..IO {
                let dy = d_outputs.get(t).map_or(0.0, |d| d[j]) + dx_in[j];
                da[j] = dy * (1.0 - y[j] * y[j]);
            }
            let mut dh_top = vec![0.0; hd];
            for (j, daj) in da.iter().enumerate() {
                grad[self.b_out + j] += daj;
                for k in 0..hd {
                    grad[self.w_out + j * hd + k] += daj * self.top_h[t][k];
                    dh_top[k] += daj * self.params[self.w_out + j * hd + k];
                }
            }
            let mut dh_from_above = dh_top;
            for l in (0..nl).rev() {
                let lay = &self.layers[l];
                let width = lay.input + hd;
                let sc = &self.cache[t][l];
                for k in 0..hd {
                    let dh = dh_from_above[k] + dh_next[l][k];
                    let dc = dh * sc.o[k] * (1.0 - sc.tanh_c[k] * sc.tanh_c[k]) + dc_next[l][k];
                    let d_o = dh * sc.tanh_c[k];
                    let d_i = dc * sc.g[k];
                    let d_g = dc * sc.i[k];
                    let d_f = dc * sc.c_prev[k];
                    dc_next[l][k] = dc * sc.f[k];
                    dz[k] = d_i * sc.i[k] * (1.0 - sc.i[k]);
                    dz[hd + k] = d_f * sc.f[k] * (1.0 - sc.f[k]);
                    dz[2 * hd + k] = d_g * (1.0 - sc.g[k] * sc.g[k]);
                    dz[3 * hd + k] = d_o * sc.o[k] * (1.0 - sc.o[k]);
                }
                let mut dconcat = vec![0.0; width];
                for (row, dzr) in dz.iter().enumerate() {
                    grad[lay.b + row] += dzr;
                    let base = lay.w + row * width;
                    for col in 0..width {
                        grad[base + col] += dzr * sc.concat[col];
                        dconcat[col] += dzr * self.params[base + col];
                    }
                }
                dh_next[l].copy_from_slice(&dconcat[lay.input..]);
                dh_from_above = dconcat[..lay.input].to_vec();
            }
            // Layer 0's input at step t is step t-1's output.
            dx_in = [0.0; IO];
            if t > 0 {
                dx_in.copy_from_slice(&dh_from_above[..IO]);
            }
        }
    }
}

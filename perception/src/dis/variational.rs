//! Variational flow refinement (brightness + gradient constancy, robust
//! smoothness), solved for a flow increment by red-black SOR.
//!
//! Each colour phase reads only the other colour's values, so the result is
//! the same whatever the thread count.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::sor::{DataTerms, Layout, System, sor_phase};
use crate::pyramid::{FlowImage, GreyImage, Level, ROWS_PER_CHUNK, Tap};

/// The variational refinement: the weights of its energy, its solver and
/// the levels it runs at ([`DisConfig::variational`]).
///
/// [`DisConfig::variational`]: crate::DisConfig::variational
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VariationalParams {
    /// Smoothness weight. Default 10.
    pub alpha: f32,
    /// Gradient-constancy weight. Default 10.
    pub gamma: f32,
    /// Brightness-constancy weight. Default 5.
    pub delta: f32,
    /// Linearisations per level on cold calls (the robust weights are
    /// recomputed for each). Default 2.
    pub outer_iterations: usize,
    /// Linearisations per level on warm-started calls, whose prior is
    /// already close. Default 1.
    pub warm_outer_iterations: usize,
    /// Red-black SOR sweeps per linearisation. Default 5.
    pub inner_iterations: usize,
    /// SOR over-relaxation factor, in (0, 2). Default 1.6.
    pub sor_omega: f32,
    /// Finest level it runs at on cold calls (0 = full resolution; level 1
    /// on large-motion calls, see
    /// [`DisConfig::full_resolution_max_motion_px`]). Below the finer of
    /// this and [`PatchParams::finest_level`] the flow is upsampled
    /// bilinearly. Default 0.
    ///
    /// [`DisConfig::full_resolution_max_motion_px`]: crate::DisConfig::full_resolution_max_motion_px
    /// [`PatchParams::finest_level`]: crate::PatchParams::finest_level
    pub finest_level: usize,
    /// Finest level it runs at on warm-started calls. Default 1 (half
    /// resolution keeps servoing steps cheap).
    pub warm_finest_level: usize,
    /// On large-motion cold calls with an epipolar geometry, it runs only at
    /// levels at or below this; `None`: no cap. Default `Some(0)`, which
    /// with those calls' finest level 1 leaves them no variational step.
    pub large_motion_coarsest_level: Option<usize>,
}

impl Default for VariationalParams {
    fn default() -> Self {
        VariationalParams {
            alpha: 10.0,
            gamma: 10.0,
            delta: 5.0,
            outer_iterations: 2,
            warm_outer_iterations: 1,
            inner_iterations: 5,
            sor_omega: 1.6,
            finest_level: 0,
            warm_finest_level: 1,
            large_motion_coarsest_level: Some(0),
        }
    }
}

/// Epsilon of the robust penalty `sqrt(s^2 + eps^2)`, data terms (grey levels).
const DATA_EPS: f32 = 1.0;
/// Epsilon of the robust penalty on the flow gradient (px per px).
const SMOOTH_EPS: f32 = 0.01;
/// Normalisation floor of the data terms, squared (grey levels per px, squared):
/// keeps flat regions from amplifying noise.
const NORM_FLOOR_SQ: f32 = 4.0;

/// Second derivatives of an image, from its gradients.
pub(crate) struct Hessians {
    pub xx: GreyImage,
    pub xy: GreyImage,
    pub yy: GreyImage,
}

impl Hessians {
    pub(crate) fn of(level: &Level) -> Hessians {
        let gx = level.grad.x.gradients();
        let gy = level.grad.y.gradients();
        // Average the two estimates of the mixed derivative.
        let xy = GreyImage {
            width: gx.y.width,
            height: gx.y.height,
            data: gx
                .y
                .data
                .iter()
                .zip(gy.x.data.iter())
                .map(|(a, b)| 0.5 * (a + b))
                .collect(),
        };
        Hessians {
            xx: gx.x,
            xy,
            yy: gy.y,
        }
    }
}

/// Warped values needed to linearise the data term at one pixel.
#[derive(Clone, Copy, Default)]
struct Linearisation {
    ix: f32,
    iy: f32,
    it: f32,
    ixx: f32,
    ixy: f32,
    iyy: f32,
    ixt: f32,
    iyt: f32,
}

/// Refine `flow` in place on one pyramid level, with `outer_iterations`
/// linearisations.
pub(crate) fn refine(
    a: &Level,
    b: &Level,
    b_hess: &Hessians,
    flow: &mut FlowImage,
    params: &VariationalParams,
    outer_iterations: usize,
) {
    let (w, h) = (flow.width(), flow.height());
    if w < 2 || h < 2 || outer_iterations == 0 {
        return;
    }
    let n = w * h;
    // The solver's arrays are in its parity-split order (sor.rs); the
    // per-pixel data terms do not care which order the pixels come in.
    let layout = Layout::new(w, h);
    // Linearise around the current flow.
    let mut lin = vec![Linearisation::default(); n];
    lin.par_chunks_mut(w * ROWS_PER_CHUNK)
        .enumerate()
        .for_each(|(c, out)| {
            for (ry, row) in out.chunks_mut(w).enumerate() {
                let y = c * ROWS_PER_CHUNK + ry;
                // Written in the solver's order (sor.rs).
                for (j, l) in row.iter_mut().enumerate() {
                    let x = layout.column(j);
                    let i = y * w + x;
                    let sx = x as f32 + flow.u.data[i];
                    let sy = y as f32 + flow.v.data[i];
                    let tap = Tap::new(w, h, sx, sy);
                    let bx = tap.apply(&b.grad.x);
                    let by = tap.apply(&b.grad.y);
                    // Average the gradients of both images (symmetric linearisation).
                    *l = Linearisation {
                        ix: 0.5 * (bx + a.grad.x.data[i]),
                        iy: 0.5 * (by + a.grad.y.data[i]),
                        it: tap.apply(&b.image) - a.image.data[i],
                        ixx: tap.apply(&b_hess.xx),
                        ixy: tap.apply(&b_hess.xy),
                        iyy: tap.apply(&b_hess.yy),
                        ixt: bx - a.grad.x.data[i],
                        iyt: by - a.grad.y.data[i],
                    };
                }
            }
        });

    let (fu, fv) = (layout.split(&flow.u.data), layout.split(&flow.v.data));
    let mut du = vec![0.0f32; n];
    let mut dv = vec![0.0f32; n];
    let mut data = DataTerms::zeros(n);
    // Smoothness weights of the edges to the right and below each pixel.
    let mut wx = vec![0.0f32; n];
    let mut wy = vec![0.0f32; n];
    for _ in 0..outer_iterations {
        robust_data_terms(&lin, &du, &dv, params, &mut data, w);
        let (du_rows, dv_rows) = (layout.merge(&du), layout.merge(&dv));
        smoothness_weights(flow, &du_rows, &dv_rows, &mut wx, &mut wy, w, h);
        let (wx_split, wy_split) = (layout.split(&wx), layout.split(&wy));
        let system = System {
            layout,
            fu: &fu,
            fv: &fv,
            data: &data,
            wx: &wx_split,
            wy: &wy_split,
            alpha: params.alpha,
            omega: params.sor_omega,
        };
        for _ in 0..params.inner_iterations {
            for colour in 0..2 {
                sor_phase(&system, &mut du, &mut dv, colour);
            }
        }
    }
    let (du, dv) = (layout.merge(&du), layout.merge(&dv));
    flow.u
        .data
        .par_iter_mut()
        .zip(du.par_iter())
        .for_each(|(u, d)| *u += d);
    flow.v
        .data
        .par_iter_mut()
        .zip(dv.par_iter())
        .for_each(|(v, d)| *v += d);
}

fn robust_data_terms(
    lin: &[Linearisation],
    du: &[f32],
    dv: &[f32],
    params: &VariationalParams,
    data: &mut DataTerms,
    w: usize,
) {
    let chunk = w * ROWS_PER_CHUNK;
    let DataTerms {
        a11,
        a12,
        a22,
        b1,
        b2,
    } = data;
    a11.par_chunks_mut(chunk)
        .zip(a12.par_chunks_mut(chunk))
        .zip(a22.par_chunks_mut(chunk))
        .zip(b1.par_chunks_mut(chunk))
        .zip(b2.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(c, ((((o11, o12), o22), ob1), ob2))| {
            let base = c * chunk;
            for k in 0..o11.len() {
                let i = base + k;
                let l = &lin[i];
                let (u, v) = (du[i], dv[i]);
                // Brightness constancy, normalised by the gradient magnitude.
                let norm_i = params.delta / (l.ix * l.ix + l.iy * l.iy + NORM_FLOOR_SQ);
                let ri = l.it + l.ix * u + l.iy * v;
                let psi_i = norm_i / (ri * ri * norm_i + DATA_EPS * DATA_EPS).sqrt();
                // Gradient constancy, normalised by the Hessian magnitude.
                let norm_gx = params.gamma / (l.ixx * l.ixx + l.ixy * l.ixy + NORM_FLOOR_SQ);
                let norm_gy = params.gamma / (l.ixy * l.ixy + l.iyy * l.iyy + NORM_FLOOR_SQ);
                let rgx = l.ixt + l.ixx * u + l.ixy * v;
                let rgy = l.iyt + l.ixy * u + l.iyy * v;
                let psi_g =
                    1.0 / (rgx * rgx * norm_gx + rgy * rgy * norm_gy + DATA_EPS * DATA_EPS).sqrt();
                let gx = psi_g * norm_gx;
                let gy = psi_g * norm_gy;
                o11[k] = psi_i * l.ix * l.ix + gx * l.ixx * l.ixx + gy * l.ixy * l.ixy;
                o12[k] = psi_i * l.ix * l.iy + gx * l.ixx * l.ixy + gy * l.ixy * l.iyy;
                o22[k] = psi_i * l.iy * l.iy + gx * l.ixy * l.ixy + gy * l.iyy * l.iyy;
                ob1[k] = psi_i * l.ix * l.it + gx * l.ixx * l.ixt + gy * l.ixy * l.iyt;
                ob2[k] = psi_i * l.iy * l.it + gx * l.ixy * l.ixt + gy * l.iyy * l.iyt;
            }
        });
}

fn smoothness_weights(
    flow: &FlowImage,
    du: &[f32],
    dv: &[f32],
    wx: &mut [f32],
    wy: &mut [f32],
    w: usize,
    h: usize,
) {
    // Robust weight per pixel from forward differences of the total flow,
    // row by row (a division per pixel to recover (x, y) cost as much as
    // the weight itself).
    let total = |i: usize| (flow.u.data[i] + du[i], flow.v.data[i] + dv[i]);
    let mut psi = vec![0.0f32; w * h];
    psi.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, p) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let (u, v) = total(i);
            let (ux, vx) = if x + 1 < w {
                let (un, vn) = total(i + 1);
                (un - u, vn - v)
            } else {
                (0.0, 0.0)
            };
            let (uy, vy) = if y + 1 < h {
                let (un, vn) = total(i + w);
                (un - u, vn - v)
            } else {
                (0.0, 0.0)
            };
            *p = 1.0 / (ux * ux + vx * vx + uy * uy + vy * vy + SMOOTH_EPS * SMOOTH_EPS).sqrt();
        }
    });
    wx.par_chunks_mut(w)
        .zip(wy.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (ex, ey))| {
            let i0 = y * w;
            for x in 0..w {
                let i = i0 + x;
                ex[x] = if x + 1 < w {
                    0.5 * (psi[i] + psi[i + 1])
                } else {
                    0.0
                };
                ey[x] = if y + 1 < h {
                    0.5 * (psi[i] + psi[i + w])
                } else {
                    0.0
                };
            }
        });
}

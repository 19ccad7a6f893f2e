//! Temporal fusion of flow depth: a per-pixel Kalman filter on inverse depth.
//!
//! One frame's flow depth triangulates over the motion of one control
//! period, a few millimetres: a 0.3 px flow error is then a 50% depth error
//! at 2 m. Filtering inverse depth over frames (as in the probabilistic depth
//! filters of SVO and LSD-SLAM, Engel et al., ICCV 2013) gives a baseline of
//! many periods at the cost of one warp per frame.
//!
//! Per pixel `x` of frame t, with the flow `F(I_t, I_{t-1})` and the motion
//! `u = -v dt` from frame t back to t-1:
//!
//! - **predict**: the estimate of frame t-1 at the pixel the flow points to,
//!   `x + F(x)` (nearest pixel, so that depth edges are not blurred), moved
//!   into frame t: `Z_t = Z_{t-1} (1 + u_wx y' - u_wy x') + u_z` with
//!   `(x', y')` the normalized coordinates in frame t-1. Its variance is
//!   divided by [`DepthConfig::fusion_retention`] (the information a frame
//!   keeps per period);
//! - **measure**: `rho = a.r / a.a` as in [`crate::depth::flow_depth`], with
//!   variance `sigma_f^2 / a.a`, `sigma_f` = [`DepthConfig::flow_noise_px`];
//! - **update**: the variance-weighted mean of the two; when they differ by
//!   more than three standard deviations (an occlusion, a moved edge) the
//!   measurement replaces the prediction.
//!
//! Inverse depths are clamped to `[1/max_depth_m, 1/min_depth_m]`.

use mpcvs_env::{FlowField, Intrinsics, Twist};

use crate::PerceptionError;
use crate::depth::{DepthConfig, DepthEstimate};

/// Measurement and prediction disagreeing by more than this many standard
/// deviations start the pixel afresh from the measurement.
const GATE_SIGMAS: f64 = 3.0;

/// The filter's constants for one step: the motion back to frame t-1
/// (`u = -v dt`) and the configuration's numbers.
struct StepModel {
    u_lin: [f64; 3],
    u_ang: [f64; 3],
    fx: f64,
    fy: f64,
    nominal_rho: f64,
    min_parallax_px: f64,
    /// Some pixel sees enough parallax.
    any_parallax: bool,
    noise_var: f64,
    retention: f64,
    rho_min: f64,
    rho_max: f64,
}

/// The parts of the measurement model that depend on the column alone, one
/// array per term, evaluated as the per-pixel formula would (same
/// operations, same order), so hoisting them changes no bit.
struct ColumnTerms {
    /// Normalised `x`.
    x: Vec<f64>,
    /// `fx (-u_x + x u_z)`.
    ax: Vec<f64>,
    /// `(1 + x^2) u_wy`.
    bx_wy: Vec<f64>,
    /// `x u_wz`.
    by_wz: Vec<f64>,
}

/// The parts of the measurement model that depend on the row alone.
struct RowTerms {
    /// Normalised `y`.
    y: f64,
    /// `fy (-u_y + y u_z)`.
    ay: f64,
    /// `y u_wz`.
    bx_wz: f64,
    /// `(1 + y^2) u_wx`.
    by_wx: f64,
}

/// One row of the filter's per-pixel inputs and results, all `f64` (flags
/// as 0 or 1), so that the arithmetic runs in vector lanes.
struct RowLanes {
    /// The flow to frame t-1 is valid (1) or not (0).
    flow_ok: Vec<f64>,
    /// The flow to frame t-1 (px).
    flow_u: Vec<f64>,
    flow_v: Vec<f64>,
    /// Frame t-1 has a usable estimate where the flow points (1) or not.
    look_ok: Vec<f64>,
    /// That estimate's inverse depth and variance, and the normalised
    /// coordinates of its pixel.
    look_rho: Vec<f64>,
    look_var: Vec<f64>,
    look_x: Vec<f64>,
    look_y: Vec<f64>,
    /// Results: the fused inverse depth and variance, and whether there is
    /// one (1) or the pixel keeps what it had (0).
    rho: Vec<f64>,
    var: Vec<f64>,
    has: Vec<f64>,
}

impl RowLanes {
    fn new(w: usize) -> Self {
        let v = |x: f64| vec![x; w];
        RowLanes {
            flow_ok: v(0.0),
            flow_u: v(0.0),
            flow_v: v(0.0),
            look_ok: v(0.0),
            look_rho: v(1.0),
            look_var: v(0.0),
            look_x: v(0.0),
            look_y: v(0.0),
            rho: v(0.0),
            var: v(0.0),
            has: v(0.0),
        }
    }
}

crate::simd::wide_on_avx2! {
    /// Predict, measure and fuse every pixel of one row (see the module
    /// docs). Every candidate value is computed and the result selected,
    /// with the operations of the per-pixel formulas in their order, so the
    /// loop runs in lanes and gives the bits of evaluating only the branch
    /// taken.
    fn fuse_row(m: &StepModel, row: &RowTerms, c: &ColumnTerms, l: &mut RowLanes) {
        let (u_lin, u_ang) = (m.u_lin, m.u_ang);
        let n = l.rho.len();
        // Every input a slice of the row's length, bound before the loop:
        // no bounds checks and no reloads, which keep a loop out of lanes.
        let (out_rho, out_var, out_has) = (&mut l.rho[..n], &mut l.var[..n], &mut l.has[..n]);
        let (flow_ok, flow_u, flow_v) = (&l.flow_ok[..n], &l.flow_u[..n], &l.flow_v[..n]);
        let (look_ok, look_rho, look_var) = (&l.look_ok[..n], &l.look_rho[..n], &l.look_var[..n]);
        let (look_x, look_y) = (&l.look_x[..n], &l.look_y[..n]);
        let (cx, c_ax, c_bx_wy, c_by_wz) = (&c.x[..n], &c.ax[..n], &c.bx_wy[..n], &c.by_wz[..n]);
        for i in 0..n {
            // Prediction from frame t-1, moved into frame t.
            let zf = (1.0 + u_ang[0] * look_y[i] - u_ang[1] * look_x[i]) / look_rho[i] + u_lin[2];
            let z = if look_ok[i] > 0.5 { zf } else { 0.0 };
            let has_p = z > 0.0;
            let (rp, vp) = (1.0 / z, look_var[i] / m.retention);
            // This frame's measurement.
            let (ax, ay) = (c_ax[i], row.ay);
            let aa = ax * ax + ay * ay;
            let observable =
                m.any_parallax && aa.sqrt() * m.nominal_rho >= m.min_parallax_px;
            let has_m = flow_ok[i] > 0.5 && observable;
            let xy = cx[i] * row.y;
            let bx = m.fx * (xy * u_ang[0] - c_bx_wy[i] + row.bx_wz);
            let by = m.fy * (row.by_wx - xy * u_ang[1] - c_by_wz[i]);
            let (rx, ry) = (flow_u[i] - bx, flow_v[i] - by);
            let (rm, vm) = ((ax * rx + ay * ry) / aa, m.noise_var / aa);
            // The update; a measurement far from the prediction replaces it.
            let d = rm - rp;
            let gated = d * d > GATE_SIGMAS * GATE_SIGMAS * (vp + vm);
            let blend_rho = (rp * vm + rm * vp) / (vp + vm);
            let blend_var = vp * vm / (vp + vm);
            let blend = has_p && has_m && !gated;
            let rho = if blend { blend_rho } else if has_m { rm } else { rp };
            let var = if blend { blend_var } else if has_m { vm } else { vp };
            // `f64::clamp`, without its assertion (the bounds are validated).
            let rho = if rho < m.rho_min { m.rho_min } else { rho };
            out_rho[i] = if rho > m.rho_max { m.rho_max } else { rho };
            out_var[i] = var;
            out_has[i] = if has_p || has_m { 1.0 } else { 0.0 };
        }
    }
}

/// The pixel index nearest to the coordinate `c` (rounded half away from
/// zero, as `f32::round`) when it lies in `0..len`; `None` otherwise and
/// for NaN. Without the libm call `round` makes on baseline x86-64.
#[inline]
fn nearest_index(c: f32, len: usize) -> Option<usize> {
    // Below -0.5 rounds to -1 or less; at or beyond `len` to `len` or more.
    if !(c > -0.5 && c < len as f32) {
        return None;
    }
    // |c| < len, far below 2^23: truncation is exact and so is `c - t`.
    let t = c as i32;
    let i = t + i32::from(c - t as f32 >= 0.5);
    usize::try_from(i).ok().filter(|&i| i < len)
}

/// A fused inverse-depth map and its per-pixel variance.
#[derive(Clone, Debug, PartialEq)]
pub struct FusedDepth {
    /// The estimate (1/m), valid where any frame observed the pixel.
    pub estimate: DepthEstimate,
    /// Variance of the inverse depth per pixel (1/m^2); infinite where invalid.
    pub variance_per_m2: Vec<f32>,
}

/// One filter step (see the module docs): fuse the flow depth of
/// `flow_to_previous` and `executed` (flown for `dt_s`) with `previous`, the
/// filter's estimate at frame t-1.
pub fn fuse_flow_depth(
    flow_to_previous: &FlowField,
    executed: &Twist,
    dt_s: f64,
    k: &Intrinsics,
    config: &DepthConfig,
    previous: Option<&FusedDepth>,
) -> Result<FusedDepth, PerceptionError> {
    let n = k.pixel_count();
    if flow_to_previous.flow_px.len() != n || flow_to_previous.valid.len() != n {
        return Err(PerceptionError::Input(format!(
            "flow of {} pixels for a {}x{} camera",
            flow_to_previous.flow_px.len(),
            k.width,
            k.height
        )));
    }
    if !(executed.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
        return Err(PerceptionError::Input(
            "non-finite executed twist or dt".into(),
        ));
    }
    let previous = previous.filter(|p| {
        p.estimate.inverse_depth_per_m.len() == n
            && p.estimate.valid.len() == n
            && p.variance_per_m2.len() == n
    });
    let u_lin = -executed.linear_mps * dt_s;
    let u_ang = -executed.angular_radps * dt_s;
    let nominal_rho = 1.0 / config.constant_depth_m;
    let max_parallax_px = (k.fx.max(k.fy)) * u_lin.norm() * 2.0 * nominal_rho;
    let any_parallax = max_parallax_px >= config.min_parallax_px;
    if !any_parallax && previous.is_none() {
        return Ok(FusedDepth {
            estimate: DepthEstimate {
                fallback: true,
                ..DepthEstimate::constant(k, config.constant_depth_m)
            },
            variance_per_m2: vec![f32::INFINITY; n],
        });
    }
    let model = StepModel {
        u_lin: [u_lin.x, u_lin.y, u_lin.z],
        u_ang: [u_ang.x, u_ang.y, u_ang.z],
        fx: k.fx,
        fy: k.fy,
        nominal_rho,
        min_parallax_px: config.min_parallax_px,
        any_parallax,
        noise_var: config.flow_noise_px * config.flow_noise_px,
        retention: config.fusion_retention,
        rho_min: 1.0 / config.max_depth_m,
        rho_max: 1.0 / config.min_depth_m,
    };
    let (w, h) = (k.width as usize, k.height as usize);
    let mut inv = vec![0.0f32; n];
    let mut var = vec![f32::INFINITY; n];
    let mut valid = vec![false; n];
    // Normalized coordinates per column and row: no division per pixel.
    let xs: Vec<f64> = (0..w).map(|i| k.normalized_from_pixel(i, 0).0).collect();
    let ys: Vec<f64> = (0..h).map(|j| k.normalized_from_pixel(0, j).1).collect();
    let columns = ColumnTerms {
        ax: xs
            .iter()
            .map(|&x| k.fx * (-u_lin.x + x * u_lin.z))
            .collect(),
        bx_wy: xs.iter().map(|&x| (1.0 + x * x) * u_ang.y).collect(),
        by_wz: xs.iter().map(|&x| x * u_ang.z).collect(),
        x: xs,
    };
    let mut lanes = RowLanes::new(w);
    let predict = previous.filter(|_| model.retention > 0.0);
    for (py, &y) in ys.iter().enumerate() {
        let span = py * w..(py + 1) * w;
        let flow = &flow_to_previous.flow_px[span.clone()];
        let flow_ok = &flow_to_previous.valid[span.clone()];
        // What the prediction reads from frame t-1 (a gather: the one part
        // that stays scalar).
        for (px, (f, &ok)) in flow.iter().zip(flow_ok).enumerate() {
            lanes.flow_ok[px] = if ok { 1.0 } else { 0.0 };
            lanes.flow_u[px] = f64::from(f[0]);
            lanes.flow_v[px] = f64::from(f[1]);
            lanes.look_ok[px] = 0.0;
            let Some(p) = predict.filter(|_| ok) else {
                continue;
            };
            let (Some(sx), Some(sy)) = (
                nearest_index(px as f32 + f[0], w),
                nearest_index(py as f32 + f[1], h),
            ) else {
                continue;
            };
            let j = sy * w + sx;
            let rho = f64::from(p.estimate.inverse_depth_per_m[j]);
            let v = f64::from(p.variance_per_m2[j]);
            if p.estimate.valid[j] && rho > 0.0 && v.is_finite() {
                lanes.look_ok[px] = 1.0;
                lanes.look_rho[px] = rho;
                lanes.look_var[px] = v;
                lanes.look_x[px] = columns.x[sx];
                lanes.look_y[px] = ys[sy];
            }
        }
        let row = RowTerms {
            y,
            ay: k.fy * (-u_lin.y + y * u_lin.z),
            bx_wz: y * u_ang.z,
            by_wx: (1.0 + y * y) * u_ang.x,
        };
        fuse_row(&model, &row, &columns, &mut lanes);
        let out = inv[span.clone()]
            .iter_mut()
            .zip(&mut var[span.clone()])
            .zip(&mut valid[span.clone()]);
        for (px, ((inv, var), valid)) in out.enumerate() {
            let idx = py * w + px;
            if lanes.has[px] > 0.5 {
                *inv = lanes.rho[px] as f32;
                *var = lanes.var[px] as f32;
                *valid = true;
            } else if let Some(p) = previous {
                // Neither: keep what this pixel had, as one frame's flow depth does.
                *inv = p.estimate.inverse_depth_per_m[idx];
                *var = p.variance_per_m2[idx];
                *valid = p.estimate.valid[idx];
            }
        }
    }
    Ok(FusedDepth {
        estimate: DepthEstimate {
            inverse_depth_per_m: inv,
            valid,
            fallback: !any_parallax,
        },
        variance_per_m2: var,
    })
}

#[cfg(test)]
mod tests {
    use super::nearest_index;

    /// The reference: round, then keep what lies in `0..len`.
    fn by_round(c: f32, len: usize) -> Option<usize> {
        let r = c.round();
        (r >= 0.0 && (r as usize) < len).then_some(r as usize)
    }

    #[test]
    fn nearest_index_agrees_with_round() {
        let len = 256;
        let mut cases = vec![
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -0.5,
            -0.0,
            0.49999997,
            0.5,
            255.49998,
            255.5,
            256.0,
            1e30,
            -1e30,
        ];
        // Every half and its neighbours over the range and beyond it.
        for k in -4..=(2 * len as i32 + 4) {
            let c = k as f32 * 0.5;
            cases.extend([c, c.next_down(), c.next_up()]);
        }
        for c in cases {
            assert_eq!(nearest_index(c, len), by_round(c, len), "at {c}");
        }
    }
}

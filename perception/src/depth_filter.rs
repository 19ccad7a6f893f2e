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

/// The parts of the measurement model that depend on the column alone.
struct ColumnTerms {
    /// `fx (-u_x + x u_z)`.
    ax: f64,
    /// `(1 + x^2) u_wy`.
    bx_wy: f64,
    /// `x u_wz`.
    by_wz: f64,
}

/// The parts of the measurement model that depend on the row alone.
struct RowTerms {
    /// `fy (-u_y + y u_z)`.
    ay: f64,
    /// `y u_wz`.
    bx_wz: f64,
    /// `(1 + y^2) u_wx`.
    by_wx: f64,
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
    let (rho_min, rho_max) = (1.0 / config.max_depth_m, 1.0 / config.min_depth_m);
    let noise_var = config.flow_noise_px * config.flow_noise_px;
    let retention = config.fusion_retention;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut inv = vec![0.0f32; n];
    let mut var = vec![f32::INFINITY; n];
    let mut valid = vec![false; n];
    // Normalized coordinates per column and row: no division per pixel.
    let xs: Vec<f64> = (0..w).map(|i| k.normalized_from_pixel(i, 0).0).collect();
    let ys: Vec<f64> = (0..h).map(|j| k.normalized_from_pixel(0, j).1).collect();
    // The terms of the measurement that depend on the column or the row
    // alone, each evaluated as the per-pixel formula would (same operations,
    // same order), so hoisting them changes no bit.
    let columns: Vec<ColumnTerms> = xs
        .iter()
        .map(|&x| ColumnTerms {
            ax: k.fx * (-u_lin.x + x * u_lin.z),
            bx_wy: (1.0 + x * x) * u_ang.y,
            by_wz: x * u_ang.z,
        })
        .collect();
    let rows: Vec<RowTerms> = ys
        .iter()
        .map(|&y| RowTerms {
            ay: k.fy * (-u_lin.y + y * u_lin.z),
            bx_wz: y * u_ang.z,
            by_wx: (1.0 + y * y) * u_ang.x,
        })
        .collect();
    for (py, (&y, row)) in ys.iter().zip(&rows).enumerate() {
        for (px, (&x, col)) in xs.iter().zip(&columns).enumerate() {
            let idx = py * w + px;
            let flow_ok = flow_to_previous.valid[idx];
            let f = flow_to_previous.flow_px[idx];
            // Prediction from frame t-1, moved into frame t.
            let predicted = match previous {
                Some(p) if flow_ok && retention > 0.0 => {
                    match (
                        nearest_index(px as f32 + f[0], w),
                        nearest_index(py as f32 + f[1], h),
                    ) {
                        (Some(sx), Some(sy)) => {
                            let j = sy * w + sx;
                            let rho = f64::from(p.estimate.inverse_depth_per_m[j]);
                            let v = f64::from(p.variance_per_m2[j]);
                            let z = if p.estimate.valid[j] && rho > 0.0 && v.is_finite() {
                                (1.0 + u_ang.x * ys[sy] - u_ang.y * xs[sx]) / rho + u_lin.z
                            } else {
                                0.0
                            };
                            (z > 0.0).then(|| (1.0 / z, v / retention))
                        }
                        _ => None,
                    }
                }
                _ => None,
            };
            // This frame's measurement.
            let (ax, ay) = (col.ax, row.ay);
            let aa = ax * ax + ay * ay;
            let observable = any_parallax && aa.sqrt() * nominal_rho >= config.min_parallax_px;
            let measured = (flow_ok && observable).then(|| {
                let xy = x * y;
                let bx = k.fx * (xy * u_ang.x - col.bx_wy + row.bx_wz);
                let by = k.fy * (row.by_wx - xy * u_ang.y - col.by_wz);
                let (rx, ry) = (f64::from(f[0]) - bx, f64::from(f[1]) - by);
                ((ax * rx + ay * ry) / aa, noise_var / aa)
            });
            let fused = match (predicted, measured) {
                (Some((rp, vp)), Some((rm, vm))) => {
                    let d = rm - rp;
                    if d * d > GATE_SIGMAS * GATE_SIGMAS * (vp + vm) {
                        Some((rm, vm))
                    } else {
                        Some(((rp * vm + rm * vp) / (vp + vm), vp * vm / (vp + vm)))
                    }
                }
                (p, m) => m.or(p),
            };
            match (fused, previous) {
                (Some((rho, v)), _) => {
                    inv[idx] = rho.clamp(rho_min, rho_max) as f32;
                    var[idx] = v as f32;
                    valid[idx] = true;
                }
                // Neither: keep what this pixel had, as one frame's flow depth does.
                (None, Some(p)) => {
                    inv[idx] = p.estimate.inverse_depth_per_m[idx];
                    var[idx] = p.variance_per_m2[idx];
                    valid[idx] = p.estimate.valid[idx];
                }
                (None, None) => {}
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

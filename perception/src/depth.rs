//! Depth sources: where an agent's interaction matrix gets its depth from.
//!
//! - `exact`: the renderer's depth (privileged, an oracle).
//! - `flow-depth`: per-pixel least squares for the inverse depth from the flow
//!   `F(I_t, I_{t-1})` and the twist executed between the two frames. With
//!   `u = -v dt` (the motion from frame t back to t-1), the model is
//!   `F = rho * A(x, y) u_lin + B(x, y) u_ang`, so `rho = a.r / a.a` with
//!   `a = A u_lin` and `r = F - B u_ang`. Estimates are clamped to
//!   `[1/max_depth_m, 1/min_depth_m]`. Where the translation is too small to
//!   observe (parallax `|a| rho` under [`DepthConfig::min_parallax_px`] at the
//!   nominal depth) the previous estimate is kept, or the constant depth if
//!   there is none: [`DepthEstimate::fallback`] says so. The servo loop
//!   fuses these per-frame estimates over time ([`crate::depth_filter`]).
//! - `heuristic`: the original code's `1/Z = |F(I_t, I_{t-1})|` (pixels), for
//!   fidelity comparisons only.
//! - `constant`: `Z = constant_depth_m` everywhere.

use mpcvs_env::{FlowField, Intrinsics, Twist};
use serde::{Deserialize, Serialize};

use crate::PerceptionError;

/// Which depth an agent uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthKind {
    /// The renderer's depth (privileged, an oracle).
    Exact,
    /// Least-squares inverse depth from the flow to the previous frame and
    /// the executed twist.
    FlowDepth,
    /// The original code's `1/Z = |F(I_t, I_{t-1})|` (pixels).
    Heuristic,
    /// `Z = constant_depth_m` everywhere.
    Constant,
}

impl DepthKind {
    /// The kind named `name` (`exact`, `flow-depth`, `heuristic`,
    /// `constant`).
    pub fn parse(name: &str) -> Result<Self, PerceptionError> {
        match name {
            "exact" => Ok(DepthKind::Exact),
            "flow-depth" => Ok(DepthKind::FlowDepth),
            "heuristic" => Ok(DepthKind::Heuristic),
            "constant" => Ok(DepthKind::Constant),
            other => Err(PerceptionError::Config {
                field: "depth".into(),
                message: format!(
                    "unknown depth source `{other}`; expected exact, flow-depth, heuristic or constant"
                ),
            }),
        }
    }
}

/// The fusion retention chosen on the image-only training episodes for
/// `cem-mpc` and `mpc-lstm` among 0, 0.5 and 0.9 (docs/tuning.md).
pub const TUNED_FUSION_RETENTION: f64 = 0.9;

/// Settings of the depth sources.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepthConfig {
    /// The depth source. Default `flow-depth`.
    pub kind: DepthKind,
    /// Depth used by `constant`, and by `flow-depth` before it has motion
    /// (m). Default 2.
    pub constant_depth_m: f64,
    /// Nearest depth `flow-depth` reports (m). Default 0.2.
    pub min_depth_m: f64,
    /// Farthest depth `flow-depth` reports (m). Default 15.
    pub max_depth_m: f64,
    /// Below this parallax (pixels, at `constant_depth_m`) a pixel's depth is
    /// not observable from the motion. Default 0.01.
    pub min_parallax_px: f64,
    /// With `dis` flow, the pyramid level (0 = full resolution, each level
    /// halves the one below) at which the warm-started flow to the previous
    /// frame that `flow-depth` triangulates is refined; the flow is brought
    /// to full resolution from there. A coarser level is cheaper and
    /// resolves less of the parallax. Default 2 (128x96 at 512x384): half
    /// the time of level 1, the warm-started flow to the goal's level, with
    /// the same convergence on the test episodes (docs/results.md).
    pub flow_level: usize,
    /// The fraction of its information a pixel's fused inverse depth keeps
    /// from one control period to the next (`crate::depth_filter`): 0 uses
    /// each frame's flow depth alone, 1 never forgets. Default 0 (`cem-mpc`
    /// and `mpc-lstm` set [`TUNED_FUSION_RETENTION`]).
    pub fusion_retention: f64,
    /// Standard deviation of the flow to the previous frame that
    /// `flow-depth` triangulates (px): weighs frames against each other in
    /// the fusion. Default 0.5.
    pub flow_noise_px: f64,
}

impl Default for DepthConfig {
    fn default() -> Self {
        DepthConfig {
            kind: DepthKind::FlowDepth,
            constant_depth_m: 2.0,
            min_depth_m: 0.2,
            max_depth_m: 15.0,
            min_parallax_px: 0.01,
            flow_level: 2,
            fusion_retention: 0.0,
            flow_noise_px: 0.5,
        }
    }
}

impl DepthConfig {
    /// Check ranges: depths finite and positive with `min_depth_m <
    /// max_depth_m`, `min_parallax_px` finite and non-negative,
    /// `fusion_retention` in [0, 1], `flow_noise_px` finite and positive.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(self.constant_depth_m)
            && ok(self.min_depth_m)
            && ok(self.max_depth_m)
            && self.min_depth_m < self.max_depth_m
            && self.min_parallax_px.is_finite()
            && self.min_parallax_px >= 0.0)
        {
            return Err(PerceptionError::Config {
                field: "depth".into(),
                message: format!("{self:?}: depths must be finite, > 0 and min < max"),
            });
        }
        if !(0.0..=1.0).contains(&self.fusion_retention) {
            return Err(PerceptionError::Config {
                field: "depth.fusion_retention".into(),
                message: format!("{} is not in [0, 1]", self.fusion_retention),
            });
        }
        if !(self.flow_noise_px.is_finite() && self.flow_noise_px > 0.0) {
            return Err(PerceptionError::Config {
                field: "depth.flow_noise_px".into(),
                message: format!("{} is not a positive number of pixels", self.flow_noise_px),
            });
        }
        Ok(())
    }
}

/// An inverse-depth map (1/m) with validity.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthEstimate {
    /// Inverse depth per pixel (1/m), row-major; 0 where invalid.
    pub inverse_depth_per_m: Vec<f32>,
    /// Pixels whose inverse depth is known.
    pub valid: Vec<bool>,
    /// True when the estimate is a fallback (no observable translation).
    pub fallback: bool,
}

impl DepthEstimate {
    /// `Z = depth_m` everywhere.
    pub fn constant(k: &Intrinsics, depth_m: f64) -> Self {
        DepthEstimate {
            inverse_depth_per_m: vec![(1.0 / depth_m) as f32; k.pixel_count()],
            valid: vec![true; k.pixel_count()],
            fallback: false,
        }
    }

    /// From metric depth (e.g. the renderer's), invalid where depth is not > 0.
    pub fn from_depth(depth_m: &[f32], valid: &[bool]) -> Self {
        let mut inv = Vec::with_capacity(depth_m.len());
        let mut ok = Vec::with_capacity(depth_m.len());
        for (&d, &v) in depth_m.iter().zip(valid.iter()) {
            let good = v && d.is_finite() && d > 0.0;
            inv.push(if good { 1.0 / d } else { 0.0 });
            ok.push(good);
        }
        DepthEstimate {
            inverse_depth_per_m: inv,
            valid: ok,
            fallback: false,
        }
    }

    /// Metric depth, 0 where invalid.
    pub fn depth_m(&self) -> Vec<f32> {
        self.inverse_depth_per_m
            .iter()
            .zip(self.valid.iter())
            .map(|(&r, &v)| if v && r > 0.0 { 1.0 / r } else { 0.0 })
            .collect()
    }
}

/// Flow depth (see the module docs). `flow_to_previous` is `F(I_t, I_{t-1})`,
/// `executed` the twist flown between the frames for `dt_s`.
pub fn flow_depth(
    flow_to_previous: &FlowField,
    executed: &Twist,
    dt_s: f64,
    k: &Intrinsics,
    config: &DepthConfig,
    previous: Option<&DepthEstimate>,
) -> Result<DepthEstimate, PerceptionError> {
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
    let fallback = || match previous {
        Some(p) if p.inverse_depth_per_m.len() == n => DepthEstimate {
            fallback: true,
            ..p.clone()
        },
        _ => DepthEstimate {
            fallback: true,
            ..DepthEstimate::constant(k, config.constant_depth_m)
        },
    };
    // The motion from frame t back to frame t-1.
    let u_lin = -executed.linear_mps * dt_s;
    let u_ang = -executed.angular_radps * dt_s;
    let nominal_rho = 1.0 / config.constant_depth_m;
    let max_parallax_px = (k.fx.max(k.fy)) * u_lin.norm() * 2.0 * nominal_rho;
    if max_parallax_px < config.min_parallax_px {
        return Ok(fallback());
    }
    let (rho_min, rho_max) = (1.0 / config.max_depth_m, 1.0 / config.min_depth_m);
    let prev = previous.filter(|p| p.inverse_depth_per_m.len() == n);
    let w = k.width as usize;
    let mut inv = vec![0.0f32; n];
    let mut valid = vec![false; n];
    for idx in 0..n {
        let (x, y) = k.normalized_from_pixel(idx % w, idx / w);
        // Translational part per unit inverse depth, rotational part exact.
        let ax = k.fx * (-u_lin.x + x * u_lin.z);
        let ay = k.fy * (-u_lin.y + y * u_lin.z);
        let observable = (ax * ax + ay * ay).sqrt() * nominal_rho >= config.min_parallax_px;
        if !(flow_to_previous.valid[idx] && observable) {
            if let Some(p) = prev {
                inv[idx] = p.inverse_depth_per_m[idx];
                valid[idx] = p.valid[idx];
            }
            continue;
        }
        let bx = k.fx * (x * y * u_ang.x - (1.0 + x * x) * u_ang.y + y * u_ang.z);
        let by = k.fy * ((1.0 + y * y) * u_ang.x - x * y * u_ang.y - x * u_ang.z);
        let f = flow_to_previous.flow_px[idx];
        let (rx, ry) = (f64::from(f[0]) - bx, f64::from(f[1]) - by);
        let rho = (ax * rx + ay * ry) / (ax * ax + ay * ay);
        inv[idx] = rho.clamp(rho_min, rho_max) as f32;
        valid[idx] = true;
    }
    Ok(DepthEstimate {
        inverse_depth_per_m: inv,
        valid,
        fallback: false,
    })
}

/// The original code's heuristic `1/Z = |F(I_t, I_{t-1})|` (pixels).
pub fn heuristic_depth(flow_to_previous: &FlowField) -> DepthEstimate {
    let inv: Vec<f32> = flow_to_previous
        .flow_px
        .iter()
        .map(|f| (f[0] * f[0] + f[1] * f[1]).sqrt())
        .collect();
    let valid = flow_to_previous
        .valid
        .iter()
        .zip(inv.iter())
        .map(|(&v, &r)| v && r > 0.0)
        .collect();
    DepthEstimate {
        inverse_depth_per_m: inv,
        valid,
        fallback: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interaction::interaction_rows;
    use nalgebra::Vector3;

    #[test]
    fn flow_depth_inverts_the_interaction_model() {
        let k = Intrinsics::from_hfov(128, 96, 90.0).unwrap();
        let v = Twist {
            linear_mps: Vector3::new(0.2, -0.1, 0.15),
            angular_radps: Vector3::new(0.1, 0.3, -0.2),
        };
        let dt = 1.0 / 240.0;
        let w = k.width as usize;
        let depth: Vec<f64> = (0..k.pixel_count())
            .map(|i| 1.0 + (i % 7) as f64 * 0.4)
            .collect();
        let flow = FlowField {
            width: k.width,
            height: k.height,
            flow_px: (0..k.pixel_count())
                .map(|idx| {
                    let (x, y) = k.normalized_from_pixel(idx % w, idx / w);
                    let (lx, ly) = interaction_rows(x, y, 1.0 / depth[idx], k.fx, k.fy);
                    let u = [-0.2, 0.1, -0.15, -0.1, -0.3, 0.2].map(|c| c * dt);
                    let fu: f64 = (0..6).map(|a| lx[a] * u[a]).sum();
                    let fv: f64 = (0..6).map(|a| ly[a] * u[a]).sum();
                    [fu as f32, fv as f32]
                })
                .collect(),
            valid: vec![true; k.pixel_count()],
        };
        let est = flow_depth(&flow, &v, dt, &k, &DepthConfig::default(), None).unwrap();
        assert!(!est.fallback);
        let z = est.depth_m();
        let mut errs: Vec<f64> = (0..k.pixel_count())
            .filter(|&i| est.valid[i])
            .map(|i| (f64::from(z[i]) - depth[i]).abs() / depth[i])
            .collect();
        errs.sort_by(f64::total_cmp);
        assert!(errs.len() > k.pixel_count() * 9 / 10);
        assert!(
            errs[errs.len() / 2] < 1e-3,
            "median rel. error {}",
            errs[errs.len() / 2]
        );
    }

    #[test]
    fn flow_depth_falls_back_without_translation() {
        let k = Intrinsics::from_hfov(16, 12, 90.0).unwrap();
        let flow = FlowField {
            width: 16,
            height: 12,
            flow_px: vec![[0.3, 0.1]; 192],
            valid: vec![true; 192],
        };
        let pure_rotation = Twist {
            linear_mps: Vector3::zeros(),
            angular_radps: Vector3::new(0.0, 0.5, 0.0),
        };
        let cfg = DepthConfig::default();
        let est = flow_depth(&flow, &pure_rotation, 1.0 / 240.0, &k, &cfg, None).unwrap();
        assert!(est.fallback);
        assert!(
            est.depth_m()
                .iter()
                .all(|&d| (f64::from(d) - cfg.constant_depth_m).abs() < 1e-5)
        );
        let prev = DepthEstimate::constant(&k, 3.0);
        let est = flow_depth(&flow, &Twist::ZERO, 1.0 / 240.0, &k, &cfg, Some(&prev)).unwrap();
        assert!(est.fallback && (est.depth_m()[0] - 3.0).abs() < 1e-5);
        let bad = Twist::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(flow_depth(&flow, &bad, 1.0 / 240.0, &k, &cfg, None).is_err());
    }
}

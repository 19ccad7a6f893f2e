//! Dense inverse search (DIS) optical flow with a sparse-feature initialisation.
//!
//! Per pyramid level, coarse to fine: a dense grid of patches is aligned by
//! inverse-compositional Gauss-Newton (template Hessian precomputed once per
//! patch), the patch displacements are blended into a dense field with weights
//! from their photometric residual, and a variational step (brightness and
//! gradient constancy, robust smoothness) refines the field. Cold calls seed
//! the pyramid from feature matches and homographies so displacements of
//! hundreds of pixels are in reach; warm calls start from the caller's prior at
//! a fine level.

use std::time::Instant;

use mpcvs_env::{FlowField, RgbImage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::densify::{self, DensifyParams};
use super::features::{self, FeatureParams};
use super::pyramid::{
    FlowImage, GreyImage, Level, Pyramid, ROWS_PER_CHUNK, Tap, fast_floor, upsample_flow,
};
use super::variational::{self, Hessians, VariationalParams};
use super::{FlowEstimate, FlowEstimator, PerceptionError};

/// A feature match: (position in a, position in b), full-resolution px.
pub type MatchPair = ([f32; 2], [f32; 2]);

/// Images smaller than this on a side are refused.
pub const MIN_IMAGE_SIDE_PX: u32 = 16;
/// Patch Hessians whose determinant is below this (grey^4 per pixel^2, per
/// patch pixel squared) are textureless: the patch keeps its initial flow.
const MIN_HESSIAN_DET_PER_PX2: f32 = 1e-2;
/// Gauss-Newton stops when the update is below this (px of the level; the
/// variational step polishes the rest).
const CONVERGED_STEP_PX: f32 = 0.05;
/// Densification weight `1 / max(1, |residual|)`: the residual floor (grey).
const DENSIFY_RESIDUAL_FLOOR: f32 = 1.0;
/// Box filter of the photometric residual used for validity (taps).
const RESIDUAL_BOX: [f32; 5] = [0.2; 5];
/// Holes in a warm start with less than this normalised-convolution weight are filled.
const MIN_WARM_WEIGHT: f32 = 1e-3;

/// Parameters of [`DisFlow`]. Defaults are tuned for 512x384 benchmark pairs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DisConfig {
    /// Pyramid levels including full resolution (6: 512x384 down to 16x12).
    pub pyramid_levels: usize,
    /// A level is not built when a side would fall below this (px).
    pub min_level_side_px: usize,
    /// Side of the square patches (px, at every level). Default 8.
    pub patch_size_px: usize,
    /// Distance between patch origins (px). Default 4 (50% overlap).
    pub patch_stride_px: usize,
    /// Gauss-Newton iterations per patch. Default 16.
    pub patch_iterations: usize,
    /// Subtract the patch mean before matching (robust to shading). Default true.
    pub normalize_patch_mean: bool,
    /// Finest level that runs the patch search. Default 1 (half resolution,
    /// as DIS does: full resolution costs 4x for little accuracy).
    pub finest_patch_level: usize,
    /// Finest level that runs the variational refinement on cold calls.
    /// Default 0 (full resolution). Below the finer of the finest patch and
    /// variational levels the flow is upsampled bilinearly.
    pub finest_variational_level: usize,
    /// Finest variational level of warm-started calls. Default 1: half
    /// resolution keeps servoing steps cheap.
    pub warm_finest_variational_level: usize,
    /// Variational smoothness weight. Default 10.
    pub variational_alpha: f32,
    /// Variational gradient-constancy weight. Default 10.
    pub variational_gamma: f32,
    /// Variational brightness-constancy weight. Default 5.
    pub variational_delta: f32,
    /// Variational linearisations per level. Default 1.
    pub variational_outer_iterations: usize,
    /// Red-black SOR sweeps per linearisation. Default 5.
    pub variational_inner_iterations: usize,
    /// SOR relaxation factor. Default 1.6.
    pub sor_omega: f32,
    /// Seed cold calls from sparse feature matches. Default true.
    pub use_features: bool,
    /// Scale-space octaves searched for blobs (0 = full resolution). Default 4.
    pub feature_octaves: usize,
    /// Blob budget of the full-resolution octave (halved per octave). Default 2000.
    pub features_per_octave: usize,
    /// Smallest difference-of-Gaussian response of a blob (grey levels 0..255). Default 0.5.
    pub feature_contrast_grey: f32,
    /// Lowe ratio test on descriptor distances. Default 0.85.
    pub match_ratio: f32,
    /// RANSAC iterations per model (upper bound, adaptive). Default 1000.
    pub ransac_iterations: usize,
    /// RANSAC inlier threshold (px at full resolution). Default 6.
    pub ransac_threshold_px: f32,
    /// Homographies fitted one after the other. Default 6.
    pub max_models: usize,
    /// A model needs at least this many inliers. Default 12.
    pub min_model_inliers: usize,
    /// Sampson-distance threshold of the fundamental-matrix RANSAC that
    /// rejects outlier matches (px at full resolution). Default 2.
    pub fundamental_threshold_px: f32,
    /// Nearest inlier matches blended per pixel when densifying. Default 6.
    pub densify_neighbours: usize,
    /// Distance floor of the inverse-distance weights (px). Default 16.
    pub densify_distance_floor_px: f32,
    /// Level at which a feature-seeded cold call starts the pyramid. Default 3.
    pub feature_start_level: usize,
    /// Level at which a warm-started call starts the pyramid. Default 1.
    pub warm_start_level: usize,
    /// Photometric residual (grey levels 0..255, 5x5 box-averaged) at which
    /// confidence is 0.5; above it a pixel is invalid. Default 20.
    pub residual_threshold_grey: f32,
}

impl Default for DisConfig {
    fn default() -> Self {
        DisConfig {
            pyramid_levels: 6,
            min_level_side_px: 8,
            patch_size_px: 8,
            patch_stride_px: 4,
            patch_iterations: 16,
            normalize_patch_mean: true,
            finest_patch_level: 1,
            finest_variational_level: 0,
            warm_finest_variational_level: 1,
            variational_alpha: 10.0,
            variational_gamma: 10.0,
            variational_delta: 5.0,
            variational_outer_iterations: 1,
            variational_inner_iterations: 5,
            sor_omega: 1.6,
            use_features: true,
            feature_octaves: 4,
            features_per_octave: 2000,
            feature_contrast_grey: 0.5,
            match_ratio: 0.85,
            ransac_iterations: 1000,
            ransac_threshold_px: 6.0,
            max_models: 6,
            min_model_inliers: 12,
            fundamental_threshold_px: 2.0,
            densify_neighbours: 6,
            densify_distance_floor_px: 16.0,
            feature_start_level: 3,
            warm_start_level: 1,
            residual_threshold_grey: 20.0,
        }
    }
}

impl DisConfig {
    /// Check ranges.
    pub fn validate(&self) -> Result<(), PerceptionError> {
        let bad = |field: &str, message: &str| {
            Err(PerceptionError::Config {
                field: field.into(),
                message: message.into(),
            })
        };
        if self.pyramid_levels == 0 {
            return bad("pyramid_levels", "must be at least 1");
        }
        if self.patch_size_px < 2 {
            return bad("patch_size_px", "must be at least 2");
        }
        if self.patch_stride_px == 0 || self.patch_stride_px > self.patch_size_px {
            return bad("patch_stride_px", "must be in 1..=patch_size_px");
        }
        if self.min_level_side_px < self.patch_size_px {
            return bad("min_level_side_px", "must be at least patch_size_px");
        }
        if !(self.sor_omega > 0.0 && self.sor_omega < 2.0) {
            return bad("sor_omega", "must be in (0, 2)");
        }
        for (name, v) in [
            ("variational_alpha", self.variational_alpha),
            ("variational_gamma", self.variational_gamma),
            ("variational_delta", self.variational_delta),
            ("ransac_threshold_px", self.ransac_threshold_px),
            ("fundamental_threshold_px", self.fundamental_threshold_px),
            ("densify_distance_floor_px", self.densify_distance_floor_px),
            ("residual_threshold_grey", self.residual_threshold_grey),
            ("feature_contrast_grey", self.feature_contrast_grey),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, "must be finite and non-negative");
            }
        }
        if !(self.match_ratio > 0.0 && self.match_ratio <= 1.0) {
            return bad("match_ratio", "must be in (0, 1]");
        }
        Ok(())
    }
}

/// What the last call did (for tests, benchmarks and logs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DisStats {
    /// Level the pyramid started at (0 = full resolution).
    pub start_level: usize,
    /// Whether the call was warm-started.
    pub warm: bool,
    /// Keypoints detected in the two images (cold calls).
    pub keypoints: [usize; 2],
    /// Putative feature matches (cold calls).
    pub matches: usize,
    /// Matches kept by the outlier rejection (epipolar-consistent).
    pub inlier_matches: usize,
    /// Homographies fitted.
    pub models: usize,
    /// Gauss-Newton iterations summed over all patches and levels.
    pub patch_iterations: u64,
    /// Wall time of the pyramid construction (ms).
    pub pyramid_ms: f64,
    /// Wall time of the feature stage (detection, matching, model fitting,
    /// densification), or of preparing the warm start (ms).
    pub features_ms: f64,
    /// Of which corner detection and description (ms).
    pub detect_ms: f64,
    /// Of which descriptor matching (ms).
    pub match_ms: f64,
    /// Wall time of the patch searches and their densification (ms).
    pub patch_ms: f64,
    /// Wall time of the variational refinements (ms).
    pub variational_ms: f64,
    /// Wall time of the validity and confidence computation (ms).
    pub validity_ms: f64,
    /// Wall time of the whole call (ms).
    pub total_ms: f64,
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// DIS optical flow (`dis`).
#[derive(Clone, Debug, Default)]
pub struct DisFlow {
    config: DisConfig,
    stats: DisStats,
}

impl DisFlow {
    /// An estimator with the given parameters.
    pub fn new(config: DisConfig) -> Result<Self, PerceptionError> {
        config.validate()?;
        Ok(DisFlow {
            config,
            stats: DisStats::default(),
        })
    }

    /// The parameters.
    pub fn config(&self) -> &DisConfig {
        &self.config
    }

    /// Putative feature matches `(position in a, position in b)` of a pair
    /// (full-resolution px), as the cold start computes them: for diagnostics.
    pub fn feature_matches(
        &self,
        a: &RgbImage,
        b: &RgbImage,
    ) -> Result<Vec<MatchPair>, PerceptionError> {
        check_inputs(a, b, None)?;
        let (ga, gb) = (grey_of(a)?, grey_of(b)?);
        let cfg = &self.config;
        let (pa, pb) = (
            Pyramid::build(&ga, 1, cfg.min_level_side_px),
            Pyramid::build(&gb, 1, cfg.min_level_side_px),
        );
        let fp = feature_params(cfg);
        let ka = features::detect(&pa.levels[0].image, &fp);
        let kb = features::detect(&pb.levels[0].image, &fp);
        Ok(features::match_keypoints(&ka, &kb, &fp)
            .into_iter()
            .map(|m| (m.a, m.b))
            .collect())
    }

    /// Statistics of the last successful call.
    pub fn last_stats(&self) -> &DisStats {
        &self.stats
    }
}

fn grey_of(img: &RgbImage) -> Result<GreyImage, PerceptionError> {
    let expected = 3 * img.width as usize * img.height as usize;
    if img.rgb.len() != expected {
        return Err(PerceptionError::BadBuffer {
            len: img.rgb.len(),
            expected,
        });
    }
    Ok(GreyImage {
        width: img.width as usize,
        height: img.height as usize,
        data: img.grey(),
    })
}

fn check_inputs(
    a: &RgbImage,
    b: &RgbImage,
    warm: Option<&FlowField>,
) -> Result<(), PerceptionError> {
    if a.width != b.width || a.height != b.height {
        return Err(PerceptionError::SizeMismatch {
            a_width: a.width,
            a_height: a.height,
            b_width: b.width,
            b_height: b.height,
        });
    }
    if a.width < MIN_IMAGE_SIDE_PX || a.height < MIN_IMAGE_SIDE_PX {
        return Err(PerceptionError::TooSmall {
            width: a.width,
            height: a.height,
            min_side_px: MIN_IMAGE_SIDE_PX,
        });
    }
    if let Some(w) = warm {
        let n = a.width as usize * a.height as usize;
        if w.width != a.width || w.height != a.height || w.flow_px.len() != n || w.valid.len() != n
        {
            return Err(PerceptionError::WarmStartSize {
                width: w.width,
                height: w.height,
                image_width: a.width,
                image_height: a.height,
            });
        }
        if let Some(index) = w
            .flow_px
            .iter()
            .zip(w.valid.iter())
            .position(|(f, &v)| v && !(f[0].is_finite() && f[1].is_finite()))
        {
            return Err(PerceptionError::NonFiniteWarmStart { index });
        }
    }
    Ok(())
}

/// Patch origins along one axis: every `stride`, plus one flush with the end.
fn patch_origins(len: usize, size: usize, stride: usize) -> Vec<usize> {
    if len <= size {
        return vec![0];
    }
    let last = len - size;
    let mut v: Vec<usize> = (0..=last).step_by(stride).collect();
    if v.last() != Some(&last) {
        v.push(last);
    }
    v
}

/// For each coordinate, the half-open range of patch indices covering it.
fn coverage(origins: &[usize], size: usize, len: usize) -> Vec<(usize, usize)> {
    (0..len)
        .map(|c| {
            let lo = origins.partition_point(|&o| o + size <= c);
            let hi = origins.partition_point(|&o| o <= c);
            (lo, hi.max(lo))
        })
        .collect()
}

/// Result of aligning one patch.
#[derive(Clone, Copy, Default)]
struct PatchResult {
    flow: [f32; 2],
    iterations: u32,
}

/// Sample a `size x size` patch of `img` at integer origin plus a displacement.
/// The fractional part is the same for every pixel, so the bilinear weights are
/// computed once.
fn sample_patch(img: &GreyImage, ox: usize, oy: usize, d: [f32; 2], size: usize, out: &mut [f32]) {
    let sx = ox as f32 + d[0];
    let sy = oy as f32 + d[1];
    let fx0 = fast_floor(sx);
    let fy0 = fast_floor(sy);
    let inside = fx0 >= 0.0
        && fy0 >= 0.0
        && fx0 + (size as f32) < (img.width as f32)
        && fy0 + (size as f32) < (img.height as f32);
    if inside {
        let (ax, ay) = (sx - fx0, sy - fy0);
        let (ix, iy) = (fx0 as usize, fy0 as usize);
        let w = img.width;
        let w00 = (1.0 - ax) * (1.0 - ay);
        let w10 = ax * (1.0 - ay);
        let w01 = (1.0 - ax) * ay;
        let w11 = ax * ay;
        for ky in 0..size {
            let r0 = &img.data[(iy + ky) * w + ix..(iy + ky) * w + ix + size + 1];
            let r1 = &img.data[(iy + ky + 1) * w + ix..(iy + ky + 1) * w + ix + size + 1];
            let o = &mut out[ky * size..(ky + 1) * size];
            for kx in 0..size {
                o[kx] = w00 * r0[kx] + w10 * r0[kx + 1] + w01 * r1[kx] + w11 * r1[kx + 1];
            }
        }
    } else {
        for ky in 0..size {
            for kx in 0..size {
                out[ky * size + kx] = img.sample(sx + kx as f32, sy + ky as f32);
            }
        }
    }
}

/// Inverse-compositional Gauss-Newton alignment of one patch.
#[allow(clippy::too_many_arguments)]
fn align_patch(
    a: &Level,
    b: &GreyImage,
    ox: usize,
    oy: usize,
    init: [f32; 2],
    cfg: &DisConfig,
    buf: &mut PatchBuffers,
) -> PatchResult {
    let size = cfg.patch_size_px;
    let n = size * size;
    let w = a.image.width;
    let (mut mt, mut mgx, mut mgy) = (0.0f32, 0.0f32, 0.0f32);
    for ky in 0..size {
        for kx in 0..size {
            let i = (oy + ky) * w + ox + kx;
            let k = ky * size + kx;
            buf.t[k] = a.image.data[i];
            buf.gx[k] = a.grad.x.data[i];
            buf.gy[k] = a.grad.y.data[i];
            mt += buf.t[k];
            mgx += buf.gx[k];
            mgy += buf.gy[k];
        }
    }
    let inv_n = 1.0 / n as f32;
    if cfg.normalize_patch_mean {
        // The zero-mean Jacobian makes the update blind to a brightness offset.
        let (mgx, mgy) = (mgx * inv_n, mgy * inv_n);
        buf.gx.iter_mut().for_each(|g| *g -= mgx);
        buf.gy.iter_mut().for_each(|g| *g -= mgy);
    }
    let (mut hxx, mut hxy, mut hyy) = (0.0f32, 0.0f32, 0.0f32);
    for k in 0..n {
        hxx += buf.gx[k] * buf.gx[k];
        hxy += buf.gx[k] * buf.gy[k];
        hyy += buf.gy[k] * buf.gy[k];
    }
    let det = hxx * hyy - hxy * hxy;
    let mut result = PatchResult {
        flow: init,
        iterations: 0,
    };
    if det < MIN_HESSIAN_DET_PER_PX2 * (n * n) as f32 {
        return result;
    }
    let inv_det = 1.0 / det;
    let mean_t = mt * inv_n;
    let mut d = init;
    let mut best = (f32::INFINITY, init);
    for it in 0..=cfg.patch_iterations {
        sample_patch(b, ox, oy, d, size, &mut buf.warped);
        let offset = if cfg.normalize_patch_mean {
            buf.warped.iter().sum::<f32>() * inv_n - mean_t
        } else {
            0.0
        };
        let (mut bx, mut by, mut ssd) = (0.0f32, 0.0f32, 0.0f32);
        for k in 0..n {
            let r = buf.warped[k] - buf.t[k] - offset;
            ssd += r * r;
            bx += buf.gx[k] * r;
            by += buf.gy[k] * r;
        }
        if ssd < best.0 {
            best = (ssd, d);
        } else if it > 0 {
            // The cost went up: Gauss-Newton overshot or oscillates; keep the best.
            break;
        }
        if it == cfg.patch_iterations {
            break;
        }
        result.iterations += 1;
        let step_x = inv_det * (hyy * bx - hxy * by);
        let step_y = inv_det * (hxx * by - hxy * bx);
        d = [d[0] - step_x, d[1] - step_y];
        if !(d[0].is_finite() && d[1].is_finite()) {
            break;
        }
        if step_x * step_x + step_y * step_y < CONVERGED_STEP_PX * CONVERGED_STEP_PX {
            // One more evaluation is not worth it: the step was negligible.
            best = (best.0, d);
            break;
        }
    }
    let moved = (best.1[0] - init[0]).powi(2) + (best.1[1] - init[1]).powi(2);
    // A patch that wandered further than its own size has locked onto
    // something else: keep the prior.
    let max_move = size as f32;
    result.flow = if moved > max_move * max_move {
        init
    } else {
        best.1
    };
    result
}

struct PatchBuffers {
    t: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    warped: Vec<f32>,
}

impl PatchBuffers {
    fn new(n: usize) -> Self {
        PatchBuffers {
            t: vec![0.0; n],
            gx: vec![0.0; n],
            gy: vec![0.0; n],
            warped: vec![0.0; n],
        }
    }
}

/// One level of patch search plus densification. Returns the new dense flow
/// and the summed iteration count.
fn patch_stage(a: &Level, b: &Level, init: &FlowImage, cfg: &DisConfig) -> (FlowImage, u64) {
    let (w, h) = (a.image.width, a.image.height);
    let size = cfg.patch_size_px.min(w).min(h);
    let xs = patch_origins(w, size, cfg.patch_stride_px);
    let ys = patch_origins(h, size, cfg.patch_stride_px);
    let half = 0.5 * (size as f32 - 1.0);
    let local_cfg = DisConfig {
        patch_size_px: size,
        ..cfg.clone()
    };
    let n = size * size;
    let nx = xs.len();
    let mut patches = vec![PatchResult::default(); nx * ys.len()];
    // Raw residual of every patch pixel at the patch's final displacement,
    // for the densification weights (constant-fraction sampling is cheap).
    let mut residuals = vec![0.0f32; nx * ys.len() * n];
    patches
        .par_chunks_mut(nx)
        .zip(residuals.par_chunks_mut(nx * n))
        .zip(ys.par_iter())
        .for_each(|((row, res_row), &oy)| {
            let mut buf = PatchBuffers::new(n);
            for ((p, res), &ox) in row.iter_mut().zip(res_row.chunks_mut(n)).zip(xs.iter()) {
                let cx = ox as f32 + half;
                let cy = oy as f32 + half;
                let tap = Tap::new(w, h, cx, cy);
                let start = [tap.apply(&init.u), tap.apply(&init.v)];
                *p = align_patch(a, &b.image, ox, oy, start, &local_cfg, &mut buf);
                sample_patch(&b.image, ox, oy, p.flow, size, res);
                for ky in 0..size {
                    let src = &a.image.data[(oy + ky) * w + ox..(oy + ky) * w + ox + size];
                    for (r, t) in res[ky * size..(ky + 1) * size].iter_mut().zip(src) {
                        *r -= t;
                    }
                }
            }
        });
    let iterations: u64 = patches.iter().map(|p| u64::from(p.iterations)).sum();
    let cover_x = coverage(&xs, size, w);
    let cover_y = coverage(&ys, size, h);
    let mut out = FlowImage::zeros(w, h);
    out.u
        .data
        .par_chunks_mut(w * ROWS_PER_CHUNK)
        .zip(out.v.data.par_chunks_mut(w * ROWS_PER_CHUNK))
        .enumerate()
        .for_each(|(c, (ou, ov))| {
            for (ry, (ru, rv)) in ou.chunks_mut(w).zip(ov.chunks_mut(w)).enumerate() {
                let y = c * ROWS_PER_CHUNK + ry;
                let (ylo, yhi) = cover_y[y];
                for x in 0..w {
                    let (xlo, xhi) = cover_x[x];
                    let (mut su, mut sv, mut sw) = (0.0f32, 0.0f32, 0.0f32);
                    for (py, &oy) in ys.iter().enumerate().take(yhi).skip(ylo) {
                        for (px, &ox) in xs.iter().enumerate().take(xhi).skip(xlo) {
                            let pi = py * nx + px;
                            let f = patches[pi].flow;
                            let k = (y - oy) * size + (x - ox);
                            let r = residuals[pi * n + k];
                            let wgt = 1.0 / r.abs().max(DENSIFY_RESIDUAL_FLOOR);
                            su += wgt * f[0];
                            sv += wgt * f[1];
                            sw += wgt;
                        }
                    }
                    let i = y * w + x;
                    if sw > 0.0 {
                        ru[x] = su / sw;
                        rv[x] = sv / sw;
                    } else {
                        ru[x] = init.u.data[i];
                        rv[x] = init.v.data[i];
                    }
                }
            }
        });
    (out, iterations)
}

/// Bring a full-resolution warm start down to `level` by normalised
/// convolution (invalid pixels carry no weight), filling holes with the mean.
fn warm_to_level(warm: &FlowField, level: usize) -> FlowImage {
    let (w, h) = (warm.width as usize, warm.height as usize);
    let mut wu = GreyImage::zeros(w, h);
    let mut wv = GreyImage::zeros(w, h);
    let mut ww = GreyImage::zeros(w, h);
    for i in 0..w * h {
        if warm.valid[i] {
            wu.data[i] = warm.flow_px[i][0];
            wv.data[i] = warm.flow_px[i][1];
            ww.data[i] = 1.0;
        }
    }
    for _ in 0..level {
        wu = wu.downsample();
        wv = wv.downsample();
        ww = ww.downsample();
    }
    let scale = 1.0 / (1u32 << level) as f32;
    let total_w: f32 = ww.data.iter().sum();
    let (mean_u, mean_v) = if total_w > 0.0 {
        (
            wu.data.iter().sum::<f32>() / total_w,
            wv.data.iter().sum::<f32>() / total_w,
        )
    } else {
        (0.0, 0.0)
    };
    let mut out = FlowImage::zeros(ww.width, ww.height);
    for i in 0..ww.data.len() {
        let (u, v) = if ww.data[i] > MIN_WARM_WEIGHT {
            (wu.data[i] / ww.data[i], wv.data[i] / ww.data[i])
        } else {
            (mean_u, mean_v)
        };
        out.u.data[i] = u * scale;
        out.v.data[i] = v * scale;
    }
    out
}

fn feature_params(cfg: &DisConfig) -> FeatureParams {
    FeatureParams {
        octaves: cfg.feature_octaves,
        max_per_octave: cfg.features_per_octave,
        contrast_threshold_grey: cfg.feature_contrast_grey,
        ratio: cfg.match_ratio,
    }
}

/// The feature-seeded initial field at `level`, or `None` when matching failed.
fn feature_init(
    pa: &Pyramid,
    pb: &Pyramid,
    level: usize,
    cfg: &DisConfig,
    stats: &mut DisStats,
) -> Option<FlowImage> {
    let fp = feature_params(cfg);
    let t = Instant::now();
    let (ka, kb) = rayon::join(
        || features::detect(&pa.levels[0].image, &fp),
        || features::detect(&pb.levels[0].image, &fp),
    );
    stats.detect_ms = ms_since(t);
    stats.keypoints = [ka.len(), kb.len()];
    let t = Instant::now();
    let matches = features::match_keypoints(&ka, &kb, &fp);
    stats.match_ms = ms_since(t);
    stats.matches = matches.len();
    let dp = DensifyParams {
        ransac_iterations: cfg.ransac_iterations,
        ransac_threshold_px: cfg.ransac_threshold_px,
        max_models: cfg.max_models,
        min_inliers: cfg.min_model_inliers,
        fundamental_threshold_px: cfg.fundamental_threshold_px,
        neighbours: cfg.densify_neighbours,
        distance_floor_px: cfg.densify_distance_floor_px,
    };
    let base = &pa.levels[0].image;
    let keep = densify::epipolar_inliers(&matches, base.width, base.height, &dp);
    let matches: Vec<_> = keep
        .iter()
        .filter_map(|&i| matches.get(i).copied())
        .collect();
    let mm = densify::fit_models(&matches, base.width, base.height, &dp);
    stats.models = mm.models.len();
    stats.inlier_matches = mm.labelled.len();
    let lvl = &pa.levels[level].image;
    densify::densify(&mm, level, lvl.width, lvl.height, &dp)
}

/// Photometric confidence at the processing level: `1 / (1 + (r / r0)^2)` of
/// the box-averaged residual `r` (0 where the target leaves the image).
fn validity(a: &Level, b: &Level, flow: &FlowImage, cfg: &DisConfig) -> GreyImage {
    let (w, h) = (flow.width(), flow.height());
    let residual = GreyImage {
        width: w,
        height: h,
        data: (0..w * h)
            .into_par_iter()
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                (b.image.sample(x + flow.u.data[i], y + flow.v.data[i]) - a.image.data[i]).abs()
            })
            .collect(),
    }
    .blur(&RESIDUAL_BOX);
    let sigma = cfg.residual_threshold_grey.max(f32::EPSILON);
    GreyImage {
        width: w,
        height: h,
        data: residual
            .data
            .iter()
            .map(|r| {
                let r = r / sigma;
                1.0 / (1.0 + r * r)
            })
            .collect(),
    }
}

/// Full-resolution validity and confidence: the level's photometric
/// confidence (bilinear), zeroed where the full-resolution target leaves image b.
fn expand_validity(
    conf_level: &GreyImage,
    level: usize,
    flow: &FlowImage,
    _cfg: &DisConfig,
) -> (Vec<bool>, Vec<f32>) {
    let (w, h) = (flow.width(), flow.height());
    let (wf, hf) = (w as f32, h as f32);
    let scale = 1.0 / (1u32 << level) as f32;
    let offset = 0.5 * (1.0 - scale);
    (0..w * h)
        .into_par_iter()
        .map(|i| {
            let (x, y) = ((i % w) as f32, (i / w) as f32);
            let tx = x + flow.u.data[i];
            let ty = y + flow.v.data[i];
            // Pixel-index coordinates: the image spans [-0.5, size - 0.5].
            let inside = tx >= -0.5 && ty >= -0.5 && tx <= wf - 0.5 && ty <= hf - 0.5;
            // Full-resolution index x maps to level index x * scale - offset.
            let c = conf_level.sample(x * scale - offset, y * scale - offset);
            let conf = if inside { c } else { 0.0 };
            (inside && conf >= 0.5, conf)
        })
        .unzip()
}

impl FlowEstimator for DisFlow {
    fn name(&self) -> &str {
        "dis"
    }

    fn estimate(
        &mut self,
        a: &RgbImage,
        b: &RgbImage,
        warm_start: Option<&FlowField>,
    ) -> Result<FlowEstimate, PerceptionError> {
        let t_total = Instant::now();
        check_inputs(a, b, warm_start)?;
        let cfg = &self.config;
        let t = Instant::now();
        let (ga, gb) = (grey_of(a)?, grey_of(b)?);
        // A warm call never looks above its start level.
        let levels = match warm_start {
            Some(_) => cfg.pyramid_levels.min(cfg.warm_start_level + 1),
            None => cfg.pyramid_levels,
        };
        let (pa, pb) = rayon::join(
            || Pyramid::build(&ga, levels, cfg.min_level_side_px),
            || Pyramid::build(&gb, levels, cfg.min_level_side_px),
        );
        let coarsest = pa.levels.len() - 1;
        let mut stats = DisStats {
            pyramid_ms: ms_since(t),
            ..DisStats::default()
        };
        let t = Instant::now();
        let (start, mut flow) = match warm_start {
            Some(warm) => {
                let l = cfg.warm_start_level.min(coarsest);
                stats.warm = true;
                (l, warm_to_level(warm, l))
            }
            None => {
                let seeded = if cfg.use_features {
                    let l = cfg.feature_start_level.min(coarsest);
                    feature_init(&pa, &pb, l, cfg, &mut stats).map(|f| (l, f))
                } else {
                    None
                };
                seeded.unwrap_or_else(|| {
                    let lvl = &pa.levels[coarsest].image;
                    (coarsest, FlowImage::zeros(lvl.width, lvl.height))
                })
            }
        };
        stats.start_level = start;
        stats.features_ms = ms_since(t);
        let vp = VariationalParams {
            alpha: cfg.variational_alpha,
            gamma: cfg.variational_gamma,
            delta: cfg.variational_delta,
            outer_iterations: cfg.variational_outer_iterations,
            inner_iterations: cfg.variational_inner_iterations,
            omega: cfg.sor_omega,
        };
        let finest_variational = if stats.warm {
            cfg.warm_finest_variational_level
        } else {
            cfg.finest_variational_level
        };
        let finest = cfg.finest_patch_level.min(finest_variational).min(start);
        for l in (finest..=start).rev() {
            let (la, lb) = (&pa.levels[l], &pb.levels[l]);
            if l < start {
                flow = upsample_flow(&flow, la.image.width, la.image.height);
            }
            if l >= cfg.finest_patch_level {
                let t = Instant::now();
                let (f, its) = patch_stage(la, lb, &flow, cfg);
                flow = f;
                stats.patch_iterations += its;
                stats.patch_ms += ms_since(t);
            }
            if l >= finest_variational {
                let t = Instant::now();
                let hess = Hessians::of(lb);
                variational::refine(la, lb, &hess, &mut flow, &vp);
                stats.variational_ms += ms_since(t);
            }
        }
        let t = Instant::now();
        let conf_level = validity(&pa.levels[finest], &pb.levels[finest], &flow, cfg);
        for l in (0..finest).rev() {
            let lvl = &pa.levels[l].image;
            flow = upsample_flow(&flow, lvl.width, lvl.height);
        }
        let (valid, confidence) = expand_validity(&conf_level, finest, &flow, cfg);
        stats.validity_ms = ms_since(t);
        let flow_px = flow
            .u
            .data
            .iter()
            .zip(flow.v.data.iter())
            .map(|(&u, &v)| [u, v])
            .collect();
        stats.total_ms = ms_since(t_total);
        self.stats = stats;
        Ok(FlowEstimate {
            flow: FlowField {
                width: a.width,
                height: a.height,
                flow_px,
                valid,
            },
            confidence,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patch_origins_cover_the_axis() {
        let o = patch_origins(30, 8, 4);
        assert_eq!(o, vec![0, 4, 8, 12, 16, 20, 22]);
        let cov = coverage(&o, 8, 30);
        assert_eq!(cov[0], (0, 1));
        assert_eq!(cov[5], (0, 2));
        assert_eq!(cov[29], (6, 7));
        for (c, &(lo, hi)) in cov.iter().enumerate() {
            assert!(lo < hi);
            for &origin in &o[lo..hi] {
                assert!(origin <= c && c < origin + 8);
            }
        }
    }

    #[test]
    fn bad_config_is_refused() {
        let cfg = DisConfig {
            patch_stride_px: 0,
            ..DisConfig::default()
        };
        assert!(DisFlow::new(cfg).is_err());
    }
}

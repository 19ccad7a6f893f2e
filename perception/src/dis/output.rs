//! The end of a call: photometric validity and confidence at the last
//! processed level, the flow brought to full resolution, and what the call
//! did ([`DisStats`]).

use std::time::Instant;

use mpcvs_env::FlowField;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::FlowError;
use crate::fuse::fuse_by_residual;
use crate::pyramid::{
    AxisTaps, FlowImage, GreyImage, Level, Pyramid, ROWS_PER_CHUNK, RowSampler, upsample_flow,
};

/// Validity and confidence ([`DisConfig::validity`]).
///
/// [`DisConfig::validity`]: crate::DisConfig::validity
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidityParams {
    /// Photometric residual (grey levels 0..255, 5x5 box-averaged) at which
    /// a pixel's confidence is 0.5; above it the pixel is invalid. It also
    /// masks what a warm start carries into the next call. Default 20.
    pub residual_threshold_grey: f32,
}

impl Default for ValidityParams {
    fn default() -> Self {
        ValidityParams {
            residual_threshold_grey: 20.0,
        }
    }
}

/// Full-resolution flow, validity and confidence, row-major.
pub(crate) type Output = (Vec<[f32; 2]>, Vec<bool>, Vec<f32>);

/// Box filter of the photometric residual used for validity (taps).
const RESIDUAL_BOX: [f32; 5] = [0.2; 5];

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
    /// Pyramid level the semi-global sweep ran at, `None` if it did not
    /// (warm calls, no epipolar geometry, motion too small, too few labels).
    pub sweep_level: Option<usize>,
    /// Wall time of the pyramid construction (ms).
    pub pyramid_ms: f64,
    /// Wall time of the feature stage (detection, matching, model fitting,
    /// densification), or of preparing the warm start (ms).
    pub features_ms: f64,
    /// Of which corner detection and description (ms).
    pub detect_ms: f64,
    /// Of which descriptor matching (ms).
    pub match_ms: f64,
    /// Wall time of the epipolar stages (sweep, line search, planes) and of
    /// the candidate search (ms).
    pub search_ms: f64,
    /// Wall time of the patch searches and their densification (ms).
    pub patch_ms: f64,
    /// Wall time of the variational refinements (ms).
    pub variational_ms: f64,
    /// Wall time of the validity and confidence computation (ms).
    pub validity_ms: f64,
    /// Wall time of the whole call (ms).
    pub total_ms: f64,
}

/// Milliseconds since `t`.
pub(crate) fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Photometric confidence at the processing level: `1 / (1 + (r / r0)^2)` of
/// the box-averaged residual `r` (0 where the target leaves the image).
fn validity(a: &Level, b: &Level, flow: &FlowImage, params: &ValidityParams) -> GreyImage {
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
    let sigma = params.residual_threshold_grey.max(f32::EPSILON);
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

/// A level flow image as a (all-valid) flow field, for [`fuse_by_residual`].
fn field_of(flow: &FlowImage) -> FlowField {
    FlowField {
        width: flow.width() as u32,
        height: flow.height() as u32,
        flow_px: flow
            .u
            .data
            .iter()
            .zip(&flow.v.data)
            .map(|(&u, &v)| [u, v])
            .collect(),
        valid: vec![true; flow.u.data.len()],
    }
}

/// The two planes of a flow image as one field of `[u, v]`.
fn interleaved(flow: &FlowImage) -> Vec<[f32; 2]> {
    flow.u
        .data
        .iter()
        .zip(flow.v.data.iter())
        .map(|(&u, &v)| [u, v])
        .collect()
}

/// The grid on which the prior of a level `scale` times coarser is
/// sampled at each full-resolution pixel of a `size` image: pixel centres
/// mapped onto the level's, (x + 0.5) / scale - 0.5.
fn prior_taps(prior: &FlowImage, (w, h): (usize, usize), scale: f32) -> (AxisTaps, AxisTaps) {
    let at = |i: usize| (i as f32 + 0.5) / scale - 0.5;
    (
        AxisTaps::new(w, prior.width(), at),
        AxisTaps::new(h, prior.height(), at),
    )
}

/// Add to `out` what a warm call's update adds to: the warm start, or in
/// its holes the level's prior there (its normalised-convolution fill),
/// upsampled from the level `scale` times coarser.
fn add_warm_base(out: &mut FlowImage, warm: &FlowField, prior: &FlowImage, scale: f32) {
    let (w, h) = (out.width(), out.height());
    let (cols, rows) = prior_taps(prior, (w, h), scale);
    let (mut su, mut sv) = (
        RowSampler::new(&prior.u, &cols),
        RowSampler::new(&prior.v, &cols),
    );
    let (mut pu, mut pv) = (vec![0.0; w], vec![0.0; w]);
    let rows_out = out.u.data.chunks_mut(w).zip(out.v.data.chunks_mut(w));
    for (y, (ou, ov)) in rows_out.enumerate() {
        su.row(&rows, y, &mut pu);
        sv.row(&rows, y, &mut pv);
        let row = y * w..(y + 1) * w;
        let warm_row = warm.valid[row.clone()].iter().zip(&warm.flow_px[row]);
        for (((u, v), (&ok, f)), (&pux, &pvx)) in ou
            .iter_mut()
            .zip(ov.iter_mut())
            .zip(warm_row)
            .zip(pu.iter().zip(&pv))
        {
            let base = if ok { *f } else { [scale * pux, scale * pvx] };
            *u += base[0];
            *v += base[1];
        }
    }
}

/// The output of a warm call whose last level is 1: the update `delta`
/// upsampled as `upsample_flow` does, plus the warm start (`add_warm_base`), with
/// validity and confidence as `expand_validity` gives them; the same values,
/// computed in one pass.
fn warm_output(
    delta: &FlowImage,
    warm: &FlowField,
    prior: &FlowImage,
    conf_level: &GreyImage,
    (w, h): (usize, usize),
) -> (Vec<[f32; 2]>, Vec<bool>, Vec<f32>) {
    const LEVEL: usize = 1;
    let (wf, hf) = (w as f32, h as f32);
    let up_cols = AxisTaps::new(w, delta.width(), |x| (x as f32 - 0.5) * 0.5);
    let up_rows = AxisTaps::new(h, delta.height(), |y| (y as f32 - 0.5) * 0.5);
    let scale = 1.0 / (1u32 << LEVEL) as f32;
    let offset = 0.5 * (1.0 - scale);
    let conf_cols = AxisTaps::new(w, conf_level.width, |x| x as f32 * scale - offset);
    let conf_rows = AxisTaps::new(h, conf_level.height, |y| y as f32 * scale - offset);
    let prior_scale = (1u32 << LEVEL) as f32;
    // Where the warm start has a hole, the prior there.
    let (prior_cols, prior_rows) = prior_taps(prior, (w, h), prior_scale);
    let mut flow_px = vec![[0.0f32; 2]; w * h];
    let mut valid = vec![false; w * h];
    let mut confidence = vec![0.0f32; w * h];
    flow_px
        .par_chunks_mut(w * ROWS_PER_CHUNK)
        .zip(valid.par_chunks_mut(w * ROWS_PER_CHUNK))
        .zip(confidence.par_chunks_mut(w * ROWS_PER_CHUNK))
        .enumerate()
        .for_each(|(c, ((frows, vrows), crows))| {
            let mut su = RowSampler::new(&delta.u, &up_cols);
            let mut sv = RowSampler::new(&delta.v, &up_cols);
            let mut sc = RowSampler::new(conf_level, &conf_cols);
            let mut spu = RowSampler::new(&prior.u, &prior_cols);
            let mut spv = RowSampler::new(&prior.v, &prior_cols);
            let (mut du, mut dv, mut dc) = (vec![0.0; w], vec![0.0; w], vec![0.0; w]);
            let (mut pu, mut pv) = (vec![0.0; w], vec![0.0; w]);
            let rows = frows
                .chunks_mut(w)
                .zip(vrows.chunks_mut(w))
                .zip(crows.chunks_mut(w));
            for (ry, ((frow, vrow), crow)) in rows.enumerate() {
                let y = c * ROWS_PER_CHUNK + ry;
                su.row(&up_rows, y, &mut du);
                sv.row(&up_rows, y, &mut dv);
                sc.row(&conf_rows, y, &mut dc);
                spu.row(&prior_rows, y, &mut pu);
                spv.row(&prior_rows, y, &mut pv);
                // Row slices (no bounds checks) and i32 coordinates (a
                // usize -> f32 cast takes several instructions on x86-64).
                let row = y * w..(y + 1) * w;
                let warm_row = warm.valid[row.clone()].iter().zip(&warm.flow_px[row]);
                let deltas = du.iter().zip(&dv).zip(&dc);
                let priors = pu.iter().zip(&pv);
                let outs = frow.iter_mut().zip(vrow.iter_mut()).zip(crow.iter_mut());
                let yf = y as i32 as f32;
                for (x, ((((&ok, f), ((&dux, &dvx), &dcx)), (&pux, &pvx)), ((fo, vo), co))) in
                    (0..w as i32).zip(warm_row.zip(deltas).zip(priors).zip(outs))
                {
                    let base = if ok {
                        *f
                    } else {
                        [prior_scale * pux, prior_scale * pvx]
                    };
                    let u = 2.0 * dux + base[0];
                    let v = 2.0 * dvx + base[1];
                    *fo = [u, v];
                    let target = [x as f32 + u, yf + v];
                    (*vo, *co) = validity_at(target, (wf, hf), || dcx);
                }
            }
        });
    (flow_px, valid, confidence)
}

/// Validity and confidence of a full-resolution pixel whose flow lands at
/// `target`: zero where it leaves image b (pixel-index coordinates, the image
/// spans [-0.5, size - 0.5]), else the level's confidence there.
#[inline]
fn validity_at(target: [f32; 2], (wf, hf): (f32, f32), conf: impl FnOnce() -> f32) -> (bool, f32) {
    let [tx, ty] = target;
    let inside = tx >= -0.5 && ty >= -0.5 && tx <= wf - 0.5 && ty <= hf - 0.5;
    let conf = if inside { conf() } else { 0.0 };
    (inside && conf >= 0.5, conf)
}

/// Full-resolution validity and confidence: the level's photometric
/// confidence (bilinear), zeroed where the full-resolution target leaves image b.
fn expand_validity(
    conf_level: &GreyImage,
    level: usize,
    flow: &FlowImage,
) -> (Vec<bool>, Vec<f32>) {
    let (w, h) = (flow.width(), flow.height());
    let (wf, hf) = (w as f32, h as f32);
    let scale = 1.0 / (1u32 << level) as f32;
    let offset = 0.5 * (1.0 - scale);
    // Full-resolution index x maps to level index x * scale - offset; the
    // axis tables sample exactly as `GreyImage::sample` does.
    let cols = AxisTaps::new(w, conf_level.width, |x| x as f32 * scale - offset);
    let rows = AxisTaps::new(h, conf_level.height, |y| y as f32 * scale - offset);
    let mut valid = vec![false; w * h];
    let mut confidence = vec![0.0f32; w * h];
    valid
        .par_chunks_mut(w * ROWS_PER_CHUNK)
        .zip(confidence.par_chunks_mut(w * ROWS_PER_CHUNK))
        .enumerate()
        .for_each(|(c, (vrows, crows))| {
            let mut sc = RowSampler::new(conf_level, &cols);
            let mut dc = vec![0.0; w];
            for (ry, (vrow, crow)) in vrows.chunks_mut(w).zip(crows.chunks_mut(w)).enumerate() {
                let y = c * ROWS_PER_CHUNK + ry;
                sc.row(&rows, y, &mut dc);
                for x in 0..w {
                    let i = y * w + x;
                    let target = [x as f32 + flow.u.data[i], y as f32 + flow.v.data[i]];
                    (vrow[x], crow[x]) = validity_at(target, (wf, hf), || dc[x]);
                }
            }
        });
    (valid, confidence)
}

/// Full-resolution flow, validity and confidence of a call whose last
/// processed level is `finest` (its flow there: `flow`). `warm` holds the
/// warm start and its prior at the level when the call processed that one
/// level only; `size` is the images' (px).
pub(crate) fn full_resolution_output(
    (pa, pb): (&Pyramid, &Pyramid),
    finest: usize,
    flow: FlowImage,
    warm: Option<(&FlowField, FlowImage)>,
    params: &ValidityParams,
    size: (usize, usize),
) -> Result<Output, FlowError> {
    let upsample_to_full = |mut f: FlowImage| {
        for l in (0..finest).rev() {
            let lvl = &pa.levels[l].image;
            f = upsample_flow(&f, lvl.width, lvl.height);
        }
        f
    };
    Ok(match warm {
        // Only the update goes through the coarse level: the warm start
        // keeps its full-resolution detail. Upsampling the whole field
        // instead blurs it a little on every call, and a servo loop that
        // warm-starts each step from the last estimate drifts away.
        Some((warm, prior)) => {
            // DIS is no fixed point: per pixel of the level, keep the
            // prior wherever it explains the images at least as well as
            // the refinement (fuse.rs), so a call cannot undo what the
            // images already decided.
            let (la, lb) = (&pa.levels[finest].image, &pb.levels[finest].image);
            let fused = fuse_by_residual(la, lb, &[&field_of(&prior), &field_of(&flow)])?;
            let sigma = params.residual_threshold_grey.max(f32::EPSILON);
            let conf = GreyImage {
                width: la.width,
                height: la.height,
                data: fused
                    .mean_residual_grey
                    .iter()
                    .map(|r| 1.0 / (1.0 + (r / sigma).powi(2)))
                    .collect(),
            };
            let mut delta = FlowImage::zeros(la.width, la.height);
            for (i, f) in fused.flow.flow_px.iter().enumerate() {
                delta.u.data[i] = f[0] - prior.u.data[i];
                delta.v.data[i] = f[1] - prior.v.data[i];
            }
            if finest == 1 {
                // One step from the level to full resolution: upsample,
                // add the warm start, interleave and test validity in
                // one pass, with no full-resolution intermediate.
                warm_output(&delta, warm, &prior, &conf, size)
            } else {
                let mut out = upsample_to_full(delta);
                add_warm_base(&mut out, warm, &prior, (1u32 << finest) as f32);
                let (valid, confidence) = expand_validity(&conf, finest, &out);
                (interleaved(&out), valid, confidence)
            }
        }
        None => {
            let conf = validity(&pa.levels[finest], &pb.levels[finest], &flow, params);
            let flow = upsample_to_full(flow);
            let (valid, confidence) = expand_validity(&conf, finest, &flow);
            (interleaved(&flow), valid, confidence)
        }
    })
}

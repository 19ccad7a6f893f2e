//! Where a call starts: a cold call's seed from sparse feature matches
//! (detection, matching, outlier rejection under the epipolar geometry,
//! plane models, densification), or a warm call's prior brought down to its
//! start level.

use std::sync::Arc;
use std::time::Instant;

use mpcvs_env::{FlowField, Intrinsics, RgbImage};

use super::cache::KeypointCache;
use super::densify::{self, DensifyParams};
use super::output::{DisStats, ms_since};
use crate::features::{self, FeatureParams, Keypoint};
use crate::pyramid::{DOWNSAMPLE_TAPS, FlowImage, GreyImage, Pyramid};

/// Holes in a warm start with less than this normalised-convolution weight are filled.
const MIN_WARM_WEIGHT: f32 = 1e-3;

/// The horizontal half of [`GreyImage::downsample`] applied to the warm
/// start's `u`, `v` and weight planes (invalid pixels: zero flow, zero weight)
/// in one pass over the field, with the same arithmetic, so that no
/// full-resolution plane is built.
fn halve_warm_columns(warm: &FlowField) -> [GreyImage; 3] {
    let (fw, fh) = (warm.width as usize, warm.height as usize);
    let w = fw.div_ceil(2).max(1);
    let mut out = [0, 1, 2].map(|_| GreyImage::zeros(w, fh));
    let [ou, ov, ow] = &mut out;
    // One row's planes (flow, weight; zero where invalid), with the border
    // clamp as padding: padded index j holds column clamp(j - 1), so output
    // x reads padded 2x..2x+3 (columns 2x-1..2x+2) with no branch.
    let mut planes = [0, 1, 2].map(|_| vec![0.0f32; fw + 3]);
    for y in 0..fh {
        let row = y * fw..(y + 1) * fw;
        let pixels = warm.valid[row.clone()].iter().zip(&warm.flow_px[row]);
        let [pu, pv, pw] = &mut planes;
        for (j, (&ok, f)) in pixels.enumerate() {
            let v = if ok { [f[0], f[1], 1.0] } else { [0.0; 3] };
            (pu[j + 1], pv[j + 1], pw[j + 1]) = (v[0], v[1], v[2]);
        }
        for p in [&mut *pu, &mut *pv, &mut *pw] {
            p[0] = p[1];
            let last = p[fw];
            p[fw + 1] = last;
            p[fw + 2] = last;
        }
        let o = y * w..(y + 1) * w;
        halve_row(&mut ou.data[o.clone()], &planes[0]);
        halve_row(&mut ov.data[o.clone()], &planes[1]);
        halve_row(&mut ow.data[o], &planes[2]);
    }
    out
}

/// Output pixel x of a halved row: taps over padded indices 2x..2x+3.
fn halve_row(out: &mut [f32], padded: &[f32]) {
    const T: [f32; 4] = DOWNSAMPLE_TAPS;
    for (v, q) in out.iter_mut().zip(padded.windows(4).step_by(2)) {
        *v = T[0] * q[0] + T[1] * q[1] + T[2] * q[2] + T[3] * q[3];
    }
}

/// Bring a full-resolution warm start down to `level` by normalised
/// convolution (invalid pixels carry no weight), filling holes with the mean.
pub(crate) fn warm_to_level(warm: &FlowField, level: usize) -> FlowImage {
    let (w, h) = (warm.width as usize, warm.height as usize);
    // Invalid pixels enter as zero flow with zero weight.
    let (mut wu, mut wv, mut ww) = if level == 0 {
        let mut planes = [0, 1, 2].map(|_| GreyImage::zeros(w, h));
        for i in 0..w * h {
            if warm.valid[i] {
                planes[0].data[i] = warm.flow_px[i][0];
                planes[1].data[i] = warm.flow_px[i][1];
                planes[2].data[i] = 1.0;
            }
        }
        let [u, v, wt] = planes;
        (u, v, wt)
    } else {
        let [u, v, wt] = halve_warm_columns(warm);
        (u.halve_rows(), v.halve_rows(), wt.halve_rows())
    };
    for _ in 1..level {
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

/// What the feature stage found: the densified seed and the matches and plane
/// models the candidate search draws from.
pub(crate) struct FeatureSeed {
    /// The densified seed at the start level.
    pub flow: FlowImage,
    /// The epipolar geometry of the inlier matches, when it was estimated.
    pub epipolar: Option<densify::Epipolar>,
    /// Median displacement of the inlier matches (full-resolution px).
    pub median_motion_px: f32,
    /// Candidate sources: every putative match, or only the epipolar inliers.
    pub matches: Vec<features::Match>,
    /// The plane models fitted to the inliers.
    pub models: densify::MatchModels,
}

/// Keypoints of both images, from `cache` where it has them; two missing
/// images are detected in parallel.
pub(crate) fn keypoints_of(
    cache: &mut KeypointCache,
    (a, pa): (&RgbImage, &Pyramid),
    (b, pb): (&RgbImage, &Pyramid),
    fp: &FeatureParams,
) -> (Arc<Vec<Keypoint>>, Arc<Vec<Keypoint>>) {
    let detect = |p: &Pyramid| Arc::new(features::detect(&p.levels[0].image, fp));
    match (cache.lookup(a, *fp), cache.lookup(b, *fp)) {
        (Some(ka), Some(kb)) => (ka, kb),
        (Some(ka), None) => {
            let kb = detect(pb);
            cache.insert(b, *fp, &kb);
            (ka, kb)
        }
        (None, Some(kb)) => {
            let ka = detect(pa);
            cache.insert(a, *fp, &ka);
            (ka, kb)
        }
        (None, None) => {
            let (ka, kb) = rayon::join(|| detect(pa), || detect(pb));
            cache.insert(a, *fp, &ka);
            cache.insert(b, *fp, &kb);
            (ka, kb)
        }
    }
}

/// The feature-seeded initial field at `level`, or `None` when matching failed.
/// `intrinsics` chooses the essential-matrix outlier rejection over the
/// fundamental-matrix one; `all_matches` keeps every putative match as a
/// candidate source (see [`CandidateSearchParams::all_matches`]).
///
/// [`CandidateSearchParams::all_matches`]: super::search::CandidateSearchParams::all_matches
pub(crate) fn feature_init(
    pa: &Pyramid,
    keypoints: (&[Keypoint], &[Keypoint]),
    level: usize,
    (fp, dp): (&FeatureParams, &DensifyParams),
    intrinsics: Option<&Intrinsics>,
    all_matches: bool,
    stats: &mut DisStats,
) -> Option<FeatureSeed> {
    let (ka, kb) = keypoints;
    stats.keypoints = [ka.len(), kb.len()];
    let t = Instant::now();
    let putative = features::match_keypoints(ka, kb, fp);
    stats.match_ms = ms_since(t);
    stats.matches = putative.len();
    let base = &pa.levels[0].image;
    let (keep, epipolar) = match intrinsics {
        Some(k) => densify::essential_inliers(&putative, base.width, base.height, k, dp),
        None => densify::epipolar_inliers(&putative, base.width, base.height, dp),
    };
    let inliers: Vec<_> = keep
        .iter()
        .filter_map(|&i| putative.get(i).copied())
        .collect();
    let models = densify::fit_models(&inliers, base.width, base.height, dp);
    stats.models = models.models.len();
    stats.inlier_matches = models.labelled.len();
    let lvl = &pa.levels[level].image;
    let flow = if dp.edge_grey > 0.0 {
        densify::densify_geodesic(&models, level, lvl, dp)?
    } else {
        densify::densify(&models, level, lvl.width, lvl.height, dp)?
    };
    let mut motion: Vec<f32> = inliers
        .iter()
        .map(|m| ((m.b[0] - m.a[0]).powi(2) + (m.b[1] - m.a[1]).powi(2)).sqrt())
        .collect();
    motion.sort_by(f32::total_cmp);
    let median_motion_px = motion.get(motion.len() / 2).copied().unwrap_or(0.0);
    Some(FeatureSeed {
        flow,
        epipolar,
        median_motion_px,
        matches: if all_matches { putative } else { inliers },
        models,
    })
}

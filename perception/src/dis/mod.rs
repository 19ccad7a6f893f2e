//! Dense inverse search (DIS) optical flow (Kroeger et al., ECCV 2016) with
//! a sparse-feature initialisation and stages under the epipolar geometry.
//!
//! Per pyramid level, coarse to fine: a dense grid of patches is aligned by
//! inverse-compositional Gauss-Newton (template Hessian precomputed once per
//! patch), the patch displacements are blended into a dense field with weights
//! from their photometric residual, and a variational step (brightness and
//! gradient constancy, robust smoothness) refines the field. Cold calls seed
//! the pyramid from feature matches and homographies so displacements of
//! hundreds of pixels are in reach, then correct the seed level by level
//! under the epipolar geometry of the matches (fundamental matrix, or
//! essential matrix with known intrinsics): a semi-global sweep along the
//! epipolar lines, a one-dimensional patch search along them, and planes
//! aligned under the geometry. Warm calls start from the caller's prior at a
//! fine level.
//!
//! At each level, in this order and each where its table enables it: the
//! sweep (at one level only), the line search, the candidate search, the
//! planes, the patch stage and the variational step; then the flow is
//! upsampled to the next finer level. At the finest processed level the
//! photometric validity and confidence are computed, and both they and the
//! flow are brought to full resolution bilinearly.
//!
//! The stages, one file each: [`seed`] (features and densification, or the
//! warm prior), [`sgm`], [`search`] (line and candidate searches),
//! [`epiplane`], [`patch`] (the patch grid, its sampler and blend, and the
//! Gauss-Newton stage), [`variational`] (its solver in [`sor`]), and
//! [`output`] (validity, confidence, the full-resolution field). [`config`]
//! holds the parameters, [`cache`] the goal's pyramid and keypoints. This
//! file runs the levels.

use std::sync::Arc;
use std::time::Instant;

use mpcvs_env::{FlowField, Intrinsics, RgbImage};

use crate::features;
use crate::fuse::grey_image;
use crate::pyramid::{FlowImage, Pyramid, upsample_flow};
use crate::{FlowError, FlowEstimate, FlowEstimator};

mod cache;
mod config;
mod densify;
mod epiplane;
mod output;
mod patch;
mod search;
mod seed;
mod sgm;
mod sor;
mod variational;

use cache::{KeypointCache, PyramidCache, PyramidKey};
pub use config::DisConfig;
pub use densify::DensifyParams;
pub use epiplane::EpiplaneParams;
use output::ms_since;
pub use output::{DisStats, ValidityParams};
pub use patch::PatchParams;
pub use search::{CandidateSearchParams, LineSearchParams};
pub use sgm::SgmParams;
use variational::Hessians;
pub use variational::VariationalParams;

/// A feature match: (position in a, position in b), full-resolution px.
pub type MatchPair = ([f32; 2], [f32; 2]);

/// Images smaller than this on a side are refused.
pub const MIN_IMAGE_SIDE_PX: u32 = 16;

/// DIS optical flow (`dis`).
#[derive(Clone, Debug, Default)]
pub struct DisFlow {
    config: DisConfig,
    stats: DisStats,
    pyramid_cache: PyramidCache,
    keypoint_cache: KeypointCache,
}

impl DisFlow {
    /// An estimator with the given parameters.
    pub fn new(config: DisConfig) -> Result<Self, FlowError> {
        config.validate()?;
        Ok(DisFlow {
            config,
            stats: DisStats::default(),
            pyramid_cache: PyramidCache::default(),
            keypoint_cache: KeypointCache::default(),
        })
    }

    /// The parameters.
    pub fn config(&self) -> &DisConfig {
        &self.config
    }

    /// Putative feature matches `(position in a, position in b)` of a pair
    /// (full-resolution px), as the cold start computes them: for diagnostics.
    pub fn feature_matches(&self, a: &RgbImage, b: &RgbImage) -> Result<Vec<MatchPair>, FlowError> {
        check_inputs(a, b, None)?;
        let (ga, gb) = (grey_image(a)?, grey_image(b)?);
        let cfg = &self.config;
        let (pa, pb) = (
            Pyramid::build(&ga, 1, cfg.min_level_side_px),
            Pyramid::build(&gb, 1, cfg.min_level_side_px),
        );
        let fp = &cfg.features;
        let ka = features::detect(&pa.levels[0].image, fp);
        let kb = features::detect(&pb.levels[0].image, fp);
        Ok(features::match_keypoints(&ka, &kb, fp)
            .into_iter()
            .map(|m| (m.a, m.b))
            .collect())
    }

    /// Use `intrinsics` (or none) from the next call on; see
    /// [`DisConfig::intrinsics`].
    pub fn set_intrinsics(&mut self, intrinsics: Option<Intrinsics>) -> Result<(), FlowError> {
        let config = DisConfig {
            intrinsics,
            ..self.config.clone()
        };
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// Statistics of the last successful call.
    pub fn last_stats(&self) -> &DisStats {
        &self.stats
    }
}

fn check_inputs(a: &RgbImage, b: &RgbImage, warm: Option<&FlowField>) -> Result<(), FlowError> {
    if a.width != b.width || a.height != b.height {
        return Err(FlowError::SizeMismatch {
            a_width: a.width,
            a_height: a.height,
            b_width: b.width,
            b_height: b.height,
        });
    }
    if a.width < MIN_IMAGE_SIDE_PX || a.height < MIN_IMAGE_SIDE_PX {
        return Err(FlowError::TooSmall {
            width: a.width,
            height: a.height,
            min_side_px: MIN_IMAGE_SIDE_PX,
        });
    }
    if let Some(w) = warm {
        let n = a.width as usize * a.height as usize;
        if w.width != a.width || w.height != a.height || w.flow_px.len() != n || w.valid.len() != n
        {
            return Err(FlowError::WarmStartSize {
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
            return Err(FlowError::NonFiniteWarmStart { index });
        }
    }
    Ok(())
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
    ) -> Result<FlowEstimate, FlowError> {
        // A call made outside rayon's pool would hand each of its several
        // hundred parallel loops to the pool and sleep until it is done; run
        // the whole call on a pool thread instead, so that the loops start
        // there directly. Results do not depend on where it runs.
        rayon::scope(|_| self.estimate_on_pool(a, b, warm_start))
    }
}

impl DisFlow {
    fn estimate_on_pool(
        &mut self,
        a: &RgbImage,
        b: &RgbImage,
        warm_start: Option<&FlowField>,
    ) -> Result<FlowEstimate, FlowError> {
        let t_total = Instant::now();
        check_inputs(a, b, warm_start)?;
        let cfg = &self.config;
        if let Some(k) = &cfg.intrinsics
            && (k.width != a.width || k.height != a.height)
        {
            return Err(FlowError::IntrinsicsSize {
                width: k.width,
                height: k.height,
                image_width: a.width,
                image_height: a.height,
            });
        }
        let t = Instant::now();
        // A warm call never looks above its start level.
        let levels = match warm_start {
            Some(_) => cfg.pyramid_levels.min(cfg.warm_start_level + 1),
            None => cfg.pyramid_levels,
        };
        // Warm calls process no level finer than these two.
        let gradient_level = match warm_start {
            Some(_) => cfg
                .patch
                .finest_level
                .min(cfg.variational.warm_finest_level),
            None => 0,
        };
        let build = |image: &RgbImage| -> Result<Arc<Pyramid>, FlowError> {
            let g = grey_image(image)?;
            Ok(Arc::new(Pyramid::build_with_gradients_from(
                &g,
                levels,
                cfg.min_level_side_px,
                gradient_level,
            )))
        };
        let key = PyramidKey {
            levels,
            min_side_px: cfg.min_level_side_px,
            gradient_level,
        };
        // Image b is the goal during servoing: the same image every step.
        // Image a, the current frame, comes again in the step's flow to the
        // previous frame, and as that call's b in the next step.
        let (cached_a, cached_b) = (
            self.pyramid_cache.lookup(a, key),
            self.pyramid_cache.lookup(b, key),
        );
        let (hit_a, hit_b) = (cached_a.is_some(), cached_b.is_some());
        let (pa, pb) = match (cached_a, cached_b) {
            (Some(pa), Some(pb)) => (pa, pb),
            (Some(pa), None) => (pa, build(b)?),
            (None, Some(pb)) => (build(a)?, pb),
            (None, None) => {
                let (pa, pb) = rayon::join(|| build(a), || build(b));
                (pa?, pb?)
            }
        };
        if !hit_b {
            self.pyramid_cache.insert(b, key, &pb);
        }
        if !hit_a {
            self.pyramid_cache.insert(a, key, &pa);
        }
        let coarsest = pa.levels.len() - 1;
        let mut stats = DisStats {
            pyramid_ms: ms_since(t),
            ..DisStats::default()
        };
        let t = Instant::now();
        let mut seed = None;
        let mut warm_prior = None;
        let (start, mut flow) = match warm_start {
            Some(warm) => {
                let l = cfg.warm_start_level.min(coarsest);
                stats.warm = true;
                let prior = seed::warm_to_level(warm, l);
                warm_prior = Some(prior.clone());
                (l, prior)
            }
            None => {
                let l = cfg.features.start_level.min(coarsest);
                seed = if cfg.features.enabled {
                    let t = Instant::now();
                    let fp = &cfg.features;
                    let (ka, kb) =
                        seed::keypoints_of(&mut self.keypoint_cache, (a, &pa), (b, &pb), fp);
                    stats.detect_ms = ms_since(t);
                    seed::feature_init(
                        &pa,
                        (&ka, &kb),
                        l,
                        (fp, &cfg.densify),
                        cfg.intrinsics.as_ref(),
                        cfg.candidate_search.all_matches,
                        &mut stats,
                    )
                } else {
                    None
                };
                match &seed {
                    Some(s) => (l, s.flow.clone()),
                    None => {
                        let lvl = &pa.levels[coarsest].image;
                        (coarsest, FlowImage::zeros(lvl.width, lvl.height))
                    }
                }
            }
        };
        stats.start_level = start;
        stats.features_ms = ms_since(t);
        let vp = &cfg.variational;
        let outer_iterations = if stats.warm {
            vp.warm_outer_iterations
        } else {
            vp.outer_iterations
        };
        let large_motion = seed
            .as_ref()
            .is_some_and(|s| s.median_motion_px > cfg.full_resolution_max_motion_px);
        let finest_variational = if stats.warm {
            vp.warm_finest_level
        } else if large_motion {
            vp.finest_level.max(1)
        } else {
            vp.finest_level
        };
        let finest = cfg.patch.finest_level.min(finest_variational).min(start);
        // The plane stages use the epipolar geometry only where the motion
        // makes it well conditioned, like the line search.
        let conditioned = seed
            .as_ref()
            .filter(|sd| sd.median_motion_px >= cfg.epipolar_min_motion_px)
            .and_then(|sd| sd.epipolar.as_ref());
        // Large motions with a geometry: the epipolar stages do the work, and
        // the patches and the variational step run only up to their caps
        // (without a geometry they are all the refinement there is).
        let (patch_cap, variational_cap) = if large_motion && conditioned.is_some() {
            (
                cfg.patch.large_motion_coarsest_level,
                vp.large_motion_coarsest_level,
            )
        } else {
            (None, None)
        };
        let below = |cap: Option<usize>, l: usize| cap.is_none_or(|c| l <= c);
        let sp = &cfg.sgm;
        let (sgm_level, sgm_range_margin) = if large_motion {
            (sp.level, sp.range_margin)
        } else {
            (sp.small_motion_level, sp.small_motion_range_margin)
        };
        for l in (finest..=start).rev() {
            let (la, lb) = (&pa.levels[l], &pb.levels[l]);
            if l < start {
                flow = upsample_flow(&flow, la.image.width, la.image.height);
            }
            let line = seed.as_ref().and_then(|sd| {
                let wanted = cfg.line_search.enabled
                    && l >= cfg.line_search.finest_level
                    && sd.median_motion_px >= cfg.epipolar_min_motion_px;
                sd.epipolar.as_ref().filter(|_| wanted)
            });
            if let Some(ep) = conditioned.filter(|_| sp.enabled && l == sgm_level) {
                let t = Instant::now();
                if let Some(r) =
                    sgm::sweep(&la.image, &lb.image, l, &flow, ep, sp, sgm_range_margin)
                {
                    flow = r;
                    stats.sweep_level = Some(l);
                }
                stats.search_ms += ms_since(t);
            }
            if let Some(ep) = line {
                let t = Instant::now();
                let motion = seed.as_ref().map_or(0.0, |s| s.median_motion_px);
                let lp = &cfg.line_search;
                let range = lp.range_at(l, l == start, motion);
                flow = search::line_stage(la, lb, l, &flow, ep, range, (&cfg.patch, lp));
                stats.search_ms += ms_since(t);
            }
            let cs = &cfg.candidate_search;
            if let Some(sd) = seed.as_ref().filter(|_| cs.enabled && l >= cs.finest_level) {
                let t = Instant::now();
                let sources = (&sd.matches[..], &sd.models);
                flow = search::search_stage(la, lb, l, &flow, sources, (&cfg.patch, cs));
                stats.search_ms += ms_since(t);
            }
            let pp = &cfg.epiplane;
            if let Some(ep) =
                conditioned.filter(|_| pp.enabled && l >= pp.finest_level && l <= pp.coarsest_level)
            {
                let t = Instant::now();
                if let Some(f) = epiplane::refine(la, lb, l, &flow, ep, pp) {
                    flow = f;
                }
                stats.search_ms += ms_since(t);
            }
            if l >= cfg.patch.finest_level && below(patch_cap, l) {
                let t = Instant::now();
                let (f, its) = patch::patch_stage(la, lb, &flow, &cfg.patch);
                flow = f;
                stats.patch_iterations += its;
                stats.patch_ms += ms_since(t);
            }
            if l >= finest_variational && below(variational_cap, l) {
                let t = Instant::now();
                let hess = Hessians::of(lb);
                variational::refine(la, lb, &hess, &mut flow, vp, outer_iterations);
                stats.variational_ms += ms_since(t);
            }
        }
        let t = Instant::now();
        let warm = match (warm_start, warm_prior) {
            (Some(warm), Some(prior)) if finest == start => Some((warm, prior)),
            _ => None,
        };
        let (flow_px, valid, confidence) = output::full_resolution_output(
            (&pa, &pb),
            finest,
            flow,
            warm,
            &cfg.validity,
            (a.width as usize, a.height as usize),
        )?;
        stats.validity_ms = ms_since(t);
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

    /// A servo loop meets the same goal every step: the cached goal pyramid
    /// must give the very result of a fresh estimator, for warm and cold
    /// calls, and a different goal must not hit the cache.
    #[test]
    fn cached_goal_pyramid_changes_nothing() {
        let (w, h) = (96u32, 72u32);
        let image = |shift: f32| RgbImage {
            width: w,
            height: h,
            rgb: (0..w * h)
                .flat_map(|i| {
                    let (x, y) = ((i % w) as f32 + shift, (i / w) as f32);
                    let v = 128.0
                        + 60.0 * (0.31 * x).sin() * (0.17 * y).cos()
                        + 40.0 * (0.07 * x + 0.23 * y).sin();
                    let v = v.clamp(0.0, 255.0) as u8;
                    [v, v, v]
                })
                .collect(),
        };
        let (a, goal, other) = (image(0.0), image(2.5), image(-1.5));
        let fresh = |b: &RgbImage, warm: Option<&FlowField>| {
            let mut dis = DisFlow::new(DisConfig::default()).expect("valid");
            dis.estimate(&a, b, warm).expect("estimate")
        };
        let mut dis = DisFlow::new(DisConfig::default()).expect("valid");
        let cold = dis.estimate(&a, &goal, None).expect("estimate");
        assert_eq!(cold, fresh(&goal, None));
        for _ in 0..2 {
            let warm = dis.estimate(&a, &goal, Some(&cold.flow)).expect("estimate");
            assert_eq!(warm, fresh(&goal, Some(&cold.flow)));
        }
        let moved = dis
            .estimate(&a, &other, Some(&cold.flow))
            .expect("estimate");
        assert_eq!(moved, fresh(&other, Some(&cold.flow)));
        assert_ne!(moved.flow, cold.flow);
    }

    /// The visibility check estimates the flow back from the goal right
    /// after the forward call: cached keypoints must give the very result of
    /// a fresh estimator.
    #[test]
    fn cached_keypoints_change_nothing() {
        let k = Intrinsics::default();
        let pair = crate::synthetic::room_pair(&k, 1);
        let config = DisConfig {
            intrinsics: Some(k),
            ..DisConfig::default()
        };
        let fresh = |a: &RgbImage, b: &RgbImage| {
            let mut dis = DisFlow::new(config.clone()).expect("valid");
            dis.estimate(a, b, None).expect("estimate")
        };
        let mut dis = DisFlow::new(config.clone()).expect("valid");
        let forward = dis.estimate(&pair.a, &pair.b, None).expect("estimate");
        assert!(dis.last_stats().keypoints[0] > 0);
        assert_eq!(dis.keypoint_cache.len(), 2);
        let backward = dis.estimate(&pair.b, &pair.a, None).expect("estimate");
        assert_eq!(dis.keypoint_cache.len(), 2, "both were hits");
        assert_eq!(forward, fresh(&pair.a, &pair.b));
        assert_eq!(backward, fresh(&pair.b, &pair.a));
        let again = dis.estimate(&pair.a, &pair.b, None).expect("estimate");
        assert_eq!(again, forward);
    }

    /// Cold calls whose matches move far skip the patch search and the
    /// variational step (their caps default to none of either); small
    /// motions and warm calls still run both.
    #[test]
    fn large_motion_cold_calls_skip_the_patch_and_variational_stages() {
        let k = Intrinsics::default();
        let config = DisConfig {
            intrinsics: Some(k),
            ..DisConfig::default()
        };
        let mut dis = DisFlow::new(config).expect("valid");
        let large = crate::synthetic::room_pair(&k, 1);
        let cold = dis.estimate(&large.a, &large.b, None).expect("estimate");
        let stats = dis.last_stats().clone();
        assert!(stats.inlier_matches > 0, "a feature-seeded call");
        assert_eq!(stats.patch_iterations, 0);
        assert_eq!(stats.variational_ms, 0.0);
        dis.estimate(&large.a, &large.b, Some(&cold.flow))
            .expect("estimate");
        assert!(dis.last_stats().patch_iterations > 0, "warm calls polish");
        let small = crate::synthetic::small_motion_pair(&k);
        dis.estimate(&small.a, &small.b, None).expect("estimate");
        assert!(dis.last_stats().patch_iterations > 0);
        assert!(dis.last_stats().variational_ms > 0.0);
    }

    #[test]
    fn cold_calls_sweep_at_the_level_their_motion_needs() {
        use crate::synthetic::{Scene, pose, render_pair, room_pair};
        let k = Intrinsics::default();
        let config = DisConfig {
            intrinsics: Some(k),
            sgm: SgmParams {
                small_motion_level: 1,
                ..SgmParams::default()
            },
            ..DisConfig::default()
        };
        let mut dis = DisFlow::new(config.clone()).expect("valid");
        let large = room_pair(&k, 1);
        dis.estimate(&large.a, &large.b, None).expect("estimate");
        assert_eq!(dis.last_stats().sweep_level, Some(config.sgm.level));
        // About 0.1 m and 3 deg apart: 20-30 px of flow, not a large motion.
        let near = render_pair(
            &Scene::room(3),
            &pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0),
            &pose(
                [0.06, -0.05, 0.06],
                2.0f64.to_radians(),
                1.5f64.to_radians(),
                1.0f64.to_radians(),
            ),
            &k,
        );
        let est = dis.estimate(&near.a, &near.b, None).expect("estimate");
        assert_eq!(dis.last_stats().sweep_level, Some(1));
        dis.estimate(&near.a, &near.b, Some(&est.flow))
            .expect("estimate");
        assert_eq!(
            dis.last_stats().sweep_level,
            None,
            "warm calls do not sweep"
        );
    }

    #[test]
    fn bad_config_is_refused() {
        let cfg = DisConfig {
            patch: PatchParams {
                stride_px: 0,
                ..PatchParams::default()
            },
            ..DisConfig::default()
        };
        assert!(DisFlow::new(cfg).is_err());
    }
}

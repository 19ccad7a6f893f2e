//! From sparse matches to a dense initial flow: sequential RANSAC fits several
//! homographies (one per dominant plane), then every pixel blends the models of
//! its nearest inlier matches with inverse-distance weights. Predicting with the
//! local models (rather than copying match displacements) extrapolates
//! perspective correctly into regions between matches.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};
use rayon::prelude::*;

use super::features::Match;
use super::pyramid::{FlowImage, ROWS_PER_CHUNK};

/// Seed of the RANSAC sampler (fixed: results are reproducible).
const RANSAC_SEED: u64 = 0xD15_5EED;
/// Scale of the coordinate normalisation (px), for conditioning.
const NORMALISATION_PX: f64 = 256.0;
/// Confidence at which adaptive RANSAC stops sampling.
const RANSAC_CONFIDENCE: f64 = 0.999;
/// Degenerate samples: the solved system's determinant below this is rejected.
const MIN_ABS_DET: f64 = 1e-12;

/// Parameters of the model-fitting and densification stage.
#[derive(Clone, Copy, Debug)]
pub(crate) struct DensifyParams {
    pub ransac_iterations: usize,
    pub ransac_threshold_px: f32,
    pub max_models: usize,
    pub min_inliers: usize,
    pub neighbours: usize,
    pub distance_floor_px: f32,
}

/// A homography with the matches it explains.
#[derive(Clone, Debug)]
pub(crate) struct PlaneModel {
    /// Maps normalised a-coordinates to normalised b-coordinates.
    h: Matrix3<f64>,
    pub inliers: Vec<usize>,
}

/// The fitted models and the inlier matches labelled with their model.
#[derive(Clone, Debug)]
pub(crate) struct MatchModels {
    pub models: Vec<PlaneModel>,
    /// Inlier match positions in a, with the model index.
    pub labelled: Vec<([f32; 2], usize)>,
    centre: [f64; 2],
}

impl MatchModels {
    /// Map a full-resolution a-position through model `m`.
    fn predict(&self, m: usize, p: [f64; 2]) -> Option<[f64; 2]> {
        let model = self.models.get(m)?;
        let q = model.h
            * Vector3::new(
                (p[0] - self.centre[0]) / NORMALISATION_PX,
                (p[1] - self.centre[1]) / NORMALISATION_PX,
                1.0,
            );
        if q[2].abs() < MIN_ABS_DET {
            return None;
        }
        Some([
            q[0] / q[2] * NORMALISATION_PX + self.centre[0],
            q[1] / q[2] * NORMALISATION_PX + self.centre[1],
        ])
    }
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Least-squares homography (h33 = 1) from normalised point pairs.
fn solve_homography(pairs: &[([f64; 2], [f64; 2])]) -> Option<Matrix3<f64>> {
    if pairs.len() < 4 {
        return None;
    }
    let mut ata = SMatrix::<f64, 8, 8>::zeros();
    let mut atb = SVector::<f64, 8>::zeros();
    for (p, q) in pairs {
        let (x, y, u, v) = (p[0], p[1], q[0], q[1]);
        let rows = [
            ([x, y, 1.0, 0.0, 0.0, 0.0, -x * u, -y * u], u),
            ([0.0, 0.0, 0.0, x, y, 1.0, -x * v, -y * v], v),
        ];
        for (r, rhs) in rows {
            let r = SVector::<f64, 8>::from_column_slice(&r);
            ata += r * r.transpose();
            atb += r * rhs;
        }
    }
    if ata.determinant().abs() < MIN_ABS_DET {
        return None;
    }
    let h = ata.lu().solve(&atb)?;
    let m = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0);
    m.iter().all(|v| v.is_finite()).then_some(m)
}

fn transfer_error_sq(h: &Matrix3<f64>, p: [f64; 2], q: [f64; 2]) -> f64 {
    let r = h * Vector3::new(p[0], p[1], 1.0);
    if r[2].abs() < MIN_ABS_DET || r[2] < 0.0 {
        return f64::INFINITY;
    }
    let dx = r[0] / r[2] - q[0];
    let dy = r[1] / r[2] - q[1];
    dx * dx + dy * dy
}

/// Sequential RANSAC: fit a homography, remove its inliers, repeat.
pub(crate) fn fit_models(
    matches: &[Match],
    width: usize,
    height: usize,
    params: &DensifyParams,
) -> MatchModels {
    let centre = [0.5 * width as f64, 0.5 * height as f64];
    let norm = |p: [f32; 2]| {
        [
            (f64::from(p[0]) - centre[0]) / NORMALISATION_PX,
            (f64::from(p[1]) - centre[1]) / NORMALISATION_PX,
        ]
    };
    let pts: Vec<([f64; 2], [f64; 2])> = matches.iter().map(|m| (norm(m.a), norm(m.b))).collect();
    let thr = f64::from(params.ransac_threshold_px) / NORMALISATION_PX;
    let thr_sq = thr * thr;
    let mut remaining: Vec<usize> = (0..pts.len()).collect();
    let mut rng = Rng(RANSAC_SEED);
    let mut models = Vec::new();
    let mut labelled = Vec::new();
    while models.len() < params.max_models && remaining.len() >= params.min_inliers.max(4) {
        let mut best: Option<(Matrix3<f64>, usize)> = None;
        let mut needed = params.ransac_iterations;
        let mut it = 0;
        while it < needed.min(params.ransac_iterations) {
            it += 1;
            let mut idx = [0usize; 4];
            for slot in &mut idx {
                *slot = remaining[rng.below(remaining.len())];
            }
            if (0..4).any(|i| (i + 1..4).any(|j| idx[i] == idx[j])) {
                continue;
            }
            let sample: Vec<_> = idx.iter().map(|&i| pts[i]).collect();
            let Some(h) = solve_homography(&sample) else {
                continue;
            };
            let count = remaining
                .iter()
                .filter(|&&i| transfer_error_sq(&h, pts[i].0, pts[i].1) < thr_sq)
                .count();
            if best.as_ref().is_none_or(|b| count > b.1) {
                best = Some((h, count));
                let ratio = count as f64 / remaining.len() as f64;
                let p_all = ratio.powi(4).clamp(1e-9, 1.0 - 1e-12);
                needed = ((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - p_all).ln()).ceil() as usize;
            }
        }
        let Some((mut h, count)) = best else { break };
        if count < params.min_inliers {
            break;
        }
        // Refit on all inliers, then re-collect them (twice: the set can grow).
        let mut inliers: Vec<usize> = Vec::new();
        for _ in 0..2 {
            inliers = remaining
                .iter()
                .copied()
                .filter(|&i| transfer_error_sq(&h, pts[i].0, pts[i].1) < thr_sq)
                .collect();
            let sample: Vec<_> = inliers.iter().map(|&i| pts[i]).collect();
            if let Some(refit) = solve_homography(&sample) {
                h = refit;
            }
        }
        inliers.retain(|&i| transfer_error_sq(&h, pts[i].0, pts[i].1) < thr_sq);
        if inliers.len() < params.min_inliers {
            break;
        }
        let m = models.len();
        labelled.extend(inliers.iter().map(|&i| (matches[i].a, m)));
        remaining.retain(|i| !inliers.contains(i));
        models.push(PlaneModel { h, inliers });
    }
    MatchModels {
        models,
        labelled,
        centre,
    }
}

/// Dense flow at pyramid `level` (pixels of that level) from the models.
/// Returns `None` when there is no model.
pub(crate) fn densify(
    mm: &MatchModels,
    level: usize,
    width: usize,
    height: usize,
    params: &DensifyParams,
) -> Option<FlowImage> {
    if mm.models.is_empty() || mm.labelled.is_empty() {
        return None;
    }
    let scale = (1u32 << level) as f64;
    let offset = 0.5 * (scale - 1.0);
    let k = params.neighbours.max(1);
    let floor_sq = f64::from(params.distance_floor_px).powi(2);
    let mut flow = FlowImage::zeros(width, height);
    flow.u
        .data
        .par_chunks_mut(width * ROWS_PER_CHUNK)
        .zip(flow.v.data.par_chunks_mut(width * ROWS_PER_CHUNK))
        .enumerate()
        .for_each(|(c, (ou, ov))| {
            let mut nearest: Vec<(f64, usize)> = Vec::with_capacity(k + 1);
            for (ry, (ru, rv)) in ou.chunks_mut(width).zip(ov.chunks_mut(width)).enumerate() {
                let y = c * ROWS_PER_CHUNK + ry;
                for x in 0..width {
                    let p = [scale * x as f64 + offset, scale * y as f64 + offset];
                    nearest.clear();
                    for (mi, (q, _)) in mm.labelled.iter().enumerate() {
                        let d = (f64::from(q[0]) - p[0]).powi(2) + (f64::from(q[1]) - p[1]).powi(2);
                        if nearest.len() < k || d < nearest[nearest.len() - 1].0 {
                            let pos = nearest.partition_point(|e| e.0 <= d);
                            nearest.insert(pos, (d, mi));
                            nearest.truncate(k);
                        }
                    }
                    let (mut su, mut sv, mut sw) = (0.0, 0.0, 0.0);
                    for &(d, mi) in &nearest {
                        let Some(t) = mm.predict(mm.labelled[mi].1, p) else {
                            continue;
                        };
                        let wgt = 1.0 / (d + floor_sq);
                        su += wgt * (t[0] - p[0]);
                        sv += wgt * (t[1] - p[1]);
                        sw += wgt;
                    }
                    if sw > 0.0 {
                        ru[x] = (su / sw / scale) as f32;
                        rv[x] = (sv / sw / scale) as f32;
                    }
                }
            }
        });
    Some(flow)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ransac_recovers_a_homography_among_outliers() {
        let h = |p: [f32; 2]| {
            let (x, y) = (f64::from(p[0]), f64::from(p[1]));
            let w = 1.0 + 0.0004 * x - 0.0002 * y;
            [
                ((1.1 * x + 0.05 * y + 30.0) / w) as f32,
                ((-0.04 * x + 0.95 * y - 12.0) / w) as f32,
            ]
        };
        let mut matches = Vec::new();
        for i in 0..60 {
            let a = [(i * 37 % 500) as f32, (i * 53 % 380) as f32];
            matches.push(Match { a, b: h(a) });
        }
        for i in 0..30 {
            let a = [(i * 91 % 500) as f32, (i * 17 % 380) as f32];
            matches.push(Match {
                a,
                b: [(i * 13 % 500) as f32, (i * 71 % 380) as f32],
            });
        }
        let params = DensifyParams {
            ransac_iterations: 500,
            ransac_threshold_px: 2.0,
            max_models: 1,
            min_inliers: 10,
            neighbours: 4,
            distance_floor_px: 8.0,
        };
        let mm = fit_models(&matches, 512, 384, &params);
        assert_eq!(mm.models.len(), 1);
        assert!(mm.models[0].inliers.len() >= 60);
        let t = mm.predict(0, [100.0, 200.0]).unwrap();
        let e = h([100.0, 200.0]);
        assert!((t[0] - f64::from(e[0])).abs() < 0.05 && (t[1] - f64::from(e[1])).abs() < 0.05);
    }
}

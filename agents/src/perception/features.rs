//! Sparse multi-scale features: Harris corners, oriented binary descriptors
//! (intensity-centroid orientation, Gaussian-pair BRIEF tests), mutual
//! nearest-neighbour matching with a ratio test.

use rayon::prelude::*;

use super::pyramid::{GreyImage, Pyramid};

/// Bits per descriptor.
const DESCRIPTOR_WORDS: usize = 4;
const DESCRIPTOR_BITS: usize = DESCRIPTOR_WORDS * 64;
/// Radius of the descriptor support at the keypoint's level (px).
const DESCRIPTOR_RADIUS_PX: f32 = 15.0;
/// Radius of the orientation (intensity centroid) window (px).
const ORIENTATION_RADIUS_PX: isize = 9;
/// Harris `k` in `det - k tr^2`.
const HARRIS_K: f32 = 0.04;
/// Keypoints closer than this to the border of their level are dropped (px),
/// so rotated descriptor samples stay mostly inside.
const BORDER_MARGIN_PX: usize = 12;
/// Seed of the fixed descriptor test pattern.
const PATTERN_SEED: u64 = 0x0D15_F10E_2016;
/// Corners weaker than this fraction of the level's strongest are ignored.
const RELATIVE_RESPONSE_FLOOR: f32 = 1e-4;
/// Bucketing grid used to spread corners over the image.
const GRID_COLUMNS: usize = 8;
const GRID_ROWS: usize = 6;
/// Extra blur of the descriptor image (binomial, sigma ~1.4 px at the level).
const DESCRIPTOR_BLUR: [f32; 7] = [
    1.0 / 64.0,
    6.0 / 64.0,
    15.0 / 64.0,
    20.0 / 64.0,
    15.0 / 64.0,
    6.0 / 64.0,
    1.0 / 64.0,
];
/// Structure-tensor integration window (binomial).
const TENSOR_BLUR: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// A detected, described keypoint.
#[derive(Clone, Debug)]
pub(crate) struct Keypoint {
    /// Position in full-resolution pixel-index coordinates.
    pub x_px: f32,
    pub y_px: f32,
    /// Binary descriptor.
    pub desc: [u64; DESCRIPTOR_WORDS],
}

/// A putative correspondence, full-resolution pixel-index coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Match {
    pub a: [f32; 2],
    pub b: [f32; 2],
}

/// Feature-stage parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct FeatureParams {
    pub levels: usize,
    pub max_per_level: usize,
    pub oriented: bool,
    pub ratio: f32,
    pub max_hamming: u32,
}

/// The fixed test pattern: pairs of offsets drawn from an isotropic Gaussian.
fn pattern() -> Vec<[f32; 4]> {
    let mut state = PATTERN_SEED;
    let mut next_unit = move || {
        // SplitMix64 -> uniform in (0, 1).
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let sigma = f64::from(DESCRIPTOR_RADIUS_PX) / 2.5;
    let mut gauss = move || {
        // Box-Muller, clipped to the support.
        loop {
            let r = (-2.0 * next_unit().ln()).sqrt();
            let t = std::f64::consts::TAU * next_unit();
            let g = (sigma * r * t.cos()) as f32;
            if g.abs() <= DESCRIPTOR_RADIUS_PX {
                return g;
            }
        }
    };
    (0..DESCRIPTOR_BITS)
        .map(|_| [gauss(), gauss(), gauss(), gauss()])
        .collect()
}

/// Harris response of one level.
fn harris(level_img: &GreyImage) -> GreyImage {
    let g = level_img.gradients();
    let prod = |f: &dyn Fn(f32, f32) -> f32| GreyImage {
        width: g.x.width,
        height: g.x.height,
        data: g
            .x
            .data
            .iter()
            .zip(g.y.data.iter())
            .map(|(&a, &b)| f(a, b))
            .collect(),
    };
    let sxx = prod(&|a, _| a * a).blur(&TENSOR_BLUR);
    let syy = prod(&|_, b| b * b).blur(&TENSOR_BLUR);
    let sxy = prod(&|a, b| a * b).blur(&TENSOR_BLUR);
    GreyImage {
        width: sxx.width,
        height: sxx.height,
        data: (0..sxx.data.len())
            .map(|i| {
                let (a, b, c) = (sxx.data[i], syy.data[i], sxy.data[i]);
                a * b - c * c - HARRIS_K * (a + b) * (a + b)
            })
            .collect(),
    }
}

/// Local maxima of the response, bucketed over a grid, strongest first.
fn corners(resp: &GreyImage, budget: usize) -> Vec<(usize, usize)> {
    let (w, h) = (resp.width, resp.height);
    if w <= 2 * BORDER_MARGIN_PX || h <= 2 * BORDER_MARGIN_PX {
        return Vec::new();
    }
    let max_r = resp.data.iter().copied().fold(0.0f32, f32::max);
    let floor = max_r * RELATIVE_RESPONSE_FLOOR;
    let mut cells: Vec<Vec<(f32, usize, usize)>> = vec![Vec::new(); GRID_COLUMNS * GRID_ROWS];
    for y in BORDER_MARGIN_PX..h - BORDER_MARGIN_PX {
        for x in BORDER_MARGIN_PX..w - BORDER_MARGIN_PX {
            let r = resp.data[y * w + x];
            if r <= floor {
                continue;
            }
            let mut is_max = true;
            'nb: for dy in -1isize..=1 {
                for dx in -1isize..=1 {
                    if (dx != 0 || dy != 0)
                        && resp.at_clamped(x as isize + dx, y as isize + dy) >= r
                    {
                        is_max = false;
                        break 'nb;
                    }
                }
            }
            if is_max {
                let cell = (y * GRID_ROWS / h) * GRID_COLUMNS + x * GRID_COLUMNS / w;
                cells[cell].push((r, x, y));
            }
        }
    }
    let per_cell = budget.div_ceil(GRID_COLUMNS * GRID_ROWS).max(1);
    let mut out: Vec<(f32, usize, usize)> = Vec::new();
    for mut cell in cells {
        cell.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        out.extend(cell.into_iter().take(per_cell));
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    out.truncate(budget);
    out.into_iter().map(|(_, x, y)| (x, y)).collect()
}

/// Orientation by the intensity centroid (radians).
fn orientation(img: &GreyImage, x: usize, y: usize) -> f32 {
    let (mut m10, mut m01) = (0.0f32, 0.0f32);
    let r2 = ORIENTATION_RADIUS_PX * ORIENTATION_RADIUS_PX;
    for dy in -ORIENTATION_RADIUS_PX..=ORIENTATION_RADIUS_PX {
        // Circular window: the half width of this row.
        let half = ((r2 - dy * dy) as f32).sqrt() as isize;
        let yy = (y as isize + dy).clamp(0, img.height as isize - 1) as usize;
        let row = &img.data[yy * img.width..(yy + 1) * img.width];
        let mut row_sum = 0.0;
        for dx in -half..=half {
            let xx = (x as isize + dx).clamp(0, img.width as isize - 1) as usize;
            let v = row[xx];
            m10 += dx as f32 * v;
            row_sum += v;
        }
        m01 += dy as f32 * row_sum;
    }
    m01.atan2(m10)
}

fn describe(img: &GreyImage, x: f32, y: f32, angle: f32, pat: &[[f32; 4]]) -> [u64; 4] {
    let (s, c) = angle.sin_cos();
    let mut desc = [0u64; DESCRIPTOR_WORDS];
    for (k, p) in pat.iter().enumerate() {
        let ax = x + c * p[0] - s * p[1];
        let ay = y + s * p[0] + c * p[1];
        let bx = x + c * p[2] - s * p[3];
        let by = y + s * p[2] + c * p[3];
        // Nearest-pixel tests on the blurred image: as good as bilinear here.
        if img.nearest(ax, ay) < img.nearest(bx, by) {
            desc[k / 64] |= 1u64 << (k % 64);
        }
    }
    desc
}

/// Detect and describe keypoints on the first `params.levels` pyramid levels.
pub(crate) fn detect(pyr: &Pyramid, params: &FeatureParams) -> Vec<Keypoint> {
    let pat = pattern();
    let levels = params.levels.min(pyr.levels.len());
    let per_level: Vec<Vec<Keypoint>> = (0..levels)
        .into_par_iter()
        .map(|l| {
            let img = &pyr.levels[l].image;
            let resp = harris(img);
            // Fewer corners on coarser levels: they cover more area each.
            let budget = (params.max_per_level >> l).max(16);
            let pts = corners(&resp, budget);
            let desc_img = img.blur(&DESCRIPTOR_BLUR);
            let scale = (1u32 << l) as f32;
            pts.into_iter()
                .map(|(x, y)| {
                    let angle = if params.oriented {
                        orientation(&desc_img, x, y)
                    } else {
                        0.0
                    };
                    let desc = describe(&desc_img, x as f32, y as f32, angle, &pat);
                    // Level index -> full-resolution index: x_f = 2^l x + (2^l - 1) / 2.
                    let offset = 0.5 * (scale - 1.0);
                    Keypoint {
                        x_px: scale * x as f32 + offset,
                        y_px: scale * y as f32 + offset,
                        desc,
                    }
                })
                .collect()
        })
        .collect();
    per_level.into_iter().flatten().collect()
}

#[inline]
fn hamming(a: &[u64; 4], b: &[u64; 4]) -> u32 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x ^ y).count_ones())
        .sum()
}

/// Best and second-best distances and the best index.
fn nearest(q: &[u64; 4], set: &[Keypoint]) -> Option<(usize, u32, u32)> {
    let mut best = (usize::MAX, u32::MAX, u32::MAX);
    for (j, k) in set.iter().enumerate() {
        let d = hamming(q, &k.desc);
        if d < best.1 {
            best = (j, d, best.1);
        } else if d < best.2 {
            best.2 = d;
        }
    }
    (best.0 != usize::MAX).then_some(best)
}

/// Mutual nearest neighbours passing the ratio test and a distance cap.
pub(crate) fn match_keypoints(
    a: &[Keypoint],
    b: &[Keypoint],
    params: &FeatureParams,
) -> Vec<Match> {
    let forward: Vec<Option<(usize, u32, u32)>> =
        a.par_iter().map(|k| nearest(&k.desc, b)).collect();
    let backward: Vec<Option<usize>> = b
        .par_iter()
        .map(|k| nearest(&k.desc, a).map(|n| n.0))
        .collect();
    forward
        .iter()
        .enumerate()
        .filter_map(|(i, f)| {
            let (j, d1, d2) = (*f)?;
            let mutual = backward.get(j).copied().flatten() == Some(i);
            let distinct = (d1 as f32) < params.ratio * d2 as f32;
            (mutual && distinct && d1 <= params.max_hamming).then(|| Match {
                a: [a[i].x_px, a[i].y_px],
                b: [b[j].x_px, b[j].y_px],
            })
        })
        .collect()
}

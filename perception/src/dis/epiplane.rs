//! Piecewise-planar refinement under the epipolar geometry (cold calls).
//!
//! With the fundamental matrix `F` of a rigid scene, the match of an
//! a-position `p` lies on its epipolar line and can be written
//! `q ~ H p + rho e'`, with `e'` the epipole in b and `H` a homography
//! compatible with `F`. Over a scene plane the projective parallax `rho` is
//! affine in `p`, so a plane is three numbers `v`, `rho(p) = v . (p, 1)`, and
//! the flow it induces carries the plane's whole projective distortion.
//!
//! The image is cut into overlapping blocks; each block's plane is fitted to
//! the seed flow, then aligned directly to the images by Gauss-Newton on the
//! three parameters (robust weights, block means removed), also starting from
//! its neighbours' planes. A floor close to the camera, whose flow changes by
//! tens of pixels across a block and defeats translational patches, is one
//! plane here. Each pixel then keeps whichever of the planes of the blocks
//! around it, or the incoming flow, explains a small window best, so the
//! stage cannot make a pixel's photometric fit worse than its input.

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::densify::Epipolar;
use super::patch::{coverage, patch_origins};
use crate::fuse::box_sum;
use crate::pyramid::{FlowImage, GreyImage, Level, Tap};

/// Homogeneous coordinates below this are at infinity.
const MIN_W: f32 = 1e-9;
/// Huber threshold of the alignment residuals (grey levels).
const HUBER_GREY: f32 = 10.0;
/// Levenberg damping of the 3x3 normal equations, relative to their trace.
const DAMPING: f32 = 1e-4;
/// A block needs this fraction of its pixels to land inside b.
const MIN_INSIDE_FRACTION: f32 = 0.6;
/// Radius of the per-pixel selection window (px of the level).
const SELECT_RADIUS_PX: usize = 2;
/// Moves whose flow change stays below this stop the Gauss-Newton loop (px of the level).
const CONVERGED_PX: f32 = 0.01;

/// The plane stage of cold calls ([`DisConfig::epiplane`]).
///
/// [`DisConfig::epiplane`]: crate::DisConfig::epiplane
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EpiplaneParams {
    /// Refine cold calls that have an epipolar geometry (see
    /// [`DisConfig::epipolar_min_motion_px`]) with block planes. Default
    /// true.
    ///
    /// [`DisConfig::epipolar_min_motion_px`]: crate::DisConfig::epipolar_min_motion_px
    pub enabled: bool,
    /// Finest level of the stage. Default 1.
    pub finest_level: usize,
    /// Coarsest level of the stage; it runs on every level between the two.
    /// Default 3.
    pub coarsest_level: usize,
    /// Block side (px of the level); blocks overlap by half. Default 12.
    pub block_px: usize,
    /// Gauss-Newton iterations per block and start. Default 2.
    pub iterations: usize,
    /// A candidate plane must lower the selection window's mean absolute
    /// residual by this much (grey levels 0..255) to replace the incoming
    /// flow. Default 0.
    pub min_gain_grey: f32,
    /// Rounds of plane propagation between grid neighbours: a plane travels
    /// one block per round (a floor whose seed is right at one end only);
    /// 1 = neighbours of the first fit only. Default 10.
    pub propagation_rounds: usize,
}

impl Default for EpiplaneParams {
    fn default() -> Self {
        EpiplaneParams {
            enabled: true,
            finest_level: 1,
            coarsest_level: 3,
            block_px: 12,
            iterations: 2,
            min_gain_grey: 0.0,
            propagation_rounds: 10,
        }
    }
}

/// The plane family of an epipolar geometry in full-resolution px.
pub(crate) struct Family {
    h: Matrix3<f32>,
    e: Vector3<f32>,
    centre: [f32; 2],
    inv_norm: f32,
    norm: f32,
}

impl Family {
    pub(crate) fn of(ep: &Epipolar) -> Option<Family> {
        let (f, centre, norm) = ep.parts();
        // e' spans the null space of F^T.
        let svd = f.transpose().svd(false, true);
        let v_t = svd.v_t?;
        let (k, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let e = v_t.row(k).transpose().normalize();
        let ex = Matrix3::new(0.0, -e[2], e[1], e[2], 0.0, -e[0], -e[1], e[0], 0.0);
        let h = ex * f + e * e.transpose();
        let scale = h.norm();
        if !(scale.is_finite() && scale > 0.0 && e.iter().all(|v| v.is_finite())) {
            return None;
        }
        let h = h / scale;
        Some(Family {
            h: h.cast::<f32>(),
            e: e.cast::<f32>(),
            centre: [centre[0] as f32, centre[1] as f32],
            inv_norm: (1.0 / norm) as f32,
            norm: norm as f32,
        })
    }

    /// Normalised homogeneous coordinates of a full-resolution position.
    fn normalised(&self, p: [f32; 2]) -> Vector3<f32> {
        Vector3::new(
            (p[0] - self.centre[0]) * self.inv_norm,
            (p[1] - self.centre[1]) * self.inv_norm,
            1.0,
        )
    }

    /// The parallax of the point of `p`'s epipolar line nearest (in the
    /// homogeneous sense) to the b-position `q`, given `hp = H p`.
    fn rho_of(&self, hp: &[f32; 3], q: [f32; 2]) -> Option<f32> {
        let qn = self.normalised(q);
        let hp = Vector3::new(hp[0], hp[1], hp[2]);
        let a = qn.cross(&hp);
        let b = qn.cross(&self.e);
        let den = b.norm_squared();
        (den > MIN_W).then(|| -a.dot(&b) / den)
    }

    /// Full-resolution b-position of parallax `rho` given `hp = H p`, its
    /// derivative w.r.t. `rho`, and the homogeneous `w` they were divided by
    /// (neither is finite where [`at_infinity`]). No test, so a loop of them
    /// runs in vector lanes.
    #[inline(always)]
    fn project_homogeneous(&self, hp: &[f32; 3], rho: f32) -> ([f32; 2], [f32; 2], f32) {
        let x = hp[0] + rho * self.e[0];
        let y = hp[1] + rho * self.e[1];
        let w = hp[2] + rho * self.e[2];
        let iw = 1.0 / w;
        let q = [
            x * iw * self.norm + self.centre[0],
            y * iw * self.norm + self.centre[1],
        ];
        let dq = [
            (self.e[0] * w - x * self.e[2]) * iw * iw * self.norm,
            (self.e[1] * w - y * self.e[2]) * iw * iw * self.norm,
        ];
        (q, dq, w)
    }
}

/// A homogeneous coordinate this close to zero puts the point at infinity
/// (false for NaN, whose position then fails [`in_view`]).
#[inline(always)]
fn at_infinity(w: f32) -> bool {
    w.abs() < MIN_W
}

/// Per-pixel geometry of one level: normalised coordinates and `H p`, one
/// array per coordinate so that a run of pixels projects in vector lanes.
struct LevelGeometry {
    w: usize,
    scale: f32,
    offset: f32,
    /// Normalised coordinates `(x, y)` of each pixel.
    pn: [Vec<f32>; 2],
    /// `H p` of each pixel, homogeneous.
    hp: [Vec<f32>; 3],
}

impl LevelGeometry {
    fn of(fam: &Family, w: usize, h: usize, level: usize) -> Self {
        let scale = (1u32 << level) as f32;
        let offset = 0.5 * (scale - 1.0);
        let mut pn = [(); 2].map(|_| Vec::with_capacity(w * h));
        let mut hp = [(); 3].map(|_| Vec::with_capacity(w * h));
        for y in 0..h {
            for x in 0..w {
                let p = fam.normalised([scale * x as f32 + offset, scale * y as f32 + offset]);
                let q = fam.h * p;
                for (c, &value) in pn.iter_mut().zip(p.iter()) {
                    c.push(value);
                }
                for (c, &value) in hp.iter_mut().zip(q.iter()) {
                    c.push(value);
                }
            }
        }
        LevelGeometry {
            w,
            scale,
            offset,
            pn,
            hp,
        }
    }

    /// Normalised coordinates of pixel `i`.
    #[inline]
    fn pn(&self, i: usize) -> [f32; 2] {
        [self.pn[0][i], self.pn[1][i]]
    }

    /// `H p` of pixel `i`.
    #[inline]
    fn hp(&self, i: usize) -> [f32; 3] {
        [self.hp[0][i], self.hp[1][i], self.hp[2][i]]
    }

    /// Level b-position of pixel `i` under plane `v`, and its derivative
    /// w.r.t. the parallax (px of the level).
    #[inline]
    fn target(&self, fam: &Family, i: usize, v: &[f32; 3]) -> Option<([f32; 2], [f32; 2])> {
        let (q, dq, w) = self.target_homogeneous(fam, self.pn(i), &self.hp(i), v);
        (!at_infinity(w)).then_some((q, dq))
    }

    /// [`LevelGeometry::target`] of the pixel with normalised coordinates
    /// `p` and `hp = H p`, without its test at infinity.
    #[inline(always)]
    fn target_homogeneous(
        &self,
        fam: &Family,
        p: [f32; 2],
        hp: &[f32; 3],
        v: &[f32; 3],
    ) -> ([f32; 2], [f32; 2], f32) {
        let rho = v[0] * p[0] + v[1] * p[1] + v[2];
        let (q, dq, w) = fam.project_homogeneous(hp, rho);
        (
            [
                (q[0] - self.offset) / self.scale,
                (q[1] - self.offset) / self.scale,
            ],
            [dq[0] / self.scale, dq[1] / self.scale],
            w,
        )
    }
}

/// A block of the level: its pixel range.
#[derive(Clone, Copy)]
struct Block {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

/// A block plane's level b-targets and selection-window mean residuals,
/// row-major over the block.
struct BlockFit {
    targets: Vec<[f32; 2]>,
    means: Vec<f32>,
}

/// Least-squares plane through the parallaxes of the block's pixels.
fn fit_plane(geo: &LevelGeometry, rho: &[f32], blk: &Block) -> Option<[f32; 3]> {
    let mut ata = Matrix3::<f32>::zeros();
    let mut atb = Vector3::<f32>::zeros();
    for y in blk.y0..blk.y1 {
        for x in blk.x0..blk.x1 {
            let i = y * geo.w + x;
            let p = geo.pn(i);
            let r = Vector3::new(p[0], p[1], 1.0);
            ata += r * r.transpose();
            atb += r * rho[i];
        }
    }
    let v = ata.lu().solve(&atb)?;
    v.iter().all(|c| c.is_finite()).then(|| [v[0], v[1], v[2]])
}

/// Whether a level b-position lies inside b.
#[inline(always)]
fn in_view(b: &Level, q: [f32; 2]) -> bool {
    let (bw, bh) = ((b.image.width - 1) as f32, (b.image.height - 1) as f32);
    q[0] >= 0.0 && q[1] >= 0.0 && q[0] <= bw && q[1] <= bh
}

/// The two level images and the geometry every block is aligned under.
#[derive(Clone, Copy)]
struct Scene<'a> {
    a: &'a Level,
    b: &'a Level,
    fam: &'a Family,
    geo: &'a LevelGeometry,
}

/// One pixel of a block that plane `v` maps inside b.
#[derive(Clone, Copy, Debug, Default)]
struct BlockSample {
    /// Pixel index of the level.
    i: usize,
    /// The derivative of its b-position in the parallax (px of the level).
    dq: [f32; 2],
    /// The bilinear tap at its b-position, shared by b's image and its
    /// gradients (all of one size), so the alignment does not recompute it
    /// twice a pixel.
    tap: Tap,
    /// `b(q) - a(p)`, grey.
    diff: f32,
}

/// Pixels of a block row projected together (rows are 12 px by default).
const RUN_LANES: usize = 16;

/// A run of up to [`RUN_LANES`] pixels of one row under a plane: each one's
/// level b-position as the integer parts and fractions of its bilinear tap
/// ([`Tap::split_axis`]), its derivative in the parallax, and whether it lands in
/// b.
struct RunTargets {
    cell: [[f32; RUN_LANES]; 2],
    frac: [[f32; RUN_LANES]; 2],
    dq: [[f32; RUN_LANES]; 2],
    inside: [bool; RUN_LANES],
}

crate::simd::wide_on_avx2! {
    /// [`LevelGeometry::target`] and [`in_view`] of the `n <= RUN_LANES`
    /// pixels from `i0` under plane `v`: the same operations in the same
    /// order, lane by lane.
    fn project_run(cx: &Scene, i0: usize, n: usize, v: &[f32; 3], out: &mut RunTargets) {
        let Scene { b, fam, geo, .. } = *cx;
        // The run's inputs, padded to whole lanes: every lane computes, and
        // the caller reads the first `n`.
        let mut inputs = [[0.0f32; RUN_LANES]; 5];
        let run = i0..i0 + n.min(RUN_LANES);
        let columns = [&geo.pn[0], &geo.pn[1], &geo.hp[0], &geo.hp[1], &geo.hp[2]];
        for (lanes, column) in inputs.iter_mut().zip(columns) {
            let Some(src) = column.get(run.clone()) else {
                out.inside = [false; RUN_LANES];
                return;
            };
            lanes[..src.len()].copy_from_slice(src);
        }
        let [px, py, h0, h1, h2] = &inputs;
        let (width, height) = (b.image.width, b.image.height);
        for l in 0..RUN_LANES {
            let (q, dq, w) = geo.target_homogeneous(fam, [px[l], py[l]], &[h0[l], h1[l], h2[l]], v);
            (out.cell[0][l], out.frac[0][l]) = Tap::split_axis(width, q[0]);
            (out.cell[1][l], out.frac[1][l]) = Tap::split_axis(height, q[1]);
            out.dq[0][l] = dq[0];
            out.dq[1][l] = dq[1];
            out.inside[l] = !at_infinity(w) && in_view(b, q);
        }
    }
}

/// The block's in-view samples under plane `v`, into `out` (reused, its
/// length is no concern of the caller), and their count and mean difference
/// (the shading offset the residuals remove), or `None` when too little of
/// the block lands in b.
fn sample_block(
    cx: &Scene,
    blk: &Block,
    v: &[f32; 3],
    out: &mut Vec<BlockSample>,
) -> Option<(usize, f32)> {
    let Scene { a, b, geo, .. } = *cx;
    let total = (blk.x1 - blk.x0) * (blk.y1 - blk.y0);
    if out.len() < total {
        out.resize(total, BlockSample::default());
    }
    let mut run = RunTargets {
        cell: [[0.0; RUN_LANES]; 2],
        frac: [[0.0; RUN_LANES]; 2],
        dq: [[0.0; RUN_LANES]; 2],
        inside: [false; RUN_LANES],
    };
    let mut m = 0;
    let (mut n, mut sa, mut sb) = (0.0f32, 0.0f32, 0.0f32);
    for y in blk.y0..blk.y1 {
        for x0 in (blk.x0..blk.x1).step_by(RUN_LANES) {
            let i0 = y * geo.w + x0;
            let lanes = RUN_LANES.min(blk.x1 - x0);
            project_run(cx, i0, lanes, v, &mut run);
            for l in 0..lanes {
                if !run.inside[l] {
                    continue;
                }
                let i = i0 + l;
                let va = a.image.data[i];
                let tap = Tap::from_split(
                    b.image.width,
                    b.image.height,
                    (run.cell[0][l], run.frac[0][l]),
                    (run.cell[1][l], run.frac[1][l]),
                );
                let vb = tap.apply(&b.image);
                n += 1.0;
                sa += va;
                sb += vb;
                if let Some(slot) = out.get_mut(m) {
                    *slot = BlockSample {
                        i,
                        dq: [run.dq[0][l], run.dq[1][l]],
                        tap,
                        diff: vb - va,
                    };
                    m += 1;
                }
            }
        }
    }
    (n >= MIN_INSIDE_FRACTION * total as f32).then(|| (m, (sb - sa) / n))
}

/// Robust mean absolute residual of a block under plane `v` (block means
/// removed), or `None` when too little of it lands in b.
fn block_cost(cx: &Scene, blk: &Block, v: &[f32; 3], buf: &mut Vec<BlockSample>) -> Option<f32> {
    let (count, bias) = sample_block(cx, blk, v, buf)?;
    let n = count as f32;
    Some(
        buf[..count]
            .iter()
            .map(|s| (s.diff - bias).abs().min(2.0 * HUBER_GREY))
            .sum::<f32>()
            / n,
    )
}

/// Gauss-Newton alignment of the block's plane, from `v`.
fn align_block(
    cx: &Scene,
    blk: &Block,
    mut v: [f32; 3],
    iterations: usize,
    buf: &mut Vec<BlockSample>,
) -> [f32; 3] {
    let (b, geo) = (cx.b, cx.geo);
    for _ in 0..iterations {
        // Residuals with the block's mean difference removed (shading).
        let Some((count, bias)) = sample_block(cx, blk, &v, buf) else {
            break;
        };
        let mut ata = Matrix3::<f32>::zeros();
        let mut atb = Vector3::<f32>::zeros();
        let mut max_dq = 0.0f32;
        for smp in &buf[..count] {
            let dq = smp.dq;
            // d(residual)/d(rho), then d(rho)/dv = (px, py, 1).
            let g = smp.tap.apply(&b.grad.x) * dq[0] + smp.tap.apply(&b.grad.y) * dq[1];
            let p = geo.pn(smp.i);
            let r = smp.diff - bias;
            let wgt = if r.abs() <= HUBER_GREY {
                1.0
            } else {
                HUBER_GREY / r.abs()
            };
            let j = Vector3::new(g * p[0], g * p[1], g);
            ata += wgt * j * j.transpose();
            atb += wgt * j * r;
            max_dq = max_dq.max(dq[0].abs() + dq[1].abs());
        }
        let damping = DAMPING * ata.trace().max(f32::MIN_POSITIVE);
        for k in 0..3 {
            ata[(k, k)] += damping;
        }
        let Some(step) = ata.lu().solve(&atb) else {
            break;
        };
        if !step.iter().all(|s| s.is_finite()) {
            break;
        }
        v = [v[0] - step[0], v[1] - step[1], v[2] - step[2]];
        // The largest parallax change over the block, as a flow change.
        let drho = step[0].abs() + step[1].abs() + step[2].abs();
        if drho * max_dq < CONVERGED_PX {
            break;
        }
    }
    v
}

/// Refine `flow` (px of `level`) with block planes aligned to the images.
/// Returns `None` (leave the flow as it is) when the geometry is degenerate.
pub(crate) fn refine(
    a: &Level,
    b: &Level,
    level: usize,
    flow: &FlowImage,
    epipolar: &Epipolar,
    params: &EpiplaneParams,
) -> Option<FlowImage> {
    let fam = Family::of(epipolar)?;
    let (w, h) = (a.image.width, a.image.height);
    let size = params.block_px.min(w).min(h);
    // The samples' taps serve b's image and both gradients: one size.
    let like_a = |g: &GreyImage| g.width == w && g.height == h;
    if size < 4 || !like_a(&b.image) || !like_a(&b.grad.x) || !like_a(&b.grad.y) {
        return None;
    }
    let geo = LevelGeometry::of(&fam, w, h, level);
    let rho: Vec<f32> = (0..w * h)
        .map(|i| {
            let q = [
                geo.scale * ((i % w) as f32 + flow.u.data[i]) + geo.offset,
                geo.scale * ((i / w) as f32 + flow.v.data[i]) + geo.offset,
            ];
            fam.rho_of(&geo.hp(i), q).unwrap_or(0.0)
        })
        .collect();
    let stride = (size / 2).max(1);
    let (xs, ys) = (
        patch_origins(w, size, stride),
        patch_origins(h, size, stride),
    );
    let blocks: Vec<Block> = ys
        .iter()
        .flat_map(|&y0| {
            xs.iter().map(move |&x0| Block {
                x0,
                y0,
                x1: x0 + size,
                y1: y0 + size,
            })
        })
        .collect();
    let cx = Scene {
        a,
        b,
        fam: &fam,
        geo: &geo,
    };
    // Pass 1: each block from its own seed plane.
    let first: Vec<Option<([f32; 3], f32)>> = blocks
        .par_iter()
        .map(|blk| {
            let mut buf = Vec::with_capacity(size * size);
            let v0 = fit_plane(&geo, &rho, blk)?;
            let v = align_block(&cx, blk, v0, params.iterations, &mut buf);
            let c = block_cost(&cx, blk, &v, &mut buf)?;
            Some((v, c))
        })
        .collect();
    // Then rounds of propagation: each block also tries its grid
    // neighbours' planes of the previous round (a surface whose seed was wrong
    // in one block but right in another). Every round reads only the last
    // one, so the result does not depend on the thread count.
    //
    // A block's cost never rises from one round to the next, so a neighbour
    // plane it already tried (one that did not change in the last round)
    // loses again: only planes that changed are tried, with the same result.
    let nx = xs.len();
    let mut current = first;
    let mut moved = vec![true; blocks.len()];
    for _ in 0..params.propagation_rounds.max(1) {
        let next: Vec<Option<([f32; 3], f32)>> = (0..blocks.len())
            .into_par_iter()
            .map(|k| {
                let blk = &blocks[k];
                let mut buf = Vec::with_capacity(size * size);
                let mut best = current[k];
                let (bx, by) = ((k % nx) as isize, (k / nx) as isize);
                for (dx, dy) in [(-1isize, 0isize), (1, 0), (0, -1), (0, 1)] {
                    let (qx, qy) = (bx + dx, by + dy);
                    if qx < 0 || qy < 0 || qx >= nx as isize || qy >= ys.len() as isize {
                        continue;
                    }
                    let q = qy as usize * nx + qx as usize;
                    if !moved[q] {
                        continue;
                    }
                    let Some((vn, _)) = current[q] else {
                        continue;
                    };
                    // Align only from a neighbour plane that already fits
                    // this block better: most neighbours agree or lose, and
                    // each alignment costs as much as ten cost evaluations.
                    let Some(cn) = block_cost(&cx, blk, &vn, &mut buf) else {
                        continue;
                    };
                    if best.is_some_and(|(_, bc)| cn >= bc) {
                        continue;
                    }
                    let v = align_block(&cx, blk, vn, params.iterations, &mut buf);
                    let (v, c) = match block_cost(&cx, blk, &v, &mut buf) {
                        Some(c) if c < cn => (v, c),
                        _ => (vn, cn),
                    };
                    if best.is_none_or(|(_, bc)| c < bc) {
                        best = Some((v, c));
                    }
                }
                best
            })
            .collect();
        moved = next.iter().zip(&current).map(|(n, c)| n != c).collect();
        current = next;
        if !moved.contains(&true) {
            break;
        }
    }
    let planes: Vec<Option<[f32; 3]>> = current.iter().map(|p| p.map(|(v, _)| v)).collect();
    // Per pixel: the incoming flow or a covering block's plane, whichever
    // explains the selection window best. Residual images are computed once
    // (for the incoming flow over the whole level, for each plane over its
    // block) and box-averaged, so a pixel's choice costs a few lookups.
    let r = SELECT_RADIUS_PX;
    let residual_at = |i: usize, q: [f32; 2]| -> Option<f32> {
        in_view(b, q).then(|| (b.image.sample(q[0], q[1]) - a.image.data[i]).abs())
    };
    // Window means of a residual image of `rw x rh` (None = no sample).
    let window_means = |res: &[Option<f32>], rw: usize, rh: usize| -> Vec<f32> {
        let vals: Vec<f32> = res.iter().map(|v| v.unwrap_or(0.0)).collect();
        let counts: Vec<f32> = res
            .iter()
            .map(|v| f32::from(u8::from(v.is_some())))
            .collect();
        let s = box_sum(&vals, rw, rh, r);
        let n = box_sum(&counts, rw, rh, r);
        s.iter()
            .zip(&n)
            .map(|(s, n)| if *n > 0.5 { s / n } else { f32::INFINITY })
            .collect()
    };
    let own: Vec<Option<f32>> = (0..w * h)
        .into_par_iter()
        .map(|i| {
            let q = [
                (i % w) as f32 + flow.u.data[i],
                (i / w) as f32 + flow.v.data[i],
            ];
            residual_at(i, q)
        })
        .collect();
    let own_mean = window_means(&own, w, h);
    // Per block: its plane's targets and window means over the block.
    let block_fits: Vec<Option<BlockFit>> = blocks
        .par_iter()
        .zip(planes.par_iter())
        .map(|(blk, v)| {
            let v = (*v)?;
            let (bw_, bh_) = (blk.x1 - blk.x0, blk.y1 - blk.y0);
            let mut targets = Vec::with_capacity(bw_ * bh_);
            let mut res = Vec::with_capacity(bw_ * bh_);
            for y in blk.y0..blk.y1 {
                for x in blk.x0..blk.x1 {
                    let i = y * w + x;
                    match geo.target(&fam, i, &v) {
                        Some((q, _)) if q[0].is_finite() && q[1].is_finite() => {
                            targets.push(q);
                            res.push(residual_at(i, q));
                        }
                        _ => {
                            targets.push([f32::NAN; 2]);
                            res.push(None);
                        }
                    }
                }
            }
            let means = window_means(&res, bw_, bh_);
            Some(BlockFit { targets, means })
        })
        .collect();
    let (cover_x, cover_y) = (coverage(&xs, size, w), coverage(&ys, size, h));
    let mut out = flow.clone();
    out.u
        .data
        .par_iter_mut()
        .zip(out.v.data.par_iter_mut())
        .enumerate()
        .for_each(|(i, (ou, ov))| {
            let (x, y) = (i % w, i / w);
            let mut best_cost = own_mean[i] - params.min_gain_grey;
            let mut best: Option<[f32; 2]> = None;
            for ky in cover_y[y].0..cover_y[y].1 {
                for kx in cover_x[x].0..cover_x[x].1 {
                    let k = ky * nx + kx;
                    let Some(fit) = &block_fits[k] else {
                        continue;
                    };
                    let blk = &blocks[k];
                    let j = (y - blk.y0) * (blk.x1 - blk.x0) + (x - blk.x0);
                    if fit.means[j] < best_cost {
                        best_cost = fit.means[j];
                        best = Some(fit.targets[j]);
                    }
                }
            }
            if let Some(q) = best {
                *ou = q[0] - x as f32;
                *ov = q[1] - y as f32;
            }
        });
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A known rigid motion: the parallax of a true match maps back onto it.
    #[test]
    fn parallax_round_trip_matches_the_motion() {
        use nalgebra::{Rotation3, Vector3 as V3};
        // Normalised coordinates (centre subtracted, divided by 256) are
        // calibrated ones for a focal length of 256 px.
        let (f_px, c) = (256.0f64, [256.0f64, 192.0]);
        let r = Rotation3::from_euler_angles(0.05, -0.2, 0.1);
        let t = V3::new(0.3, -0.1, 0.25);
        let tx = Matrix3::new(0.0, -t[2], t[1], t[2], 0.0, -t[0], -t[1], t[0], 0.0);
        let ep = Epipolar::from_matrix(tx * r.matrix(), c);
        let fam = Family::of(&ep).expect("geometry");
        for (x, y, z) in [(0.3, 0.2, 2.0), (-0.5, 0.4, 1.2), (0.1, -0.3, 4.0)] {
            let pa = V3::new(x, y, z);
            let pb = r * pa + t;
            let p = [f_px * x / z + c[0], f_px * y / z + c[1]];
            let q = [f_px * pb[0] / pb[2] + c[0], f_px * pb[1] / pb[2] + c[1]];
            let hp = fam.h * fam.normalised([p[0] as f32, p[1] as f32]);
            let hp = [hp[0], hp[1], hp[2]];
            let rho = fam.rho_of(&hp, [q[0] as f32, q[1] as f32]).expect("rho");
            let (back, _, w) = fam.project_homogeneous(&hp, rho);
            assert!(!at_infinity(w));
            assert!(
                (f64::from(back[0]) - q[0]).abs() < 0.05
                    && (f64::from(back[1]) - q[1]).abs() < 0.05,
                "{back:?} vs {q:?}"
            );
        }
    }

    /// `sample_block`'s lanes give each sample exactly what the per-pixel
    /// `LevelGeometry::target`, `in_view` and `Tap::new` give, bit for bit,
    /// for blocks inside the image, across its border and with rows longer
    /// than one run of lanes.
    #[test]
    fn lane_samples_equal_the_per_pixel_projection() {
        use crate::pyramid::Pyramid;
        use nalgebra::Rotation3;
        let (w, h) = (40usize, 30usize);
        let grey = |seed: usize| GreyImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| ((i * 7919 + seed * 104_729) % 251) as f32 * 0.9)
                .collect(),
        };
        let (pa, pb) = (
            Pyramid::build(&grey(1), 1, 8),
            Pyramid::build(&grey(2), 1, 8),
        );
        let (a, b) = (&pa.levels[0], &pb.levels[0]);
        let r = Rotation3::from_euler_angles(0.02, -0.05, 0.03);
        let t = Vector3::new(0.2f64, -0.05, 0.1);
        let tx = Matrix3::new(0.0, -t[2], t[1], t[2], 0.0, -t[0], -t[1], t[0], 0.0);
        let ep = Epipolar::from_matrix(tx * r.matrix(), [20.0, 15.0]);
        let fam = Family::of(&ep).expect("geometry");
        let geo = LevelGeometry::of(&fam, w, h, 0);
        let cx = Scene {
            a,
            b,
            fam: &fam,
            geo: &geo,
        };
        let blocks = [
            Block {
                x0: 4,
                y0: 3,
                x1: 16,
                y1: 15,
            },
            Block {
                x0: 0,
                y0: 0,
                x1: 12,
                y1: 12,
            },
            Block {
                x0: 28,
                y0: 18,
                x1: 40,
                y1: 30,
            },
            Block {
                x0: 1,
                y0: 2,
                x1: 39,
                y1: 6,
            },
        ];
        // Planes fitted to small shifts, so that most of a block lands in b.
        let planes: Vec<[f32; 3]> = [[1.5f32, -0.7], [-3.2, 2.1], [0.4, 0.9]]
            .iter()
            .filter_map(|d| {
                let rho: Vec<f32> = (0..w * h)
                    .map(|i| {
                        let q = [(i % w) as f32 + d[0], (i / w) as f32 + d[1]];
                        fam.rho_of(&geo.hp(i), q).unwrap_or(0.0)
                    })
                    .collect();
                fit_plane(
                    &geo,
                    &rho,
                    &Block {
                        x0: 0,
                        y0: 0,
                        x1: w,
                        y1: h,
                    },
                )
            })
            .collect();
        assert_eq!(planes.len(), 3);
        let mut buf = Vec::new();
        let mut compared = 0;
        for blk in &blocks {
            for v in &planes {
                let mut expected = Vec::new();
                for y in blk.y0..blk.y1 {
                    for x in blk.x0..blk.x1 {
                        let i = y * w + x;
                        let Some((q, dq)) = geo.target(&fam, i, v) else {
                            continue;
                        };
                        if in_view(b, q) {
                            let tap = Tap::new(w, h, q[0], q[1]);
                            expected.push((i, dq, tap.apply(&b.image) - a.image.data[i]));
                        }
                    }
                }
                let got = sample_block(&cx, blk, v, &mut buf);
                let total = (blk.x1 - blk.x0) * (blk.y1 - blk.y0);
                if (expected.len() as f32) < MIN_INSIDE_FRACTION * total as f32 {
                    assert!(got.is_none());
                    continue;
                }
                let (count, _) = got.expect("enough of the block lands in b");
                assert_eq!(count, expected.len());
                for (s, &(i, dq, diff)) in buf[..count].iter().zip(&expected) {
                    assert_eq!(s.i, i);
                    assert_eq!(s.dq.map(f32::to_bits), dq.map(f32::to_bits));
                    assert_eq!(s.diff.to_bits(), diff.to_bits());
                    assert_eq!(s.tap.apply(&b.grad.x).to_bits(), {
                        let q = geo.target(&fam, i, v).expect("target").0;
                        Tap::new(w, h, q[0], q[1]).apply(&b.grad.x).to_bits()
                    });
                }
                compared += count;
            }
        }
        assert!(compared > 300, "only {compared} samples compared");
    }

    #[test]
    fn half_overlapping_blocks_cover_the_axis() {
        let o = patch_origins(50, 16, 8);
        assert_eq!(o.first(), Some(&0));
        assert_eq!(o.last(), Some(&34));
        assert!(o.windows(2).all(|w| w[1] - w[0] <= 8));
    }
}

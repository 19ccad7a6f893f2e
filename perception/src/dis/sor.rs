//! The red-black SOR solver of the variational step, on a parity-split
//! layout.
//!
//! A red-black sweep updates every other pixel of a row, so in row-major
//! order its loads and stores stride by two and do not vectorise. Here every
//! per-pixel array keeps each row as its even columns followed by its odd
//! ones ([`Layout`]): the pixels one colour updates in a row are then
//! contiguous, their left and right neighbours are the contiguous run of the
//! other half of the row, and those above and below sit at the same index of
//! the adjacent rows. Each pixel computes exactly what the row-major solver
//! did, in the same order, so the results are the same bits.

use rayon::prelude::*;

use crate::pyramid::ROWS_PER_CHUNK;
use crate::simd::wide_on_avx2;

/// The parity-split order of a `width` x `height` image: row `y` holds
/// columns `0, 2, 4, ...` then `1, 3, 5, ...`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Layout {
    pub width: usize,
    pub height: usize,
    /// Even columns per row (the odd half starts here).
    pub even: usize,
}

impl Layout {
    pub(crate) fn new(width: usize, height: usize) -> Layout {
        Layout {
            width,
            height,
            even: width.div_ceil(2),
        }
    }

    /// Index within a row of column `x`.
    #[inline]
    pub(crate) fn slot(&self, x: usize) -> usize {
        if x.is_multiple_of(2) {
            x / 2
        } else {
            self.even + x / 2
        }
    }

    /// Column of index `j` within a row.
    #[inline]
    pub(crate) fn column(&self, j: usize) -> usize {
        if j < self.even {
            2 * j
        } else {
            2 * (j - self.even) + 1
        }
    }

    /// `values` (row-major) in this order.
    pub(crate) fn split(&self, values: &[f32]) -> Vec<f32> {
        let w = self.width;
        let mut out = Vec::with_capacity(values.len());
        for src in values.chunks_exact(w) {
            out.extend(src.iter().step_by(2));
            out.extend(src.iter().skip(1).step_by(2));
        }
        out
    }

    /// `values` (in this order) back in row-major order.
    pub(crate) fn merge(&self, values: &[f32]) -> Vec<f32> {
        let (w, even) = (self.width, self.even);
        let mut out = vec![0.0; values.len()];
        for (src, dst) in values.chunks_exact(w).zip(out.chunks_exact_mut(w)) {
            let (evens, odds) = src.split_at(even);
            for (d, &s) in dst.iter_mut().step_by(2).zip(evens) {
                *d = s;
            }
            for (d, &s) in dst.iter_mut().skip(1).step_by(2).zip(odds) {
                *d = s;
            }
        }
        out
    }
}

/// Per-pixel linearised data term `A [du dv]^T + b`, one plane per entry.
pub(crate) struct DataTerms {
    pub a11: Vec<f32>,
    pub a12: Vec<f32>,
    pub a22: Vec<f32>,
    pub b1: Vec<f32>,
    pub b2: Vec<f32>,
}

impl DataTerms {
    pub(crate) fn zeros(n: usize) -> DataTerms {
        DataTerms {
            a11: vec![0.0; n],
            a12: vec![0.0; n],
            a22: vec![0.0; n],
            b1: vec![0.0; n],
            b2: vec![0.0; n],
        }
    }
}

/// What one sweep reads, all in the [`Layout`] order: the flow the
/// increment is added to, the data terms and the smoothness weights of the
/// edges to the right of (`wx`) and below (`wy`) each pixel.
pub(crate) struct System<'a> {
    pub layout: Layout,
    pub fu: &'a [f32],
    pub fv: &'a [f32],
    pub data: &'a DataTerms,
    pub wx: &'a [f32],
    pub wy: &'a [f32],
    /// Smoothness weight.
    pub alpha: f32,
    /// Over-relaxation factor.
    pub omega: f32,
}

/// The over-relaxed Gauss-Seidel update of one pixel's increment `old`,
/// given its data term `[a11, a12, a22, b1, b2]` and its neighbours'
/// smoothness weight sum and weighted differences `[sum_w, sum_u, sum_v]`.
#[inline(always)]
fn relaxed(d: [f32; 5], sums: [f32; 3], old: (f32, f32), a: f32, omega: f32) -> (f32, f32) {
    let [a11, a12, a22, b1, b2] = d;
    let [sum_w, sum_u, sum_v] = sums;
    let (old_u, old_v) = old;
    let nu = (a * sum_u - b1 - a12 * old_v) / (a11 + a * sum_w + f32::EPSILON);
    let nu = (1.0 - omega) * old_u + omega * nu;
    let nv = (a * sum_v - b2 - a12 * nu) / (a22 + a * sum_w + f32::EPSILON);
    let nv = (1.0 - omega) * old_v + omega * nv;
    (nu, nv)
}

/// Where one row's interior run starts, as indices within the row: `own`
/// for the run itself (and in the rows above and below), `right` and `left`
/// for its neighbours x + 1 and x - 1, which lie in the other half of the
/// row, the half that starts at `side_start`.
#[derive(Clone, Copy)]
struct Run {
    /// Start of the row in the image arrays.
    row: usize,
    width: usize,
    own: usize,
    right: usize,
    left: usize,
    side_start: usize,
    /// Pixels in the run.
    n: usize,
}

/// `n` values of `v` from `start`.
#[inline(always)]
fn run_slice(v: &[f32], start: usize, n: usize) -> &[f32] {
    &v[start..start + n]
}

wide_on_avx2! {
/// The interior pixels of one row's colour, each with all four neighbours:
/// `own_*` hold the run's increments (from its first pixel), `side` the
/// row's other half, `up` and `down` the increments of the adjacent rows.
fn interior_run(
    sys: &System,
    run: Run,
    own_u: &mut [f32],
    own_v: &mut [f32],
    side: (&[f32], &[f32]),
    up: (&[f32], &[f32]),
    down: (&[f32], &[f32]),
) {
    let Run {
        row,
        width,
        own: o,
        right: r,
        left: l,
        side_start,
        n,
    } = run;
    let (above, below) = (row - width, row + width);
    // Every slice cut to the run's length, so the loop has no bounds checks.
    let cut = |v, start| run_slice(v, start, n);
    // The increments come as arguments of their own: passed in a tuple,
    // the loop no longer vectorised (about 2.7% more instructions for the
    // whole variational step).
    let (own_u, own_v) = (&mut own_u[..n], &mut own_v[..n]);
    let (fu, fv, d) = (sys.fu, sys.fv, sys.data);
    let (fu_c, fv_c) = (cut(fu, row + o), cut(fv, row + o));
    let (fu_r, fv_r) = (cut(fu, row + r), cut(fv, row + r));
    let (fu_l, fv_l) = (cut(fu, row + l), cut(fv, row + l));
    let (fu_d, fv_d) = (cut(fu, below + o), cut(fv, below + o));
    let (fu_up, fv_up) = (cut(fu, above + o), cut(fv, above + o));
    let (sr, sl) = (r - side_start, l - side_start);
    let (du_r, dv_r) = (cut(side.0, sr), cut(side.1, sr));
    let (du_l, dv_l) = (cut(side.0, sl), cut(side.1, sl));
    let (du_d, dv_d) = (cut(down.0, o), cut(down.1, o));
    let (du_up, dv_up) = (cut(up.0, o), cut(up.1, o));
    let (wr, wl) = (cut(sys.wx, row + o), cut(sys.wx, row + l));
    let (wd, wu) = (cut(sys.wy, row + o), cut(sys.wy, above + o));
    let (a11, a12, a22) = (cut(&d.a11, row + o), cut(&d.a12, row + o), cut(&d.a22, row + o));
    let (b1, b2) = (cut(&d.b1, row + o), cut(&d.b2, row + o));
    let (a, omega) = (sys.alpha, sys.omega);
    for k in 0..n {
        let (u0, v0) = (fu_c[k], fv_c[k]);
        let mut sum_w = 0.0;
        let mut sum_u = 0.0;
        let mut sum_v = 0.0;
        sum_w += wr[k];
        sum_u += wr[k] * (fu_r[k] + du_r[k] - u0);
        sum_v += wr[k] * (fv_r[k] + dv_r[k] - v0);
        sum_w += wl[k];
        sum_u += wl[k] * (fu_l[k] + du_l[k] - u0);
        sum_v += wl[k] * (fv_l[k] + dv_l[k] - v0);
        sum_w += wd[k];
        sum_u += wd[k] * (fu_d[k] + du_d[k] - u0);
        sum_v += wd[k] * (fv_d[k] + dv_d[k] - v0);
        sum_w += wu[k];
        sum_u += wu[k] * (fu_up[k] + du_up[k] - u0);
        sum_v += wu[k] * (fv_up[k] + dv_up[k] - v0);
        let d = [a11[k], a12[k], a22[k], b1[k], b2[k]];
        (own_u[k], own_v[k]) = relaxed(d, [sum_w, sum_u, sum_v], (own_u[k], own_v[k]), a, omega);
    }
}
}

/// One colour of a red-black SOR sweep of the increment `(du, dv)`, in
/// place. A pixel of colour `colour` (`(x + y) % 2 == colour`) reads only
/// its own value and its four neighbours, all of the other colour, so
/// updating in place gives exactly what updating a copy would, whatever the
/// thread count. Each parallel chunk of rows reads the rows just outside it
/// from a snapshot taken before the sweep (their other-colour pixels, the
/// only ones it reads, do not change during it).
pub(crate) fn sor_phase(sys: &System, du: &mut [f32], dv: &mut [f32], colour: usize) {
    let (w, h) = (sys.layout.width, sys.layout.height);
    let chunks = h.div_ceil(ROWS_PER_CHUNK);
    let row_of = |img: &[f32], y: Option<usize>| -> Vec<f32> {
        y.filter(|&y| y < h)
            .map_or_else(Vec::new, |y| img[y * w..(y + 1) * w].to_vec())
    };
    // (above, below) rows of each chunk, for u and for v.
    let halo: Vec<[Vec<f32>; 4]> = (0..chunks)
        .map(|c| {
            let above = (c * ROWS_PER_CHUNK).checked_sub(1);
            let below = Some((c + 1) * ROWS_PER_CHUNK);
            [
                row_of(du, above),
                row_of(du, below),
                row_of(dv, above),
                row_of(dv, below),
            ]
        })
        .collect();
    du.par_chunks_mut(w * ROWS_PER_CHUNK)
        .zip(dv.par_chunks_mut(w * ROWS_PER_CHUNK))
        .zip(halo.par_iter())
        .enumerate()
        .for_each(|(c, ((cu, cv), [up_u0, down_u0, up_v0, down_v0]))| {
            let rows = cu.len() / w;
            for ry in 0..rows {
                let y = c * ROWS_PER_CHUNK + ry;
                let (before_u, rest_u) = cu.split_at_mut(ry * w);
                let (row_u, after_u) = rest_u.split_at_mut(w);
                let (before_v, rest_v) = cv.split_at_mut(ry * w);
                let (row_v, after_v) = rest_v.split_at_mut(w);
                let (up_u, up_v) = if ry == 0 {
                    (up_u0.as_slice(), up_v0.as_slice())
                } else {
                    (&before_u[(ry - 1) * w..], &before_v[(ry - 1) * w..])
                };
                let (down_u, down_v) = if ry + 1 == rows {
                    (down_u0.as_slice(), down_v0.as_slice())
                } else {
                    (&after_u[..w], &after_v[..w])
                };
                let rows = Rows {
                    up: (up_u, up_v),
                    down: (down_u, down_v),
                };
                sweep_row(sys, y, colour, (row_u, row_v), rows);
            }
        });
}

/// The increment's rows above and below the one being swept (empty slices
/// outside the image).
struct Rows<'a> {
    up: (&'a [f32], &'a [f32]),
    down: (&'a [f32], &'a [f32]),
}

/// Sweep colour `colour` of row `y`: the interior run vectorised, the
/// pixels on the image border one by one.
fn sweep_row(
    sys: &System,
    y: usize,
    colour: usize,
    (row_u, row_v): (&mut [f32], &mut [f32]),
    rows: Rows,
) {
    let l = sys.layout;
    let (w, h, even) = (l.width, l.height, l.even);
    let parity = (y + colour) % 2;
    let i0 = y * w;
    let (up_u, up_v) = rows.up;
    let (down_u, down_v) = rows.down;
    let interior_row = y > 0 && y + 1 < h && w >= 3;
    // Interior columns x = 2k + parity in 1..=w-2.
    let (k_first, k_end) = if parity == 0 {
        (1, (w.saturating_sub(2)) / 2 + 1)
    } else {
        (0, (w.saturating_sub(3)) / 2 + 1)
    };
    if interior_row && k_end > k_first {
        let n = k_end - k_first;
        // Row indices of the run, and of its right (x + 1) and left (x - 1)
        // neighbours in the other half of the row.
        let (own, right, left) = if parity == 0 {
            (k_first, even + k_first, even + k_first - 1)
        } else {
            (even + k_first, k_first + 1, k_first)
        };
        let (first_u, second_u) = row_u.split_at_mut(even);
        let (first_v, second_v) = row_v.split_at_mut(even);
        // The run in one half; its left and right neighbours, which this
        // sweep does not change, in the other.
        let (own_u, own_v, side_u, side_v, own_start, side_start) = if parity == 0 {
            (first_u, first_v, &*second_u, &*second_v, 0, even)
        } else {
            (second_u, second_v, &*first_u, &*first_v, even, 0)
        };
        let run = Run {
            row: i0,
            width: w,
            own,
            right,
            left,
            side_start,
            n,
        };
        let start = own - own_start;
        interior_run(
            sys,
            run,
            &mut own_u[start..],
            &mut own_v[start..],
            (side_u, side_v),
            rows.up,
            rows.down,
        );
    }
    // The rest of the row's colour: its end pixels on interior rows, every
    // pixel on the first and last rows.
    // (The pixels of one colour do not read each other: any order gives
    // the same values.)
    let mut update = |x: usize| {
        let j = l.slot(x);
        let i = i0 + j;
        let (u0, v0) = (sys.fu[i], sys.fv[i]);
        let mut sum_w = 0.0;
        let mut sum_u = 0.0;
        let mut sum_v = 0.0;
        let mut add = |k: usize, wt: f32, dk_u: f32, dk_v: f32| {
            sum_w += wt;
            sum_u += wt * (sys.fu[k] + dk_u - u0);
            sum_v += wt * (sys.fv[k] + dk_v - v0);
        };
        if x + 1 < w {
            let jr = l.slot(x + 1);
            add(i0 + jr, sys.wx[i], row_u[jr], row_v[jr]);
        }
        if x > 0 {
            let jl = l.slot(x - 1);
            add(i0 + jl, sys.wx[i0 + jl], row_u[jl], row_v[jl]);
        }
        if y + 1 < h {
            add(i + w, sys.wy[i], down_u[j], down_v[j]);
        }
        if y > 0 {
            add(i - w, sys.wy[i - w], up_u[j], up_v[j]);
        }
        let d = sys.data;
        let term = [d.a11[i], d.a12[i], d.a22[i], d.b1[i], d.b2[i]];
        (row_u[j], row_v[j]) = relaxed(
            term,
            [sum_w, sum_u, sum_v],
            (row_u[j], row_v[j]),
            sys.alpha,
            sys.omega,
        );
    };
    if interior_row {
        if parity == 0 {
            update(0);
        }
        if (w - 1) % 2 == parity {
            update(w - 1);
        }
    } else {
        for x in (parity..w).step_by(2) {
            update(x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plain row-major red-black sweep, pixel by pixel with a branch per
    /// neighbour: what the split solver must reproduce bit for bit.
    fn reference_phase(
        (w, h): (usize, usize),
        (fu, fv): (&[f32], &[f32]),
        d: &DataTerms,
        (wx, wy): (&[f32], &[f32]),
        (du, dv): (&mut [f32], &mut [f32]),
        colour: usize,
        (a, omega): (f32, f32),
    ) {
        for y in 0..h {
            for x in ((y + colour) % 2..w).step_by(2) {
                let i = y * w + x;
                let (u0, v0) = (fu[i], fv[i]);
                let (mut sw, mut su, mut sv) = (0.0, 0.0, 0.0);
                let mut add = |j: usize, wt: f32| {
                    sw += wt;
                    su += wt * (fu[j] + du[j] - u0);
                    sv += wt * (fv[j] + dv[j] - v0);
                };
                if x + 1 < w {
                    add(i + 1, wx[i]);
                }
                if x > 0 {
                    add(i - 1, wx[i - 1]);
                }
                if y + 1 < h {
                    add(i + w, wy[i]);
                }
                if y > 0 {
                    add(i - w, wy[i - w]);
                }
                let term = [d.a11[i], d.a12[i], d.a22[i], d.b1[i], d.b2[i]];
                (du[i], dv[i]) = relaxed(term, [sw, su, sv], (du[i], dv[i]), a, omega);
            }
        }
    }

    fn noise(n: usize, seed: u32, scale: f32) -> Vec<f32> {
        // A small integer hash: deterministic, no dependency.
        (0..n as u32)
            .map(|i| {
                let mut x = i.wrapping_mul(2_654_435_761) ^ seed.wrapping_mul(40_503);
                x ^= x >> 13;
                x = x.wrapping_mul(1_274_126_177);
                scale * ((x >> 8) as f32 / (1u32 << 24) as f32 - 0.5)
            })
            .collect()
    }

    #[test]
    fn split_and_merge_are_inverse() {
        for (w, h) in [(1, 3), (2, 2), (5, 3), (8, 4)] {
            let l = Layout::new(w, h);
            let v = noise(w * h, 1, 1.0);
            assert_eq!(l.merge(&l.split(&v)), v);
            for x in 0..w {
                assert_eq!(l.column(l.slot(x)), x);
            }
        }
    }

    #[test]
    fn sweeps_equal_the_row_major_solver_bit_for_bit() {
        // Odd and even widths, heights across chunk borders, tiny images.
        for (w, h) in [(37, 21), (40, 17), (3, 3), (2, 5), (1, 4), (9, 1)] {
            let n = w * h;
            let l = Layout::new(w, h);
            let (fu, fv) = (noise(n, 2, 4.0), noise(n, 3, 4.0));
            let d = DataTerms {
                a11: noise(n, 4, 2.0).iter().map(|v| v.abs() + 0.1).collect(),
                a12: noise(n, 5, 0.5),
                a22: noise(n, 6, 2.0).iter().map(|v| v.abs() + 0.1).collect(),
                b1: noise(n, 7, 1.0),
                b2: noise(n, 8, 1.0),
            };
            let (wx, wy) = (noise(n, 9, 2.0), noise(n, 10, 2.0));
            let (wx, wy): (Vec<f32>, Vec<f32>) = (
                wx.iter().map(|v| v.abs()).collect(),
                wy.iter().map(|v| v.abs()).collect(),
            );
            let (mut ru, mut rv) = (vec![0.0; n], vec![0.0; n]);
            let split_d = DataTerms {
                a11: l.split(&d.a11),
                a12: l.split(&d.a12),
                a22: l.split(&d.a22),
                b1: l.split(&d.b1),
                b2: l.split(&d.b2),
            };
            let (sfu, sfv, swx, swy) = (l.split(&fu), l.split(&fv), l.split(&wx), l.split(&wy));
            let sys = System {
                layout: l,
                fu: &sfu,
                fv: &sfv,
                data: &split_d,
                wx: &swx,
                wy: &swy,
                alpha: 10.0,
                omega: 1.6,
            };
            let (mut su, mut sv) = (vec![0.0; n], vec![0.0; n]);
            for _ in 0..3 {
                for colour in 0..2 {
                    let (f, wts) = ((&fu[..], &fv[..]), (&wx[..], &wy[..]));
                    reference_phase((w, h), f, &d, wts, (&mut ru, &mut rv), colour, (10.0, 1.6));
                    sor_phase(&sys, &mut su, &mut sv, colour);
                }
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&l.merge(&su)), bits(&ru), "u, {w}x{h}");
            assert_eq!(bits(&l.merge(&sv)), bits(&rv), "v, {w}x{h}");
        }
    }
}

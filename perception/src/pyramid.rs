//! Single-channel float images, Gaussian pyramids, gradients and sampling.
//!
//! Coordinates are pixel indices: sample `(x, y)` is the centre of pixel
//! `(x, y)` (the env's continuous coordinate minus 0.5). A coarse pixel `i`
//! covers fine pixels `2i` and `2i + 1`, so fine index `x_f = 2 x_c + 0.5`.

use rayon::prelude::*;

/// Rows per parallel work item: fixed so results never depend on the thread count.
pub(crate) const ROWS_PER_CHUNK: usize = 8;

/// A row-major single-channel f32 image.
#[derive(Clone, Debug, PartialEq)]
pub struct GreyImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` values, top row first.
    pub data: Vec<f32>,
}

/// The `[1 3 3 1] / 8` taps of [`GreyImage::downsample`], per axis.
pub(crate) const DOWNSAMPLE_TAPS: [f32; 4] = [0.125, 0.375, 0.375, 0.125];

impl GreyImage {
    /// A zero image.
    pub fn zeros(width: usize, height: usize) -> Self {
        GreyImage {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Value at integer coordinates clamped to the image.
    #[inline]
    pub fn at_clamped(&self, x: isize, y: isize) -> f32 {
        let xc = x.clamp(0, self.width as isize - 1) as usize;
        let yc = y.clamp(0, self.height as isize - 1) as usize;
        self.data[yc * self.width + xc]
    }

    /// Bilinear sample at pixel-index coordinates, clamped at the border.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        Tap::new(self.width, self.height, x, y).apply(self)
    }

    /// Value at the nearest pixel, clamped at the border.
    #[inline]
    pub fn nearest(&self, x: f32, y: f32) -> f32 {
        // Clamped to be non-negative, so truncation rounds to nearest.
        let xi = ((x + 0.5).clamp(0.0, (self.width - 1) as f32)) as usize;
        let yi = ((y + 0.5).clamp(0.0, (self.height - 1) as f32)) as usize;
        self.data[yi * self.width + xi]
    }

    /// Separable blur with a symmetric odd kernel, border clamped.
    pub fn blur(&self, kernel: &[f32]) -> GreyImage {
        let (w, h) = (self.width, self.height);
        let r = kernel.len() / 2;
        let mut tmp = GreyImage::zeros(w, h);
        tmp.data
            .par_chunks_mut(w * ROWS_PER_CHUNK)
            .zip(self.data.par_chunks(w * ROWS_PER_CHUNK))
            .for_each(|(out, src)| {
                for (row_out, row) in out.chunks_mut(w).zip(src.chunks(w)) {
                    convolve_row(row, row_out, kernel, r);
                }
            });
        let mut out_img = GreyImage::zeros(w, h);
        out_img
            .data
            .par_chunks_mut(w * ROWS_PER_CHUNK)
            .enumerate()
            .for_each(|(c, out)| {
                for (ry, row_out) in out.chunks_mut(w).enumerate() {
                    convolve_column(&tmp.data, row_out, kernel, c * ROWS_PER_CHUNK + ry, h);
                }
            });
        out_img
    }

    /// Halve the resolution: a `[1 3 3 1] / 8` filter centred between the two
    /// fine pixels each coarse pixel covers (anti-aliasing and decimation in one).
    pub fn downsample(&self) -> GreyImage {
        const TAPS: [f32; 4] = DOWNSAMPLE_TAPS;
        let (fw, fh) = (self.width, self.height);
        let w = fw.div_ceil(2).max(1);
        let mut tmp = GreyImage::zeros(w, fh);
        tmp.data
            .par_chunks_mut(w * ROWS_PER_CHUNK)
            .zip(self.data.par_chunks(fw * ROWS_PER_CHUNK))
            .for_each(|(out, src)| {
                for (row_out, row) in out.chunks_mut(w).zip(src.chunks(fw)) {
                    for (x, o) in row_out.iter_mut().enumerate() {
                        let at = |i: isize| row[i.clamp(0, fw as isize - 1) as usize];
                        let x0 = 2 * x as isize - 1;
                        *o = TAPS[0] * at(x0)
                            + TAPS[1] * at(x0 + 1)
                            + TAPS[2] * at(x0 + 2)
                            + TAPS[3] * at(x0 + 3);
                    }
                }
            });
        tmp.halve_rows()
    }

    /// The vertical half of [`GreyImage::downsample`]: `self` holds the
    /// rows already filtered and decimated along x.
    pub(crate) fn halve_rows(&self) -> GreyImage {
        let (w, fh) = (self.width, self.height);
        let h = fh.div_ceil(2).max(1);
        let mut out_img = GreyImage::zeros(w, h);
        out_img
            .data
            .par_chunks_mut(w * ROWS_PER_CHUNK)
            .enumerate()
            .for_each(|(c, out)| {
                for (ry, row_out) in out.chunks_mut(w).enumerate() {
                    let y0 = 2 * (c * ROWS_PER_CHUNK + ry) as isize - 1;
                    for (k, &t) in DOWNSAMPLE_TAPS.iter().enumerate() {
                        let sy = (y0 + k as isize).clamp(0, fh as isize - 1) as usize;
                        let src = &self.data[sy * w..(sy + 1) * w];
                        for (o, &v) in row_out.iter_mut().zip(src.iter()) {
                            *o += t * v;
                        }
                    }
                }
            });
        out_img
    }

    /// Central-difference gradients `(d/dx, d/dy)`, one-sided at the border.
    pub fn gradients(&self) -> Gradients {
        let (w, h) = (self.width, self.height);
        let mut gx = GreyImage::zeros(w, h);
        let mut gy = GreyImage::zeros(w, h);
        gx.data
            .par_chunks_mut(w * ROWS_PER_CHUNK)
            .zip(gy.data.par_chunks_mut(w * ROWS_PER_CHUNK))
            .enumerate()
            .for_each(|(c, (ox, oy))| {
                for (ry, (rx, rowy)) in ox.chunks_mut(w).zip(oy.chunks_mut(w)).enumerate() {
                    let y = c * ROWS_PER_CHUNK + ry;
                    let row = &self.data[y * w..(y + 1) * w];
                    // The clamp makes the border a one-sided half difference.
                    let up = &self.data[y.saturating_sub(1) * w..][..w];
                    let down = &self.data[(y + 1).min(h - 1) * w..][..w];
                    for x in 0..w {
                        let l = row[x.saturating_sub(1)];
                        let r = row[(x + 1).min(w - 1)];
                        rx[x] = 0.5 * (r - l);
                        rowy[x] = 0.5 * (down[x] - up[x]);
                    }
                }
            });
        Gradients { x: gx, y: gy }
    }
}

super::simd::wide_on_avx2! {
/// Row `y` of the vertical convolution of `src` (`h` rows of `out.len()`
/// pixels) with a symmetric kernel, border clamped, added into `out`.
fn convolve_column(src: &[f32], out: &mut [f32], kernel: &[f32], y: usize, h: usize) {
    let w = out.len();
    let r = kernel.len() / 2;
    for (k, &kv) in kernel.iter().enumerate() {
        let sy = (y + k).saturating_sub(r).min(h - 1);
        for (o, &v) in out.iter_mut().zip(&src[sy * w..(sy + 1) * w]) {
            *o += kv * v;
        }
    }
}
}

super::simd::wide_on_avx2! {
/// Convolve one row with a symmetric kernel of radius `r`, border clamped.
fn convolve_row(row: &[f32], out: &mut [f32], kernel: &[f32], r: usize) {
    let w = row.len();
    let at = |i: isize| row[i.clamp(0, w as isize - 1) as usize];
    let clamped = |x: usize| -> f32 {
        kernel
            .iter()
            .enumerate()
            .map(|(k, kv)| kv * at(x as isize + k as isize - r as isize))
            .sum()
    };
    if w <= 2 * r {
        for (x, o) in out.iter_mut().enumerate() {
            *o = clamped(x);
        }
        return;
    }
    // Interior: taps in the outer loop, so the inner loop runs along the row
    // and vectorises; each pixel still sums its taps in kernel order from
    // `Sum`'s -0.0, so the bits match a per-pixel dot product.
    let interior = &mut out[r..w - r];
    interior.fill(-0.0);
    for (k, &kv) in kernel.iter().enumerate() {
        for (o, &v) in interior.iter_mut().zip(&row[k..k + w - 2 * r]) {
            *o += kv * v;
        }
    }
    for x in (0..r).chain(w - r..w) {
        out[x] = clamped(x);
    }
}
}

/// Precomputed bilinear interpolation at one position, reusable across
/// images of the same size (clamped at the border like [`GreyImage::sample`]).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Tap {
    i00: usize,
    step_x: usize,
    step_y: usize,
    fx: f32,
    fy: f32,
}

impl Tap {
    #[inline]
    pub(crate) fn new(width: usize, height: usize, x: f32, y: f32) -> Tap {
        // NaN clamps to NaN and casts to 0: a defined (if arbitrary) sample.
        let xc = x.clamp(0.0, (width - 1) as f32);
        let yc = y.clamp(0.0, (height - 1) as f32);
        // Non-negative, so truncation is floor (and avoids a libm call);
        // through i32, because f32 <-> u64 conversions take several
        // instructions each without AVX-512.
        let (xt, yt) = (xc as i32, yc as i32);
        let (xi, yi) = (xt as usize, yt as usize);
        Tap {
            i00: yi * width + xi,
            step_x: usize::from(xi + 1 < width),
            step_y: if yi + 1 < height { width } else { 0 },
            fx: xc - xt as f32,
            fy: yc - yt as f32,
        }
    }

    /// One coordinate of [`Tap::new`] for code that runs in vector lanes:
    /// the position clamped to `0..=len - 1`, as its floor and fraction.
    /// The floor is kept as `f32` (exact: the sides are far below 2^24),
    /// because a float-to-integer cast does not vectorise; the fraction is
    /// the one `Tap::new` computes. Meant for `wide_on_avx2!` bodies, where
    /// `floor` is one instruction rather than a libm call.
    #[inline(always)]
    pub(crate) fn split_axis(len: usize, c: f32) -> (f32, f32) {
        let cc = c.clamp(0.0, (len - 1) as f32);
        let cell = cc.floor();
        (cell, cc - cell)
    }

    /// The tap of [`Tap::new`] from the two [`Tap::split_axis`] results of
    /// its position, `(floor, fraction)` in x and in y.
    #[inline]
    pub(crate) fn from_split(width: usize, height: usize, x: (f32, f32), y: (f32, f32)) -> Tap {
        // NaN casts to 0, as in `Tap::new`.
        let (xi, yi) = (x.0 as i32 as usize, y.0 as i32 as usize);
        Tap {
            i00: yi * width + xi,
            step_x: usize::from(xi + 1 < width),
            step_y: if yi + 1 < height { width } else { 0 },
            fx: x.1,
            fy: y.1,
        }
    }

    #[inline]
    pub(crate) fn apply(&self, img: &GreyImage) -> f32 {
        let d = &img.data;
        let a = d[self.i00];
        let b = d[self.i00 + self.step_x];
        let c = d[self.i00 + self.step_y];
        let e = d[self.i00 + self.step_y + self.step_x];
        let top = a + self.fx * (b - a);
        let bottom = c + self.fx * (e - c);
        top + self.fy * (bottom - top)
    }
}

/// The two partial derivatives of an image.
#[derive(Clone, Debug)]
pub struct Gradients {
    /// d/dx (along columns).
    pub x: GreyImage,
    /// d/dy (along rows).
    pub y: GreyImage,
}

/// One pyramid level: the image and its gradients.
#[derive(Clone, Debug)]
pub struct Level {
    /// Smoothed grey image.
    pub image: GreyImage,
    /// Its gradients.
    pub grad: Gradients,
}

/// A Gaussian pyramid, level 0 = full resolution.
#[derive(Clone, Debug)]
pub struct Pyramid {
    /// Levels, finest first.
    pub levels: Vec<Level>,
}

/// Light pre-smoothing of the full-resolution image (binomial, sigma ~0.7 px)
/// so gradients are not dominated by aliasing and noise.
const PRESMOOTH_KERNEL: [f32; 3] = [0.25, 0.5, 0.25];

impl Pyramid {
    /// Build `levels` levels (at least one); stops early when a level would be
    /// smaller than `min_size_px` on a side.
    pub fn build(base: &GreyImage, levels: usize, min_size_px: usize) -> Pyramid {
        Self::build_with_gradients_from(base, levels, min_size_px, 0)
    }

    /// Like [`Pyramid::build`], but levels finer than `first_gradient_level`
    /// get empty (0x0) gradients: a caller that never processes them saves
    /// the work (a warm-started flow call never touches full resolution).
    pub fn build_with_gradients_from(
        base: &GreyImage,
        levels: usize,
        min_size_px: usize,
        first_gradient_level: usize,
    ) -> Pyramid {
        let mut images = vec![base.blur(&PRESMOOTH_KERNEL)];
        while images.len() < levels.max(1) {
            let Some(last) = images.last() else { break };
            if last.width / 2 < min_size_px || last.height / 2 < min_size_px {
                break;
            }
            let next = last.downsample();
            images.push(next);
        }
        let levels = images
            .into_iter()
            .enumerate()
            .map(|(l, image)| {
                let grad = if l >= first_gradient_level {
                    image.gradients()
                } else {
                    Gradients {
                        x: GreyImage::zeros(0, 0),
                        y: GreyImage::zeros(0, 0),
                    }
                };
                Level { image, grad }
            })
            .collect();
        Pyramid { levels }
    }
}

/// `floor` by truncation (no libm call on baseline x86-64), as an integer;
/// exact below 2^31 in magnitude, far beyond pixel coordinates (NaN gives
/// 0, and values past the i32 range saturate). Through i32, because f32 <->
/// i64 casts cost more instructions than the 32-bit ones.
#[inline]
pub(crate) fn fast_floor_i32(v: f32) -> i32 {
    let t = v as i32;
    if t as f32 > v { t.saturating_sub(1) } else { t }
}

/// [`fast_floor_i32`] as a float.
#[inline]
pub(crate) fn fast_floor(v: f32) -> f32 {
    fast_floor_i32(v) as f32
}

/// One axis of a bilinear resampling: for each output index, the source
/// index, the step to its neighbour (0 at the last one) and the fraction.
/// Built with exactly the clamping and truncation of [`Tap::new`], so a
/// [`RowSampler`] over two of these equals `Tap::new(..).apply(..)` bit for bit.
pub(crate) struct AxisTaps {
    index: Vec<usize>,
    step: Vec<usize>,
    frac: Vec<f32>,
}

impl AxisTaps {
    /// Taps of the positions `position(i)` for `i` in `0..n` over a source
    /// axis of `len` samples.
    pub(crate) fn new(n: usize, len: usize, position: impl Fn(usize) -> f32) -> AxisTaps {
        let mut taps = AxisTaps {
            index: Vec::with_capacity(n),
            step: Vec::with_capacity(n),
            frac: Vec::with_capacity(n),
        };
        for i in 0..n {
            let c = position(i).clamp(0.0, (len - 1) as f32);
            let k = c as usize;
            taps.index.push(k);
            taps.step.push(usize::from(k + 1 < len));
            taps.frac.push(c - k as f32);
        }
        taps
    }
}

/// Bilinear resampling of one image onto a grid of column and row taps, a
/// row at a time: each source row is interpolated along x once and kept
/// while the output rows that need it pass, so an output pixel costs one
/// lerp instead of three. The arithmetic is [`Tap::apply`]'s, so the values
/// are the same bit for bit.
pub(crate) struct RowSampler<'a> {
    img: &'a GreyImage,
    cols: &'a AxisTaps,
    /// Two source rows interpolated along x, and which rows they are.
    cached: [(usize, Vec<f32>); 2],
}

impl<'a> RowSampler<'a> {
    pub(crate) fn new(img: &'a GreyImage, cols: &'a AxisTaps) -> RowSampler<'a> {
        let n = cols.index.len();
        RowSampler {
            img,
            cols,
            cached: [(usize::MAX, vec![0.0; n]), (usize::MAX, vec![0.0; n])],
        }
    }

    /// Which slot holds source row `r`, interpolating it into the slot not
    /// holding `keep` if neither does.
    fn slot(&mut self, r: usize, keep: usize) -> usize {
        if let Some(s) = self.cached.iter().position(|(row, _)| *row == r) {
            return s;
        }
        let s = usize::from(self.cached[0].0 == keep);
        let w = self.img.width;
        let src = &self.img.data[r * w..(r + 1) * w];
        let c = self.cols;
        let (row, buf) = &mut self.cached[s];
        *row = r;
        for (((o, &xi), &sx), &fx) in buf.iter_mut().zip(&c.index).zip(&c.step).zip(&c.frac) {
            let a = src[xi];
            *o = a + fx * (src[xi + sx] - a);
        }
        s
    }

    /// Output row `y` of the grid (row tap `y` of `rows`) into `out`.
    pub(crate) fn row(&mut self, rows: &AxisTaps, y: usize, out: &mut [f32]) {
        let (yi, fy) = (rows.index[y], rows.frac[y]);
        let yj = yi + rows.step[y];
        let top = self.slot(yi, yj);
        let bottom = self.slot(yj, yi);
        let (t, b) = (&self.cached[top].1, &self.cached[bottom].1);
        for ((o, &t), &b) in out.iter_mut().zip(t).zip(b) {
            *o = t + fy * (b - t);
        }
    }
}

/// Upsample a flow field by two (values doubled), to `(width, height)`.
pub fn upsample_flow(flow: &FlowImage, width: usize, height: usize) -> FlowImage {
    let mut out = FlowImage::zeros(width, height);
    let cols = AxisTaps::new(width, flow.width(), |x| (x as f32 - 0.5) * 0.5);
    let rows = AxisTaps::new(height, flow.height(), |y| (y as f32 - 0.5) * 0.5);
    out.u
        .data
        .par_chunks_mut(width * ROWS_PER_CHUNK)
        .zip(out.v.data.par_chunks_mut(width * ROWS_PER_CHUNK))
        .enumerate()
        .for_each(|(c, (ou, ov))| {
            let mut su = RowSampler::new(&flow.u, &cols);
            let mut sv = RowSampler::new(&flow.v, &cols);
            for (ry, (ru, rv)) in ou.chunks_mut(width).zip(ov.chunks_mut(width)).enumerate() {
                let y = c * ROWS_PER_CHUNK + ry;
                su.row(&rows, y, ru);
                sv.row(&rows, y, rv);
                ru.iter_mut().chain(rv.iter_mut()).for_each(|f| *f *= 2.0);
            }
        });
    out
}

/// Downsample a flow field by two (values halved).
pub fn downsample_flow(flow: &FlowImage) -> FlowImage {
    let u = flow.u.downsample();
    let v = flow.v.downsample();
    let mut out = FlowImage { u, v };
    out.u.data.iter_mut().for_each(|x| *x *= 0.5);
    out.v.data.iter_mut().for_each(|x| *x *= 0.5);
    out
}

/// A dense flow field as two planes, in pixels of its own level.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowImage {
    /// Horizontal displacement.
    pub u: GreyImage,
    /// Vertical displacement.
    pub v: GreyImage,
}

impl FlowImage {
    /// A zero field.
    pub fn zeros(width: usize, height: usize) -> Self {
        FlowImage {
            u: GreyImage::zeros(width, height),
            v: GreyImage::zeros(width, height),
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.u.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.u.height
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_floor_is_floor() {
        for v in [
            -17.5f32, -2.0, -0.999, -0.5, -0.0, 0.0, 0.25, 1.0, 2.999_999, 7.5,
        ] {
            assert_eq!(fast_floor(v), v.floor(), "{v}");
            assert_eq!(fast_floor_i32(v) as f32, v.floor(), "{v}");
        }
    }

    #[test]
    fn row_sampler_samples_exactly_as_tap() {
        let (w, h) = (13, 9);
        let img = GreyImage {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| ((i * 7919) % 251) as f32 * 0.37)
                .collect(),
        };
        // Positions inside, between and beyond the image, as the upsampler
        // and the validity expansion use them.
        let (nx, ny) = (2 * w + 3, 2 * h + 3);
        let px = |x: usize| (x as f32 - 1.5) * 0.5;
        let py = |y: usize| y as f32 * 0.5 - 0.75;
        let cols = AxisTaps::new(nx, w, px);
        let rows = AxisTaps::new(ny, h, py);
        let mut sampler = RowSampler::new(&img, &cols);
        let mut row = vec![0.0; nx];
        // Forwards, then a jump back: the cache must follow either way.
        for y in (0..ny).chain([1, 0]) {
            sampler.row(&rows, y, &mut row);
            for (x, got) in row.iter().enumerate() {
                let expected = Tap::new(w, h, px(x), py(y)).apply(&img);
                assert_eq!(got.to_bits(), expected.to_bits(), "({x}, {y})");
            }
        }
    }

    #[test]
    fn downsample_keeps_a_linear_ramp_aligned() {
        // f(x) = x at fine index x; coarse pixel i must read 2i + 0.5.
        let w = 16;
        let img = GreyImage {
            width: w,
            height: 4,
            data: (0..4).flat_map(|_| (0..w).map(|x| x as f32)).collect(),
        };
        let c = img.downsample();
        for i in 1..c.width - 1 {
            assert!((c.data[c.width + i] - (2.0 * i as f32 + 0.5)).abs() < 1e-5);
        }
    }

    #[test]
    fn upsampled_constant_flow_doubles() {
        let mut f = FlowImage::zeros(8, 6);
        f.u.data.iter_mut().for_each(|x| *x = 1.5);
        let up = upsample_flow(&f, 16, 12);
        assert!(up.u.data.iter().all(|&x| (x - 3.0).abs() < 1e-6));
    }

    #[test]
    fn bilinear_sample_interpolates() {
        let img = GreyImage {
            width: 2,
            height: 2,
            data: vec![0.0, 1.0, 2.0, 3.0],
        };
        assert!((img.sample(0.5, 0.5) - 1.5).abs() < 1e-6);
        assert!((img.sample(-3.0, 0.0) - 0.0).abs() < 1e-6);
    }
}

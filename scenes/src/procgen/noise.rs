//! Integer-hashed, periodic noise for texture baking.
//!
//! Every function here is a pure function of its arguments (no tables built at
//! run time, no global state), so a texel's value never depends on the order or
//! the thread in which texels are evaluated. All lattices are periodic so that
//! baked textures wrap seamlessly.

/// Mix three 32-bit words into one well-scrambled word.
pub(crate) fn hash3(x: u32, y: u32, seed: u32) -> u32 {
    // Odd multipliers spread each input over all bits before the xor-shift
    // avalanche; the exact constants only need to be odd and irregular.
    let mut h = x
        .wrapping_mul(0x8DA6_B343)
        .wrapping_add(y.wrapping_mul(0xD816_3841))
        .wrapping_add(seed.wrapping_mul(0xCB1A_B31F))
        .wrapping_add(0x9E37_79B9);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7FEB_352D);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846C_A68B);
    h ^= h >> 16;
    h
}

/// A cheaper hash for gradient lattices: only its top bits are used, and
/// those are well mixed after two multiply-xorshift rounds.
#[inline]
fn lattice_hash(x: u32, y: u32, seed: u32) -> u32 {
    let mut h = x.wrapping_mul(0x8DA6_B343) ^ y.wrapping_mul(0xD816_3841) ^ seed;
    h = h.wrapping_mul(0x9E37_79B1);
    h ^= h >> 15;
    h.wrapping_mul(0x85EB_CA77)
}

/// Uniform value in `[0, 1)` from a hash.
pub(crate) fn unit(h: u32) -> f32 {
    // The top 24 bits fit an f32 mantissa exactly.
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Uniform value in `[0, 1)` for lattice point `(x, y)`.
pub(crate) fn hash_unit(x: u32, y: u32, seed: u32) -> f32 {
    unit(hash3(x, y, seed))
}

/// Fold a 64-bit seed and a salt into a 32-bit noise seed.
pub(crate) fn sub_seed(seed: u64, salt: u32) -> u32 {
    hash3(seed as u32, (seed >> 32) as u32, salt)
}

/// `x.floor()` without a libm call (baseline x86-64 has no rounding
/// instruction); exact for |x| < 2^31.
#[inline]
pub(crate) fn floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

use std::f32::consts::FRAC_1_SQRT_2;

/// Sixteen unit gradient directions, 22.5 degrees apart.
const GRADIENTS: [[f32; 2]; 16] = [
    [1.0, 0.0],
    [0.923_88, 0.382_68],
    [FRAC_1_SQRT_2, FRAC_1_SQRT_2],
    [0.382_68, 0.923_88],
    [0.0, 1.0],
    [-0.382_68, 0.923_88],
    [-FRAC_1_SQRT_2, FRAC_1_SQRT_2],
    [-0.923_88, 0.382_68],
    [-1.0, 0.0],
    [-0.923_88, -0.382_68],
    [-FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
    [-0.382_68, -0.923_88],
    [0.0, -1.0],
    [0.382_68, -0.923_88],
    [FRAC_1_SQRT_2, -FRAC_1_SQRT_2],
    [0.923_88, -0.382_68],
];

/// Scale that brings 2D gradient noise with unit gradients to about `[-1, 1]`.
const GRADIENT_NORMALISE: f32 = 1.41;

/// Quintic fade: C2-continuous interpolation weight, so no lattice creases show.
fn fade(t: f32) -> f32 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

fn wrap(i: i64, period: u32) -> u32 {
    let p = i64::from(period.max(1));
    // Texel coordinates are non-negative, so the division is rarely needed.
    if (0..p).contains(&i) {
        i as u32
    } else {
        i.rem_euclid(p) as u32
    }
}

/// The next lattice index after `i` (already wrapped) on a periodic lattice.
fn next(i: u32, period: u32) -> u32 {
    if i + 1 >= period { 0 } else { i + 1 }
}

/// Periodic 2D gradient noise in about `[-1, 1]`. `(x, y)` are in lattice
/// cells; the lattice repeats every `period_x` by `period_y` cells.
pub(crate) fn gradient(x: f32, y: f32, period_x: u32, period_y: u32, seed: u32) -> f32 {
    let fx = floor(x);
    let fy = floor(y);
    let (tx, ty) = (x - fx, y - fy);
    let (ix, iy) = (fx as i64, fy as i64);
    let x0 = wrap(ix, period_x);
    let x1 = next(x0, period_x);
    let y0 = wrap(iy, period_y);
    let y1 = next(y0, period_y);
    let dot = |gx: u32, gy: u32, dx: f32, dy: f32| {
        let g = GRADIENTS[(lattice_hash(gx, gy, seed) >> 28) as usize];
        g[0] * dx + g[1] * dy
    };
    let n00 = dot(x0, y0, tx, ty);
    let n10 = dot(x1, y0, tx - 1.0, ty);
    let n01 = dot(x0, y1, tx, ty - 1.0);
    let n11 = dot(x1, y1, tx - 1.0, ty - 1.0);
    let (u, v) = (fade(tx), fade(ty));
    let a = n00 + (n10 - n00) * u;
    let b = n01 + (n11 - n01) * u;
    (a + (b - a) * v) * GRADIENT_NORMALISE
}

/// Smallest lattice cell an octave may have, in texels: finer noise would put
/// contrast at the texel scale, which aliases.
pub(crate) const MIN_CELL_PX: f32 = 3.0;

/// Most octaves an [`Fbm`] keeps.
const MAX_OCTAVES: usize = 8;

#[derive(Clone, Copy, Debug, Default)]
struct Octave {
    /// Lattice cells per texel along x and y.
    scale: [f32; 2],
    period: [u32; 2],
    amplitude: f32,
    seed: u32,
}

/// Fractal sum of periodic gradient noise over a `width x height` texel image,
/// prepared once per texture and sampled per texel.
#[derive(Clone, Debug)]
pub(crate) struct Fbm {
    octaves: [Octave; MAX_OCTAVES],
    count: usize,
    norm: f32,
    /// The finest octave's cell size along x and y, texels.
    finest_cell_px: [f32; 2],
}

impl Fbm {
    /// `cell_px` is the coarsest octave's cell size in texels along x and y
    /// (anisotropic cells make streaks such as wood grain). Each further octave
    /// halves the cells and multiplies the amplitude by `gain`; octaves finer
    /// than [`MIN_CELL_PX`] are dropped. Periods are rounded to whole cells over
    /// the image, so the result tiles seamlessly.
    pub(crate) fn new(
        size_px: [u32; 2],
        cell_px: [f32; 2],
        octaves: usize,
        gain: f32,
        seed: u32,
    ) -> Self {
        let mut out = [Octave::default(); MAX_OCTAVES];
        let mut count = 0;
        let mut amplitude = 1.0;
        let mut norm = 0.0;
        let mut finest_cell_px = cell_px;
        for o in 0..octaves.min(MAX_OCTAVES) {
            let div = (1u32 << o) as f32;
            let cell = [cell_px[0] / div, cell_px[1] / div];
            if o > 0 && (cell[0] < MIN_CELL_PX || cell[1] < MIN_CELL_PX) {
                break;
            }
            let mut period = [0u32; 2];
            let mut scale = [0f32; 2];
            for k in 0..2 {
                let size = size_px[k].max(1) as f32;
                period[k] = (size / cell[k].max(MIN_CELL_PX)).round().max(1.0) as u32;
                scale[k] = period[k] as f32 / size;
            }
            out[count] = Octave {
                scale,
                period,
                amplitude,
                seed: hash3(seed, o as u32, 0x0F0F_1234),
            };
            norm += amplitude;
            finest_cell_px = cell;
            amplitude *= gain;
            count += 1;
        }
        Fbm {
            octaves: out,
            count,
            norm: if norm > 0.0 { 1.0 / norm } else { 0.0 },
            finest_cell_px,
        }
    }

    /// Sample at texel coordinates; about `[-1, 1]` (mostly within +-0.6).
    pub(crate) fn sample(&self, x_px: f32, y_px: f32) -> f32 {
        let mut sum = 0.0;
        for o in &self.octaves[..self.count] {
            sum += o.amplitude
                * gradient(
                    x_px * o.scale[0],
                    y_px * o.scale[1],
                    o.period[0],
                    o.period[1],
                    o.seed,
                );
        }
        sum * self.norm
    }
}

/// Grid steps per finest noise cell below which interpolation would show.
const SAMPLES_PER_CELL: f32 = 3.0;

/// A noise field ready for per-texel sampling: evaluated directly, or from a
/// coarse grid when its finest octave is smooth enough to interpolate.
#[derive(Clone, Debug)]
pub(crate) enum Field {
    Direct(Fbm),
    Coarse(CoarseField),
}

impl Field {
    /// Choose the cheapest faithful representation of `fbm` over the image.
    pub(crate) fn new(fbm: Fbm, size_px: [u32; 2]) -> Self {
        let step = |k: usize| (fbm.finest_cell_px[k] / SAMPLES_PER_CELL).floor() as u32;
        let steps = [step(0), step(1)];
        if steps[0] >= 2 || steps[1] >= 2 {
            Field::Coarse(CoarseField::new(&fbm, size_px, steps))
        } else {
            Field::Direct(fbm)
        }
    }

    /// Sample at texel coordinates.
    pub(crate) fn sample(&self, x_px: f32, y_px: f32) -> f32 {
        match self {
            Field::Direct(f) => f.sample(x_px, y_px),
            Field::Coarse(c) => c.sample(x_px, y_px),
        }
    }
}

/// A smooth field precomputed on a coarse periodic grid and sampled with
/// bilinear interpolation: the low-frequency octaves of a texture cost a
/// fraction of evaluating them per texel, and look the same.
#[derive(Clone, Debug)]
pub(crate) struct CoarseField {
    nx: usize,
    ny: usize,
    /// Reciprocal grid step along x and y, 1/texels.
    inv_step: [f32; 2],
    values: Vec<f32>,
}

impl CoarseField {
    /// Evaluate `fbm` every `step_px` texels along x and y (each rounded down
    /// to a power of two dividing the image side, so the field stays periodic).
    pub(crate) fn new(fbm: &Fbm, size_px: [u32; 2], step_px: [u32; 2]) -> Self {
        let mut s = [1u32; 2];
        for k in 0..2 {
            while s[k] * 2 <= step_px[k] && size_px[k].max(1).is_multiple_of(s[k] * 2) {
                s[k] *= 2;
            }
        }
        let nx = (size_px[0].max(1) / s[0]) as usize;
        let ny = (size_px[1].max(1) / s[1]) as usize;
        let step = [s[0] as f32, s[1] as f32];
        let mut values = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                values.push(fbm.sample(i as f32 * step[0], j as f32 * step[1]));
            }
        }
        CoarseField {
            nx,
            ny,
            inv_step: [1.0 / step[0], 1.0 / step[1]],
            values,
        }
    }

    /// Bilinear sample at texel coordinates, wrapping.
    pub(crate) fn sample(&self, x_px: f32, y_px: f32) -> f32 {
        let gx = x_px * self.inv_step[0];
        let gy = y_px * self.inv_step[1];
        let fx = floor(gx);
        let fy = floor(gy);
        let (tx, ty) = (gx - fx, gy - fy);
        let i0 = wrap(fx as i64, self.nx as u32) as usize;
        let j0 = wrap(fy as i64, self.ny as u32) as usize;
        let i1 = next(i0 as u32, self.nx as u32) as usize;
        let j1 = next(j0 as u32, self.ny as u32) as usize;
        let v = |i: usize, j: usize| self.values[j * self.nx + i];
        let a = v(i0, j0) + (v(i1, j0) - v(i0, j0)) * tx;
        let b = v(i0, j1) + (v(i1, j1) - v(i0, j1)) * tx;
        a + (b - a) * ty
    }
}

/// The result of a cellular (Worley) lookup.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cell {
    /// Distance to the nearest feature point, in cells.
    pub f1: f32,
    /// Distance to the second-nearest feature point, in cells.
    pub f2: f32,
    /// Hash identifying the nearest feature's cell (stable across the wrap).
    pub id: u32,
    /// Offset from the nearest feature point to the sample, in cells.
    pub offset: [f32; 2],
}

/// Periodic cellular noise: one jittered feature point per lattice cell. `(x,
/// y)` are in cells; the lattice repeats every `period_x` by `period_y` cells.
pub(crate) fn cellular(x: f32, y: f32, period_x: u32, period_y: u32, seed: u32) -> Cell {
    let fx = floor(x);
    let fy = floor(y);
    let (ix, iy) = (fx as i64, fy as i64);
    let mut best = Cell {
        f1: f32::MAX,
        f2: f32::MAX,
        id: 0,
        offset: [0.0, 0.0],
    };
    for dy in -1..=1i64 {
        for dx in -1..=1i64 {
            let cx = wrap(ix + dx, period_x);
            let cy = wrap(iy + dy, period_y);
            let h = hash3(cx, cy, seed);
            let px = (ix + dx) as f32 + unit(h);
            let py = (iy + dy) as f32 + unit(hash3(h, cy, seed ^ 0x5555_AAAA));
            let off = [x - px, y - py];
            let d = (off[0] * off[0] + off[1] * off[1]).sqrt();
            if d < best.f1 {
                best.f2 = best.f1;
                best.f1 = d;
                best.id = h;
                best.offset = off;
            } else if d < best.f2 {
                best.f2 = d;
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_noise_is_periodic_and_bounded() {
        let (px, py) = (5, 3);
        for i in 0..200 {
            let x = i as f32 * 0.173;
            let y = i as f32 * 0.091;
            let a = gradient(x, y, px, py, 7);
            let b = gradient(x + px as f32, y + py as f32, px, py, 7);
            assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            assert!(a.abs() <= 1.05);
        }
    }

    #[test]
    fn fbm_wraps_over_the_image() {
        let f = Fbm::new([96, 64], [24.0, 16.0], 4, 0.5, 3);
        for i in 0..64 {
            let y = i as f32 + 0.5;
            assert!((f.sample(0.0, y) - f.sample(96.0, y)).abs() < 1e-4);
            assert!((f.sample(y, 0.0) - f.sample(y, 64.0)).abs() < 1e-4);
        }
    }

    #[test]
    fn coarse_field_follows_the_fbm() {
        let f = Fbm::new([128, 128], [64.0, 64.0], 2, 0.5, 3);
        let c = CoarseField::new(&f, [128, 128], [4, 4]);
        for i in 0..128 {
            let (x, y) = (i as f32 + 0.5, (i * 7 % 128) as f32 + 0.5);
            assert!((f.sample(x, y) - c.sample(x, y)).abs() < 0.02);
        }
    }

    #[test]
    fn cellular_is_periodic() {
        let a = cellular(0.3, 0.7, 4, 4, 9);
        let b = cellular(4.3, 4.7, 4, 4, 9);
        assert!((a.f1 - b.f1).abs() < 1e-4);
        assert_eq!(a.id, b.id);
    }
}

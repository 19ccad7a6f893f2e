//! Mipmapped texture sampling with wrap addressing, bilinear filtering within
//! a level and a continuous blend between levels ("brilinear").
//!
//! Texels are stored as `u64` with red, green and blue in separate 16-bit
//! lanes (`0x0000_00BB_00GG_00RR`, 8 bytes each) and filtered in 8-bit fixed
//! point: a channel times a weight of at most 256 stays below 2^16, so one
//! 64-bit multiply-add weights all three channels at once ("SWAR") and a
//! bilinear fetch is a few dozen integer instructions.

use mpcvs_scenes::Texture;

/// One mip level.
struct Level {
    width: u32,
    height: u32,
    /// `width` and `height` in 1/256 texels, as f32 (the fixed-point scale).
    width_sub: f32,
    height_sub: f32,
    texels: Vec<u64>,
}

/// A baked texture ready for filtered sampling.
pub(crate) struct Sampler {
    levels: Vec<Level>,
    /// Coarsest level of detail (the last level's index), as f32.
    max_lod: f32,
    /// Level-0 size in texels, to turn UV derivatives into texel footprints.
    pub(crate) width0_texels: f64,
    pub(crate) height0_texels: f64,
}

/// Width, in levels, of the blend between two mip levels ("brilinear"
/// filtering; 1 would be full trilinear). Outside the band a pixel reads one
/// level; inside it the blend weight still moves continuously with the LOD,
/// so a small camera motion never makes the image jump.
const LOD_BLEND_BAND: f32 = 0.2;

/// Fractional bits of the fixed-point texel coordinates and weights.
const SUBTEXEL_BITS: u32 = 8;
/// One texel (and a weight of one) in fixed point.
const SUBTEXEL_ONE: i32 = 1 << SUBTEXEL_BITS;
/// The same as an unsigned weight.
const WEIGHT_ONE: u32 = 1 << SUBTEXEL_BITS;
/// The three 8-bit channel lanes of an unpacked texel.
const LANES: u64 = 0x0000_00FF_00FF_00FF;
/// Half a weight unit in every lane: rounds the weighted sum.
const LANE_HALF: u64 = 0x0000_0080_0080_0080;
/// Largest texture side whose fixed-point coordinates [`round_to_i32`] converts.
const MAX_SIDE_TEXELS: u32 = 1 << (ROUND_EXACT_BITS - SUBTEXEL_BITS);

/// `1.5 * 2^23`: adding it to an f32 below 2^22 in magnitude leaves the
/// nearest integer in the low mantissa bits (the classic magic-number
/// conversion: no saturating `as` cast with its NaN and range branches).
const ROUND_F32: f32 = 12_582_912.0;
/// Magnitudes below `2^ROUND_EXACT_BITS` convert exactly with [`ROUND_F32`].
const ROUND_EXACT_BITS: u32 = 22;
/// `1.5 * 2^52`, the f64 counterpart of [`ROUND_F32`] (for `|x| < 2^51`).
const ROUND_F64: f64 = 6_755_399_441_055_744.0;

/// `x` rounded to the nearest integer (ties to even) for `|x| < 2^22`.
/// Outside that range (or for NaN) the result is some integer, never a
/// panic; callers bounds-check indices anyway.
#[inline(always)]
fn round_to_i32(x: f32) -> i32 {
    ((x + ROUND_F32).to_bits() as i32).wrapping_sub(ROUND_F32.to_bits() as i32)
}

/// Spread 8-bit RGB into the 16-bit lanes of a `u64`.
#[inline]
fn unpack(rgb: &[u8; 3]) -> u64 {
    u64::from(rgb[0]) | u64::from(rgb[1]) << 16 | u64::from(rgb[2]) << 32
}

/// Per-channel weighted sum of unpacked texels with weights summing to
/// [`WEIGHT_ONE`], rounded: every lane's sum stays below 2^16, so no lane
/// carries into the next.
#[inline(always)]
fn blend(texels: [u64; 4], weights: [u32; 4]) -> u64 {
    let mut sum = LANE_HALF;
    for (t, w) in texels.into_iter().zip(weights) {
        sum += t * u64::from(w);
    }
    (sum >> SUBTEXEL_BITS) & LANES
}

/// `a + (b - a) t / 256` per channel, rounded, for `t` in `0..=256`.
#[inline(always)]
fn lerp(a: u64, b: u64, t: u32) -> u64 {
    blend([a, b, 0, 0], [WEIGHT_ONE - t, t, 0, 0])
}

/// Pack an unpacked texel as 8-bit RGB.
#[inline(always)]
pub(crate) fn to_rgb8(c: u64) -> [u8; 3] {
    [c as u8, (c >> 16) as u8, (c >> 32) as u8]
}

impl Sampler {
    /// Unpack a texture's mip pyramid. Levels with inconsistent byte counts are
    /// dropped (the pyramid builder never produces them); a texture with no
    /// usable level samples as mid grey.
    pub(crate) fn new(texture: &Texture) -> Self {
        let mut levels = Vec::with_capacity(texture.levels.len());
        for l in &texture.levels {
            let n = l.width as usize * l.height as usize;
            if l.width > MAX_SIDE_TEXELS || l.height > MAX_SIDE_TEXELS {
                // Too large for the fixed-point coordinates: start at a coarser level.
                continue;
            }
            if n == 0 || l.rgb.len() != 3 * n {
                break;
            }
            levels.push(Level {
                width: l.width,
                height: l.height,
                width_sub: (l.width << SUBTEXEL_BITS) as f32,
                height_sub: (l.height << SUBTEXEL_BITS) as f32,
                texels: l.rgb.as_chunks::<3>().0.iter().map(unpack).collect(),
            });
        }
        const GREY: [u8; 3] = [128; 3];
        if levels.is_empty() {
            levels.push(Level {
                width: 1,
                height: 1,
                width_sub: SUBTEXEL_ONE as f32,
                height_sub: SUBTEXEL_ONE as f32,
                texels: vec![unpack(&GREY)],
            });
        }
        let (w0, h0) = levels
            .first()
            .map_or((1.0, 1.0), |l| (f64::from(l.width), f64::from(l.height)));
        Sampler {
            max_lod: (levels.len() - 1) as f32,
            levels,
            width0_texels: w0,
            height0_texels: h0,
        }
    }

    /// Filtered sample at wrapped texture coordinates `(fu, fv)` in `[0, 1]`
    /// with level of detail `lod` (log2 of the footprint in level-0 texels).
    /// Returns an unpacked texel (see [`to_rgb8`]).
    #[inline]
    pub(crate) fn sample(&self, fu: f32, fv: f32, lod: f32) -> u64 {
        // `max` then `min` maps NaN to 0.
        let lod = lod.max(0.0).min(self.max_lod);
        // Nearest integer to lod - 1/2: the floor, except that an exact
        // integer may land one level lower with fraction 1, which selects
        // the same level below.
        let base = round_to_i32(lod - 0.5).max(0);
        // Blend the two levels only in a band around the midpoint between them
        // (continuous, so the image still changes smoothly with the camera),
        // so that most pixels need one bilinear footprint instead of two.
        let t = ((lod - base as f32 - 0.5) * (1.0 / LOD_BLEND_BAND) + 0.5).clamp(0.0, 1.0);
        let l0 = base as usize;
        let t8 = round_to_i32(t * WEIGHT_ONE as f32) as u32;
        if t8 == 0 || l0 + 1 >= self.levels.len() {
            self.bilinear(l0, fu, fv)
        } else if t8 >= WEIGHT_ONE {
            self.bilinear(l0 + 1, fu, fv)
        } else {
            lerp(self.bilinear(l0, fu, fv), self.bilinear(l0 + 1, fu, fv), t8)
        }
    }

    /// Bilinear sample of one level at wrapped coordinates `fu, fv` in `[0, 1]`.
    #[inline]
    fn bilinear(&self, level: usize, fu: f32, fv: f32) -> u64 {
        let Some(l) = self.levels.get(level) else {
            return 0;
        };
        let (x0, x1, tx) = wrap_pair(fu, l.width_sub, l.width);
        let (y0, y1, ty) = wrap_pair(fv, l.height_sub, l.height);
        let w = l.width as usize;
        let (row0, row1) = (y0 * w, y1 * w);
        // Indices are in range by construction; the fallback is never taken.
        let fetch = |i: usize| l.texels.get(i).copied().unwrap_or(0);
        let texels = [
            fetch(row0 + x0),
            fetch(row0 + x1),
            fetch(row1 + x0),
            fetch(row1 + x1),
        ];
        // Products of the 1D weights rounded back to 8 bits; the last takes the
        // remainder so the four always sum to one (a flat texture stays flat).
        let (sx, sy) = (WEIGHT_ONE - tx, WEIGHT_ONE - ty);
        let round = |a: u32, b: u32| (a * b + WEIGHT_ONE / 2) >> SUBTEXEL_BITS;
        let w00 = round(sx, sy);
        let w10 = round(tx, sy);
        let w01 = round(sx, ty);
        let w11 = WEIGHT_ONE - w00 - w10 - w01;
        blend(texels, [w00, w10, w01, w11])
    }
}

/// The two wrapped texel indices around wrapped coordinate `f` in `[0, 1]` on
/// an axis of `size` texels (`size_sub` in 1/256 texels, as f32), and the
/// weight of the second in `0..256`. Fixed point: one float-to-int
/// conversion, and an arithmetic shift floors.
#[inline(always)]
fn wrap_pair(f: f32, size_sub: f32, size: u32) -> (usize, usize, u32) {
    // Texel centres sit at half-integers, as pixel centres do.
    let x = round_to_i32(f * size_sub) - SUBTEXEL_ONE / 2;
    let t = (x & (SUBTEXEL_ONE - 1)) as u32;
    let size_i = size as i32;
    // x lies in [-1/2, size - 1/2] texels, so i lies in [-1, size - 1]
    // (anything else, from a NaN coordinate, fails the fetch's bounds check).
    let i = x >> SUBTEXEL_BITS;
    let i0 = if i < 0 { i + size_i } else { i };
    let i1 = if i + 1 >= size_i { 0 } else { i + 1 };
    (i0 as u32 as usize, i1 as u32 as usize, t)
}

/// The fractional part `x - floor(x)` of a texture coordinate, in `[0, 1]`:
/// wrap addressing, done in f64 so that large coordinates keep their
/// sub-texel precision. Uses no libm call (the baseline x86-64 target has no
/// rounding instruction) and no float-to-int conversion; exact for
/// `|x| < 2^51`.
#[inline(always)]
pub(crate) fn wrap_unit(x: f64) -> f32 {
    // Not folded away: float addition is not associative.
    let nearest = (x + ROUND_F64) - ROUND_F64;
    let floor = if nearest > x { nearest - 1.0 } else { nearest };
    (x - floor) as f32
}

/// A continuous, monotone approximation of `log2(x)` for `x > 0` (exact at
/// powers of two, linear in between): cheap, and continuous so that the
/// trilinear blend changes smoothly with the camera.
#[inline]
pub(crate) fn log2_approx(x: f32) -> f32 {
    if x.is_nan() || x <= f32::MIN_POSITIVE {
        return -126.0;
    }
    const MANTISSA_BITS: u32 = 23;
    const EXPONENT_BIAS: i32 = 127;
    const MANTISSA_MASK: u32 = (1 << MANTISSA_BITS) - 1;
    const ONE_BITS: u32 = 0x3f80_0000;
    let bits = x.to_bits();
    let exponent = ((bits >> MANTISSA_BITS) as i32) - EXPONENT_BIAS;
    let mantissa = f32::from_bits((bits & MANTISSA_MASK) | ONE_BITS);
    exponent as f32 + (mantissa - 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log2_approx_is_exact_at_powers_and_monotone() {
        for e in -10..10 {
            let x = 2f32.powi(e);
            assert_eq!(log2_approx(x), e as f32);
        }
        let mut last = log2_approx(0.01);
        for k in 1..10_000 {
            let v = log2_approx(0.01 + k as f32 * 0.01);
            assert!(v >= last);
            assert!((v - (0.01 + k as f32 * 0.01).log2()).abs() < 0.09);
            last = v;
        }
    }

    #[test]
    fn magic_rounding_and_wrapping() {
        assert_eq!(round_to_i32(2.4), 2);
        assert_eq!(round_to_i32(-2.6), -3);
        assert_eq!(round_to_i32(4_000_000.0), 4_000_000);
        for (x, f) in [(0.25, 0.25), (-0.25, 0.75), (3.0, 0.0), (-7.5, 0.5)] {
            assert_eq!(wrap_unit(x), f);
        }
    }

    #[test]
    fn wrap_pair_wraps_both_ends() {
        let four = 4.0 * SUBTEXEL_ONE as f32;
        assert_eq!(wrap_pair(0.0, four, 4), (3, 0, 128));
        assert_eq!(wrap_pair(1.0, four, 4), (3, 0, 128));
        assert_eq!(wrap_pair(0.5, four, 4), (1, 2, 128));
        assert_eq!(wrap_pair(0.125, four, 4), (0, 1, 0));
    }

    #[test]
    fn constant_texture_samples_constant() {
        let t = Texture::from_rgb8("c", 8, 8, [10u8, 20, 30].repeat(64)).unwrap();
        let s = Sampler::new(&t);
        for (u, v, lod) in [(0.1, 0.2, 0.0), (0.3, 0.25, 1.5), (0.999, 0.0, 9.0)] {
            assert_eq!(to_rgb8(s.sample(u, v, lod)), [10, 20, 30]);
        }
    }

    #[test]
    fn lerp_rounds_each_channel() {
        let a = unpack(&[0, 255, 10]);
        let b = unpack(&[255, 0, 20]);
        assert_eq!(lerp(a, b, 0), a);
        assert_eq!(lerp(a, b, WEIGHT_ONE), b);
        assert_eq!(to_rgb8(lerp(a, b, 128)), [128, 128, 15]);
    }
}

#[cfg(test)]
mod probe {
    use super::*;

    #[test]
    #[ignore = "timing probe"]
    fn sample_cost() {
        let n = 256u32;
        let rgb: Vec<u8> = (0..n * n * 3).map(|i| (i * 7 % 251) as u8).collect();
        let s = Sampler::new(&Texture::from_rgb8("t", n, n, rgb).unwrap());
        for lod in [0.0f32, 0.6] {
            let t0 = std::time::Instant::now();
            let mut acc = 0.0;
            let count = 2_000_000;
            for k in 0..count {
                let u = (k % 512) as f32 * (1.0 / 512.0);
                let v = (k / 512 % 512) as f32 * (1.0 / 512.0);
                acc += f64::from(to_rgb8(s.sample(u, v, lod))[0]);
            }
            println!(
                "lod {lod}: {:.1} ns per sample ({acc})",
                t0.elapsed().as_nanos() as f64 / count as f64
            );
        }
    }
}

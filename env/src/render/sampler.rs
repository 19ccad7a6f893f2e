//! Mipmapped texture sampling with wrap addressing, bilinear filtering within
//! a level and a continuous blend between levels ("brilinear").
//!
//! Texels are packed RGBA8 in a `u32` (4 bytes each, so a 2048-texel level
//! is 16 MiB rather than 64) and filtered in 8.8 fixed point: the red and
//! blue bytes, then green and alpha, are lerped together in one `u32` each
//! ("SWAR": every 8-bit channel sits in a 16-bit lane, so products cannot
//! carry into a neighbour), which makes a bilinear fetch a few dozen integer
//! instructions.

use mpcvs_scenes::Texture;

/// One mip level, texels packed as `0x00BBGGRR`.
struct Level {
    width: u32,
    height: u32,
    width_f: f32,
    height_f: f32,
    texels: Vec<u32>,
}

/// A baked texture ready for filtered sampling.
pub(crate) struct Sampler {
    levels: Vec<Level>,
    /// Finest and coarsest usable level of detail, as f32.
    max_lod: f32,
    /// Level-0 size in texels, to turn UV derivatives into texel footprints.
    pub(crate) width0_texels: f32,
    pub(crate) height0_texels: f32,
}

/// Width, in levels, of the blend between two mip levels ("brilinear"
/// filtering; 1 would be full trilinear). Outside the band a pixel reads one
/// level; inside it the blend weight still moves continuously with the LOD,
/// so a small camera motion never makes the image jump.
const LOD_BLEND_BAND: f32 = 0.25;

/// Masks of the two interleaved 16-bit lanes (red and blue, or green and
/// alpha once shifted down a byte) of a packed texel.
const LANES: u32 = 0x00FF_00FF;
/// One in the 8.8 fixed-point weights.
const WEIGHT_ONE: u32 = 256;
/// Rounding offset of both lanes after a weighted sum (half of `WEIGHT_ONE`).
const LANE_HALF: u32 = 0x0080_0080;

/// Pack 8-bit RGB as `0x00BBGGRR`.
#[inline]
fn pack(rgb: &[u8]) -> u32 {
    u32::from_le_bytes([rgb[0], rgb[1], rgb[2], 0])
}

/// Per-channel `a + (b - a) t / 256`, rounded, for packed texels and `t` in
/// `0..=256`. Each lane's `x (256 - t) + y t` stays below 2^16, so the two
/// lanes sharing a `u32` never interfere.
#[inline(always)]
fn lerp_packed(a: u32, b: u32, t: u32) -> u32 {
    let s = WEIGHT_ONE - t;
    let rb = ((a & LANES) * s + (b & LANES) * t + LANE_HALF) >> 8;
    let ga = (((a >> 8) & LANES) * s + ((b >> 8) & LANES) * t + LANE_HALF) >> 8;
    (rb & LANES) | ((ga & LANES) << 8)
}

impl Sampler {
    /// Pack a texture's mip pyramid. Levels with inconsistent byte counts are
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
                width_f: l.width as f32,
                height_f: l.height as f32,
                texels: l.rgb.chunks_exact(3).map(pack).collect(),
            });
        }
        const GREY: [u8; 3] = [128; 3];
        if levels.is_empty() {
            levels.push(Level {
                width: 1,
                height: 1,
                width_f: 1.0,
                height_f: 1.0,
                texels: vec![pack(&GREY)],
            });
        }
        let (w0, h0) = (levels[0].width_f, levels[0].height_f);
        Sampler {
            max_lod: (levels.len() - 1) as f32,
            levels,
            width0_texels: w0,
            height0_texels: h0,
        }
    }

    /// Filtered sample at wrapped texture coordinates `(fu, fv)` in `[0, 1]`
    /// with level of detail `lod` (log2 of the footprint in level-0 texels).
    /// Returns packed `0x00BBGGRR`.
    #[inline]
    pub(crate) fn sample(&self, fu: f32, fv: f32, lod: f32) -> u32 {
        // `clamp` keeps NaN, which the float-to-int cast below turns into 0.
        let lod = lod.clamp(0.0, self.max_lod);
        // lod >= 0, so truncation floors.
        let base = lod as i32;
        // Blend the two levels only in a band around the midpoint between them
        // (continuous, so the image still changes smoothly with the camera),
        // so that most pixels need one bilinear footprint instead of two.
        let t = ((lod - base as f32 - 0.5) * (1.0 / LOD_BLEND_BAND) + 0.5).clamp(0.0, 1.0);
        let l0 = base as usize;
        let t8 = (t * WEIGHT_ONE as f32) as u32;
        if t8 == 0 || l0 + 1 >= self.levels.len() {
            self.bilinear(l0, fu, fv)
        } else if t8 >= WEIGHT_ONE {
            self.bilinear(l0 + 1, fu, fv)
        } else {
            lerp_packed(self.bilinear(l0, fu, fv), self.bilinear(l0 + 1, fu, fv), t8)
        }
    }

    /// Bilinear sample of one level at wrapped coordinates `fu, fv` in `[0, 1]`.
    #[inline]
    fn bilinear(&self, level: usize, fu: f32, fv: f32) -> u32 {
        let Some(l) = self.levels.get(level) else {
            return 0;
        };
        let (x0, x1, tx) = wrap_pair(fu, l.width_f, l.width);
        let (y0, y1, ty) = wrap_pair(fv, l.height_f, l.height);
        let w = l.width as usize;
        let (row0, row1) = (y0 * w, y1 * w);
        // Indices are in range by construction; the fallback is never taken.
        let fetch = |i: usize| l.texels.get(i).copied().unwrap_or(0);
        let top = lerp_packed(fetch(row0 + x0), fetch(row0 + x1), tx);
        let bottom = lerp_packed(fetch(row1 + x0), fetch(row1 + x1), tx);
        lerp_packed(top, bottom, ty)
    }
}

/// Fractional bits of the fixed-point texel coordinates.
const SUBTEXEL_BITS: u32 = 16;
const SUBTEXEL_ONE: i32 = 1 << SUBTEXEL_BITS;
/// Largest texture side the fixed-point coordinates hold in an i32.
const MAX_SIDE_TEXELS: u32 = (i32::MAX >> SUBTEXEL_BITS) as u32;

/// The two wrapped texel indices around wrapped coordinate `f` in `[0, 1]` on
/// an axis of `size` texels (`size_f` as f32), and the weight of the second
/// in `0..256` (8.8 fixed point).
/// Fixed point: one float-to-int conversion, and an arithmetic shift floors.
#[inline(always)]
fn wrap_pair(f: f32, size_f: f32, size: u32) -> (usize, usize, u32) {
    // Texel centres sit at half-integers, as pixel centres do.
    let x = (f * size_f * SUBTEXEL_ONE as f32) as i32 - SUBTEXEL_ONE / 2;
    let t = ((x & (SUBTEXEL_ONE - 1)) >> (SUBTEXEL_BITS - 8)) as u32;
    let size_i = size as i32;
    let mut i0 = x >> SUBTEXEL_BITS;
    // x lies in [-1/2, size - 1/2] texels, so one correction step suffices.
    if i0 < 0 {
        i0 += size_i;
    }
    if i0 >= size_i {
        i0 -= size_i;
    }
    let i1 = if i0 + 1 >= size_i { 0 } else { i0 + 1 };
    (i0.max(0) as usize, i1.max(0) as usize, t)
}

/// The fractional part `x - floor(x)` of a texture coordinate, in `[0, 1]`:
/// wrap addressing, done in f64 so that large coordinates keep their
/// sub-texel precision. Uses no libm call (the baseline x86-64 target has no
/// rounding instruction); exact for `|x| < 2^63`.
#[inline(always)]
pub(crate) fn wrap_unit(x: f64) -> f32 {
    let t = x as i64 as f64;
    let floor = if t > x { t - 1.0 } else { t };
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
    fn wrap_pair_wraps_both_ends() {
        assert_eq!(wrap_pair(0.0, 4.0, 4), (3, 0, 128));
        assert_eq!(wrap_pair(1.0, 4.0, 4), (3, 0, 128));
        assert_eq!(wrap_pair(0.5, 4.0, 4), (1, 2, 128));
        assert_eq!(wrap_pair(0.125, 4.0, 4), (0, 1, 0));
    }

    #[test]
    fn constant_texture_samples_constant() {
        let t = Texture::from_rgb8("c", 8, 8, [10u8, 20, 30].repeat(64)).unwrap();
        let s = Sampler::new(&t);
        for (u, v, lod) in [(0.1, 0.2, 0.0), (0.3, 0.25, 1.5), (0.999, 0.0, 9.0)] {
            assert_eq!(s.sample(u, v, lod), 0x001e_140a);
        }
    }

    #[test]
    fn packed_lerp_rounds_each_channel() {
        let a = u32::from_le_bytes([0, 255, 10, 0]);
        let b = u32::from_le_bytes([255, 0, 20, 0]);
        assert_eq!(lerp_packed(a, b, 0), a);
        assert_eq!(lerp_packed(a, b, WEIGHT_ONE), b);
        assert_eq!(lerp_packed(a, b, 128).to_le_bytes(), [128, 128, 15, 0]);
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
                acc += f64::from(s.sample(u, v, lod) & 0xff);
            }
            println!(
                "lod {lod}: {:.1} ns per sample ({acc})",
                t0.elapsed().as_nanos() as f64 / count as f64
            );
        }
    }
}

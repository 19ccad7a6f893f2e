//! Mipmapped texture sampling with wrap addressing, bilinear filtering within
//! a level and a continuous blend between levels ("brilinear").
//!
//! Texels are stored as `[f32; 4]` rows (a lerp is one SIMD operation) and
//! addressed in 16.16 fixed point (one float-to-int conversion per axis).

use mpcvs_scenes::Texture;

/// `floor` without a libm call; exact for `|x| < 2^63` (texture coordinates).
#[inline(always)]
fn floor_f64(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x { t - 1.0 } else { t }
}

/// One mip level. Texels are stored unpacked as `[r, g, b, 0]` f32 so that a
/// lerp of two texels is one 4-lane SIMD operation (16 bytes per texel: the
/// price of not unpacking bytes per sample).
struct Level {
    width: u32,
    height: u32,
    width_f: f32,
    height_f: f32,
    texels: Vec<[f32; 4]>,
}

/// A baked texture ready for filtered sampling.
pub(crate) struct Sampler {
    levels: Vec<Level>,
    /// Level-0 size in texels, to turn UV derivatives into texel footprints.
    pub(crate) width0_texels: f64,
    pub(crate) height0_texels: f64,
}

/// Width, in levels, of the trilinear blend between two mip levels ("brilinear"
/// filtering); 1 would be full trilinear.
const LOD_BLEND_BAND: f32 = 0.3;

#[inline]
fn unpack(rgb: &[u8]) -> [f32; 4] {
    [f32::from(rgb[0]), f32::from(rgb[1]), f32::from(rgb[2]), 0.0]
}

#[inline(always)]
fn lerp4(a: [f32; 4], b: [f32; 4], t: f32) -> [f32; 4] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
        a[3] + (b[3] - a[3]) * t,
    ]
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
                width_f: l.width as f32,
                height_f: l.height as f32,
                texels: l.rgb.chunks_exact(3).map(unpack).collect(),
            });
        }
        const GREY: [u8; 3] = [128; 3];
        if levels.is_empty() {
            levels.push(Level {
                width: 1,
                height: 1,
                width_f: 1.0,
                height_f: 1.0,
                texels: vec![unpack(&GREY)],
            });
        }
        let (w0, h0) = (f64::from(levels[0].width), f64::from(levels[0].height));
        Sampler {
            levels,
            width0_texels: w0,
            height0_texels: h0,
        }
    }

    /// Filtered sample at texture coordinates `(tu, tv)` (any real value: the
    /// texture wraps) with level of detail `lod` (log2 of the footprint in
    /// level-0 texels). Returns RGB in 0..=255 as f32.
    #[inline]
    pub(crate) fn sample(&self, tu: f64, tv: f64, lod: f32) -> [f32; 3] {
        // Wrap once in f64 so that large coordinates keep their sub-texel precision.
        let fu = (tu - floor_f64(tu)) as f32;
        let fv = (tv - floor_f64(tv)) as f32;
        let max_level = (self.levels.len() - 1) as f32;
        let lod = lod.clamp(0.0, max_level);
        // lod >= 0, so truncation floors.
        let base = (lod as i32) as f32;
        // Blend the two levels only in a band around the midpoint between them
        // (continuous, so the image still changes smoothly with the camera),
        // so that most pixels need one bilinear footprint instead of two.
        let t = ((lod - base - 0.5) * (1.0 / LOD_BLEND_BAND) + 0.5).clamp(0.0, 1.0);
        let l0 = base as usize;
        let c = if t <= 0.0 || l0 + 1 >= self.levels.len() {
            self.bilinear(l0, fu, fv)
        } else if t >= 1.0 {
            self.bilinear(l0 + 1, fu, fv)
        } else {
            lerp4(self.bilinear(l0, fu, fv), self.bilinear(l0 + 1, fu, fv), t)
        };
        [c[0], c[1], c[2]]
    }

    /// Bilinear sample of one level at wrapped coordinates `fu, fv` in `[0, 1]`.
    #[inline]
    fn bilinear(&self, level: usize, fu: f32, fv: f32) -> [f32; 4] {
        let Some(l) = self.levels.get(level) else {
            return [0.0; 4];
        };
        // Texel centres sit at half-integers, as pixel centres do.
        let (x0, x1, tx) = wrap_pair(fu, l.width_f, l.width);
        let (y0, y1, ty) = wrap_pair(fv, l.height_f, l.height);
        let w = l.width as usize;
        let (row0, row1) = (y0 * w, y1 * w);
        let fetch = |i: usize| l.texels.get(i).copied().unwrap_or([0.0; 4]);
        let top = lerp4(fetch(row0 + x0), fetch(row0 + x1), tx);
        let bottom = lerp4(fetch(row1 + x0), fetch(row1 + x1), tx);
        lerp4(top, bottom, ty)
    }
}

/// Fractional bits of the fixed-point texel coordinates.
const SUBTEXEL_BITS: u32 = 16;
const SUBTEXEL_ONE: i32 = 1 << SUBTEXEL_BITS;
/// Largest texture side the fixed-point coordinates hold in an i32.
const MAX_SIDE_TEXELS: u32 = (i32::MAX >> SUBTEXEL_BITS) as u32;

/// The two wrapped texel indices around wrapped coordinate `f` in `[0, 1]` on
/// an axis of `size` texels (`size_f` as f32), and the weight of the second.
/// Fixed point: one float-to-int conversion, and an arithmetic shift floors.
#[inline]
fn wrap_pair(f: f32, size_f: f32, size: u32) -> (usize, usize, f32) {
    // Texel centres sit at half-integers, as pixel centres do.
    let x = (f * size_f * SUBTEXEL_ONE as f32) as i32 - SUBTEXEL_ONE / 2;
    let t = (x & (SUBTEXEL_ONE - 1)) as f32 * (1.0 / SUBTEXEL_ONE as f32);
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
        assert_eq!(wrap_pair(0.0, 4.0, 4), (3, 0, 0.5));
        assert_eq!(wrap_pair(1.0, 4.0, 4), (3, 0, 0.5));
        assert_eq!(wrap_pair(0.5, 4.0, 4), (1, 2, 0.5));
        assert_eq!(wrap_pair(0.125, 4.0, 4), (0, 1, 0.0));
    }

    #[test]
    fn constant_texture_samples_constant() {
        let t = Texture::from_rgb8("c", 8, 8, [10u8, 20, 30].repeat(64)).unwrap();
        let s = Sampler::new(&t);
        for (u, v, lod) in [(0.1, 0.2, 0.0), (-3.7, 12.25, 1.5), (0.999, 0.0, 9.0)] {
            let c = s.sample(u, v, lod);
            assert!((c[0] - 10.0).abs() < 1e-4 && (c[2] - 30.0).abs() < 1e-4);
        }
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
                let u = (k % 512) as f64 * 0.004;
                let v = (k / 512) as f64 * 0.004;
                acc += s.sample(u, v, lod)[0];
            }
            println!(
                "lod {lod}: {:.1} ns per sample ({acc})",
                t0.elapsed().as_nanos() as f64 / count as f64
            );
        }
    }
}

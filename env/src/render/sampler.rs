//! Mipmapped texture sampling with wrap addressing and trilinear filtering.
//!
//! Texels are stored packed as RGBA8 in one `u32` (red in the low byte), so a
//! bilinear footprint is four 32-bit loads from two adjacent rows.

use mpcvs_scenes::Texture;

/// One mip level, packed.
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
    /// Level-0 size in texels, to turn UV derivatives into texel footprints.
    pub(crate) width0_texels: f64,
    pub(crate) height0_texels: f64,
}

const BYTE_MASK: u32 = 0xff;

impl Sampler {
    /// Pack a texture's mip pyramid. Levels with inconsistent byte counts are
    /// dropped (the pyramid builder never produces them); a texture with no
    /// usable level samples as mid grey.
    pub(crate) fn new(texture: &Texture) -> Self {
        let mut levels = Vec::with_capacity(texture.levels.len());
        for l in &texture.levels {
            let n = l.width as usize * l.height as usize;
            if n == 0 || l.rgb.len() != 3 * n {
                break;
            }
            let texels = l
                .rgb
                .chunks_exact(3)
                .map(|p| u32::from(p[0]) | (u32::from(p[1]) << 8) | (u32::from(p[2]) << 16))
                .collect();
            levels.push(Level {
                width: l.width,
                height: l.height,
                width_f: l.width as f32,
                height_f: l.height as f32,
                texels,
            });
        }
        const GREY: u32 = 0x0080_8080;
        if levels.is_empty() {
            levels.push(Level {
                width: 1,
                height: 1,
                width_f: 1.0,
                height_f: 1.0,
                texels: vec![GREY],
            });
        }
        let (w0, h0) = (f64::from(levels[0].width), f64::from(levels[0].height));
        Sampler {
            levels,
            width0_texels: w0,
            height0_texels: h0,
        }
    }

    /// Trilinear sample at texture coordinates `(tu, tv)` (any real value: the
    /// texture wraps) with level of detail `lod` (log2 of the footprint in
    /// level-0 texels). Returns RGB in 0..=255 as f32.
    #[inline]
    pub(crate) fn sample(&self, tu: f64, tv: f64, lod: f32) -> [f32; 3] {
        // Wrap once in f64 so that large coordinates keep their sub-texel precision.
        let fu = (tu - tu.floor()) as f32;
        let fv = (tv - tv.floor()) as f32;
        let max_level = (self.levels.len() - 1) as f32;
        let lod = lod.clamp(0.0, max_level);
        let base = lod.floor();
        let t = lod - base;
        let l0 = base as usize;
        let a = self.bilinear(l0, fu, fv);
        if t <= 0.0 || l0 + 1 >= self.levels.len() {
            return a;
        }
        let b = self.bilinear(l0 + 1, fu, fv);
        [
            a[0] + (b[0] - a[0]) * t,
            a[1] + (b[1] - a[1]) * t,
            a[2] + (b[2] - a[2]) * t,
        ]
    }

    /// Bilinear sample of one level at wrapped coordinates `fu, fv` in `[0, 1]`.
    #[inline]
    fn bilinear(&self, level: usize, fu: f32, fv: f32) -> [f32; 3] {
        let Some(l) = self.levels.get(level) else {
            return [0.0; 3];
        };
        // Texel centres sit at half-integers, as pixel centres do.
        let (x0, x1, tx) = wrap_pair(fu * l.width_f - 0.5, l.width);
        let (y0, y1, ty) = wrap_pair(fv * l.height_f - 0.5, l.height);
        let w = l.width as usize;
        let row0 = y0 * w;
        let row1 = y1 * w;
        let fetch = |i: usize| l.texels.get(i).copied().unwrap_or(0);
        let c00 = fetch(row0 + x0);
        let c10 = fetch(row0 + x1);
        let c01 = fetch(row1 + x0);
        let c11 = fetch(row1 + x1);
        let mut out = [0.0f32; 3];
        for (ch, o) in out.iter_mut().enumerate() {
            let shift = 8 * ch as u32;
            let v = |c: u32| ((c >> shift) & BYTE_MASK) as f32;
            let top = v(c00) + (v(c10) - v(c00)) * tx;
            let bottom = v(c01) + (v(c11) - v(c01)) * tx;
            *o = top + (bottom - top) * ty;
        }
        out
    }
}

/// The two wrapped texel indices around continuous texel coordinate `x`
/// (centres at half-integers already removed) and the weight of the second.
#[inline]
fn wrap_pair(x: f32, size: u32) -> (usize, usize, f32) {
    let xf = x.floor();
    let t = x - xf;
    let size_i = size as i32;
    let mut i0 = xf as i32;
    // x lies in [-0.5, size - 0.5], so one correction step suffices.
    if i0 < 0 {
        i0 += size_i;
    }
    if i0 >= size_i {
        i0 -= size_i;
    }
    let mut i1 = i0 + 1;
    if i1 >= size_i {
        i1 -= size_i;
    }
    (i0.max(0) as usize, i1.max(0) as usize, t)
}

/// A continuous, monotone approximation of `log2(x)` for `x > 0` (exact at
/// powers of two, linear in between): cheap, and continuous so that the
/// trilinear blend changes smoothly with the camera.
#[inline]
pub(crate) fn log2_approx(x: f32) -> f32 {
    if !(x > f32::MIN_POSITIVE) {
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
        assert_eq!(wrap_pair(-0.25, 4).0, 3);
        assert_eq!(wrap_pair(-0.25, 4).1, 0);
        assert_eq!(wrap_pair(3.5, 4), (3, 0, 0.5));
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

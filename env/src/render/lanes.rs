//! The per-pixel arithmetic of both passes, several pixels at a time: the
//! visibility test of a row span (four or eight pixels per block), and the
//! resolve pass's depth, wrapped texture coordinates, level of detail and
//! bilinear footprints (four pixels per block).
//!
//! There are two implementations of [`Lanes`]: baseline code (scalar, and
//! SSE2 for the visibility test on x86_64), and AVX2 where the CPU has it.
//! They do the same IEEE operations in the same order on every pixel (the
//! compiler never fuses or reorders them, and the vector conversions round
//! to nearest like `as`), so they give identical bits; tests check that they
//! agree.

use super::NO_PIXEL;
use super::sampler::{LevelDims, Taps, WEIGHT_ONE, lerp, levels_at, log2_approx, taps, wrap_unit};

/// [`super::sampler::fetch`] of a footprint.
#[inline(always)]
fn fetch(texels: &[u32], (index, weights): Taps) -> u64 {
    super::sampler::fetch(texels, &index, &weights)
}

/// Pixels per block. Blocks start at multiples of this column.
pub(super) const LANES: usize = 4;

/// Pixel centres of a block's lanes relative to its first column.
const LANE_CENTRES: [f64; LANES] = [0.5, 1.5, 2.5, 3.5];

/// A triangle's planes along one row, in the order the per-pixel sums use.
pub(super) struct RowPlanes {
    /// `1/z = (w_u u + w_v) + w_c`: the row part is not folded into the
    /// constant, so depth is the same bits in every code path.
    pub(super) w_u: f64,
    pub(super) w_v: f64,
    pub(super) w_c: f64,
    /// `tu/z = uz_u u + uz_row`, `tv/z = vz_u u + vz_row`.
    pub(super) uz_u: f64,
    pub(super) uz_row: f64,
    pub(super) vz_u: f64,
    pub(super) vz_row: f64,
    /// The planes' `v` coefficients, for the level of detail.
    pub(super) w_dv: f64,
    pub(super) uz_dv: f64,
    pub(super) vz_dv: f64,
}

/// Level-of-detail anchors evaluated at once.
pub(super) const ANCHOR_LANES: usize = 4;

/// Spacing of the anchors, pixels.
const ANCHOR_STEP_PX: f64 = super::LOD_ANCHOR_PX as f64;

impl RowPlanes {
    /// `1/z` at column centre `u`.
    #[inline(always)]
    pub(super) fn inv_depth(&self, u: f64) -> f64 {
        self.w_u * u + self.w_v + self.w_c
    }

    /// Level of detail at a pixel with depth `z` and texture coordinates
    /// `tu, tv`, for a texture whose level 0 has `texels0` (width, height)
    /// texels: d(U/W)/du = (U_u - tu W_u) / W, in level-0 texels.
    #[inline(always)]
    pub(super) fn lod_from(&self, (width0, height0): (f64, f64), z: f64, tu: f64, tv: f64) -> f32 {
        let sx = width0 * z;
        let sy = height0 * z;
        let dtu_du = (self.uz_u - tu * self.w_u) * sx;
        let dtv_du = (self.vz_u - tv * self.w_u) * sy;
        let dtu_dv = (self.uz_dv - tu * self.w_dv) * sx;
        let dtv_dv = (self.vz_dv - tv * self.w_dv) * sy;
        let footprint_sq =
            (dtu_du * dtu_du + dtv_du * dtv_du).max(dtu_dv * dtu_dv + dtv_dv * dtv_dv) as f32;
        0.5 * log2_approx(footprint_sq)
    }

    /// Level of detail on the plane at column centre `u`; NaN where the
    /// plane is behind the camera there.
    #[inline(always)]
    pub(super) fn lod_at(&self, texels0: (f64, f64), u: f64) -> f32 {
        let inv_z = self.inv_depth(u);
        if inv_z > 0.0 {
            let z = 1.0 / inv_z;
            let tu = (self.uz_u * u + self.uz_row) * z;
            let tv = (self.vz_u * u + self.vz_row) * z;
            self.lod_from(texels0, z, tu, tv)
        } else {
            f32::NAN
        }
    }
}

/// One block of a run: its first column, and the run's columns
/// `start..end` (the lanes outside keep their depth).
#[derive(Clone, Copy)]
pub(super) struct Block {
    pub(super) col: u32,
    pub(super) start: u32,
    pub(super) end: u32,
}

impl Block {
    #[inline(always)]
    fn inside(&self, lane: usize) -> bool {
        (self.start..self.end).contains(&(self.col + lane as u32))
    }
}

/// Level of detail across a block: `left + (right - left) * along[lane]`.
#[derive(Clone, Copy)]
pub(super) struct LodRamp<'a> {
    pub(super) left: f32,
    pub(super) right: f32,
    pub(super) along: &'a [f32; LANES],
}

/// The blend between two consecutive mip levels `first` and `first + 1`
/// (of `count`, the coarsest at level of detail `max_lod`): per pixel the
/// weight of the second in `0..=256`, or [`MIX_OTHER`] when a sample reads
/// other levels.
#[derive(Clone, Copy)]
pub(super) struct Mix {
    pub(super) first: u32,
    pub(super) max_lod: f32,
    pub(super) count: u32,
}

/// See [`Mix`].
pub(super) const MIX_OTHER: u32 = u32::MAX;

impl Mix {
    /// The weight of the second level at level of detail `lod`.
    #[inline(always)]
    fn weight(&self, lod: f32) -> u32 {
        let first = self.first as usize;
        match levels_at(lod, self.max_lod, self.count as usize) {
            (l, t) if l == first => t,
            (l, 0) if l == first + 1 => WEIGHT_ONE,
            _ => MIX_OTHER,
        }
    }
}

/// A mip level to sample: its addressing and texels.
pub(super) type LevelRef<'a> = (LevelDims, &'a [u32]);

/// A block's slices of the row buffers, and the mip levels to sample: one
/// (its bilinear samples go to `colour`), or two with `mix` (the blend of
/// their samples by the weights, which go to `mix` too; lanes weighted
/// [`MIX_OTHER`] get the second level's sample).
pub(super) struct BlockOut<'a> {
    pub(super) z: &'a mut [f32; LANES],
    pub(super) fu: &'a mut [f32; LANES],
    pub(super) fv: &'a mut [f32; LANES],
    pub(super) lod: &'a mut [f32; LANES],
    pub(super) levels: &'a [LevelRef<'a>],
    pub(super) colour: &'a mut [u64; LANES],
    pub(super) mix: Option<(Mix, &'a mut [u32; LANES])>,
}

/// Per-triangle constants of the visibility test: a pixel centre `u` of a
/// row with edge row parts `r` and `1/z` row part `rw` passes when every
/// `edge_a[e] * u + r[e] >= threshold[e]` and `w = inv_depth_a * u + rw` is
/// nearer than the buffer's (`w > slot`) and farther than the near plane
/// (`w < inv_near`). Then the buffers take `w` and `id`.
pub(super) struct SpanTest {
    pub(super) edge_a: [f32; 3],
    pub(super) threshold: [f32; 3],
    pub(super) inv_depth_a: f32,
    pub(super) inv_near: f32,
    pub(super) id: u32,
}

/// Widest tile, in 8-pixel blocks.
pub(super) const TILE_BLOCKS: usize = 6;

/// A rectangle of rows tested whole (at most `8 * TILE_BLOCKS` columns):
/// rows `rows.0..rows.0 + rows.1`, each
/// over columns `cols.0..cols.0 + cols.1`, `stride` entries apart in the
/// buffers. Row `row` has centre `v = row as f32 + 0.5`, edge row parts
/// `edge_b[e] * v + edge_c[e]` and `1/z` row part `b * v + c` from
/// `inv_depth_bc`, as in the row-by-row pass.
pub(super) struct Tile {
    pub(super) edge_b: [f32; 3],
    pub(super) edge_c: [f32; 3],
    pub(super) inv_depth_bc: [f32; 2],
    pub(super) rows: (u32, u32),
    pub(super) cols: (u32, u32),
    pub(super) stride: usize,
}

impl Tile {
    /// Row `k`'s centre and edge and `1/z` row parts.
    #[inline(always)]
    fn row(&self, k: u32) -> (f32, [f32; 3], f32) {
        let v = (self.rows.0 + k) as i32 as f32 + 0.5;
        let r = [0, 1, 2].map(|e| self.edge_b[e] * v + self.edge_c[e]);
        (v, r, self.inv_depth_bc[0] * v + self.inv_depth_bc[1])
    }
}

/// The block arithmetic.
pub(super) trait Lanes: Copy {
    /// [`Lanes::span`] over every row of a tile; the buffers start at the
    /// tile's first pixel and hold whole blocks of its last row.
    #[inline(always)]
    fn tile(self, t: &SpanTest, tile: &Tile, w: &mut [f32], ids: &mut [u32]) {
        for k in 0..tile.rows.1 {
            let (_, r, rw) = tile.row(k);
            let start = k as usize * tile.stride;
            let w = w.get_mut(start..).unwrap_or_default();
            let ids = ids.get_mut(start..).unwrap_or_default();
            self.span(t, &r, rw, tile.cols, w, ids);
        }
    }

    /// The visibility test of columns `c0..c0 + len` of a row (see
    /// [`SpanTest`]) against the buffers `w` and `ids`, which start at column
    /// `c0` and hold at least `len + 7` entries (whole blocks; the lanes past
    /// the span keep their values).
    fn span(
        self,
        t: &SpanTest,
        r: &[f32; 3],
        rw: f32,
        cols: (u32, u32),
        w: &mut [f32],
        ids: &mut [u32],
    );

    /// [`RowPlanes::lod_at`] at [`ANCHOR_LANES`] anchors from column centre
    /// `u` on, for a texture with `texels0` level-0 texels.
    fn anchor_lods(self, p: &RowPlanes, texels0: (f64, f64), u: f64, out: &mut [f32; ANCHOR_LANES]);

    /// Depth of the block's pixels in the run ([`NO_PIXEL`] where the plane
    /// is behind the camera); the other lanes keep theirs.
    fn depth(self, p: &RowPlanes, b: Block, z: &mut [f32; LANES]);

    /// Depth as [`Lanes::depth`], plus wrapped texture coordinates, level
    /// of detail and footprints for every lane (garbage for pixels outside
    /// the run or behind the camera).
    fn coords(self, p: &RowPlanes, b: Block, lod: LodRamp, out: BlockOut);
}

/// Baseline code.
#[derive(Clone, Copy)]
pub(super) struct Scalar;

/// [`Lanes::span`] pixel by pixel.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
#[inline(always)]
fn span_scalar(
    t: &SpanTest,
    r: &[f32; 3],
    rw: f32,
    (c0, len): (u32, u32),
    w: &mut [f32],
    ids: &mut [u32],
) {
    for ((slot, id), c) in w.iter_mut().zip(ids).zip(c0..c0 + len) {
        let u = c as i32 as f32 + 0.5;
        let inside = (0..3).fold(true, |acc, e| {
            acc & (t.edge_a[e] * u + r[e] >= t.threshold[e])
        });
        let wu = t.inv_depth_a * u + rw;
        if inside & (wu > *slot) & (wu < t.inv_near) {
            *slot = wu;
            *id = t.id;
        }
    }
}

impl Lanes for Scalar {
    #[cfg(not(target_arch = "x86_64"))]
    #[inline(always)]
    fn span(
        self,
        t: &SpanTest,
        r: &[f32; 3],
        rw: f32,
        cols: (u32, u32),
        w: &mut [f32],
        ids: &mut [u32],
    ) {
        span_scalar(t, r, rw, cols, w, ids);
    }

    /// SSE2 (part of the x86_64 baseline), four pixels at a time.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn span(
        self,
        t: &SpanTest,
        r: &[f32; 3],
        rw: f32,
        (c0, len): (u32, u32),
        w: &mut [f32],
        ids: &mut [u32],
    ) {
        use std::arch::x86_64::*;
        // SAFETY: SSE2 is part of the x86_64 baseline, so the intrinsics are
        // always available; memory is accessed only through the array helpers.
        unsafe {
            let blocks = w
                .as_chunks_mut::<4>()
                .0
                .iter_mut()
                .zip(ids.as_chunks_mut::<4>().0)
                .take(len.div_ceil(4) as usize);
            let lane = _mm_setr_epi32(0, 1, 2, 3);
            // Exact: columns are small integers.
            let mut u = _mm_add_ps(
                _mm_cvtepi32_ps(_mm_add_epi32(_mm_set1_epi32(c0 as i32), lane)),
                _mm_set1_ps(0.5),
            );
            let mut left = _mm_set1_epi32(len as i32);
            for (w_block, id_block) in blocks {
                let mut inside = _mm_castsi128_ps(_mm_cmplt_epi32(lane, left));
                for e in 0..3 {
                    let value =
                        _mm_add_ps(_mm_mul_ps(_mm_set1_ps(t.edge_a[e]), u), _mm_set1_ps(r[e]));
                    inside = _mm_and_ps(inside, _mm_cmpge_ps(value, _mm_set1_ps(t.threshold[e])));
                }
                let wu = _mm_add_ps(_mm_mul_ps(_mm_set1_ps(t.inv_depth_a), u), _mm_set1_ps(rw));
                let slot = sse::load_f32x4(w_block);
                let pass = _mm_and_ps(
                    inside,
                    _mm_and_ps(
                        _mm_cmpgt_ps(wu, slot),
                        _mm_cmplt_ps(wu, _mm_set1_ps(t.inv_near)),
                    ),
                );
                sse::store_f32x4(
                    w_block,
                    _mm_or_ps(_mm_and_ps(pass, wu), _mm_andnot_ps(pass, slot)),
                );
                let pass = _mm_castps_si128(pass);
                let old = sse::load_u32x4(id_block);
                let new = _mm_set1_epi32(t.id as i32);
                sse::store_u32x4(
                    id_block,
                    _mm_or_si128(_mm_and_si128(pass, new), _mm_andnot_si128(pass, old)),
                );
                u = _mm_add_ps(u, _mm_set1_ps(4.0));
                left = _mm_sub_epi32(left, _mm_set1_epi32(4));
            }
        }
    }

    #[inline(always)]
    fn anchor_lods(
        self,
        p: &RowPlanes,
        texels0: (f64, f64),
        u: f64,
        out: &mut [f32; ANCHOR_LANES],
    ) {
        for (k, o) in out.iter_mut().enumerate() {
            *o = p.lod_at(texels0, u + ANCHOR_STEP_PX * k as f64);
        }
    }

    #[inline(always)]
    fn depth(self, p: &RowPlanes, b: Block, z: &mut [f32; LANES]) {
        let base = f64::from(b.col);
        for (i, z) in z.iter_mut().enumerate() {
            let inv_z = p.inv_depth(base + LANE_CENTRES[i]);
            // NaN fails the test too.
            let d = if inv_z > 0.0 {
                (1.0 / inv_z) as f32
            } else {
                NO_PIXEL
            };
            if b.inside(i) {
                *z = d;
            }
        }
    }

    #[inline(always)]
    fn coords(self, p: &RowPlanes, b: Block, lod: LodRamp, mut out: BlockOut) {
        let base = f64::from(b.col);
        for i in 0..LANES {
            let u = base + LANE_CENTRES[i];
            let inv_z = p.inv_depth(u);
            let depth = 1.0 / inv_z;
            let d = if inv_z > 0.0 { depth as f32 } else { NO_PIXEL };
            if b.inside(i) {
                out.z[i] = d;
            }
            let fu = wrap_unit((p.uz_u * u + p.uz_row) * depth);
            let fv = wrap_unit((p.vz_u * u + p.vz_row) * depth);
            out.fu[i] = fu;
            out.fv[i] = fv;
            let l = lod.left + (lod.right - lod.left) * lod.along[i];
            out.lod[i] = l;
            let sample = |(d, texels): &LevelRef| fetch(texels, taps(d, fu, fv));
            match (out.levels, &mut out.mix) {
                ([level], _) => out.colour[i] = sample(level),
                ([first, second], Some((m, w))) => {
                    w[i] = m.weight(l);
                    out.colour[i] = lerp(sample(first), sample(second), w[i].min(WEIGHT_ONE));
                }
                _ => {}
            }
        }
    }
}

/// AVX2 code; a value proves that the CPU has AVX2.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) struct Avx2(());

#[cfg(target_arch = "x86_64")]
impl Avx2 {
    /// # Safety
    /// The CPU must support AVX2.
    #[inline(always)]
    pub(super) unsafe fn new_unchecked() -> Self {
        Avx2(())
    }

    /// `Some` when the CPU supports AVX2.
    #[cfg(test)]
    pub(super) fn detect() -> Option<Self> {
        // SAFETY: checked just before.
        std::arch::is_x86_feature_detected!("avx2").then(|| unsafe { Self::new_unchecked() })
    }
}

#[cfg(target_arch = "x86_64")]
impl Lanes for Avx2 {
    #[inline(always)]
    fn tile(self, t: &SpanTest, tile: &Tile, w: &mut [f32], ids: &mut [u32]) {
        // SAFETY: an `Avx2` value exists only when the CPU supports AVX2.
        unsafe { avx2::tile(t, tile, w, ids) }
    }

    #[inline(always)]
    fn span(
        self,
        t: &SpanTest,
        r: &[f32; 3],
        rw: f32,
        cols: (u32, u32),
        w: &mut [f32],
        ids: &mut [u32],
    ) {
        // SAFETY: an `Avx2` value exists only when the CPU supports AVX2.
        unsafe { avx2::span(t, r, rw, cols, w, ids) }
    }

    #[inline(always)]
    fn anchor_lods(
        self,
        p: &RowPlanes,
        texels0: (f64, f64),
        u: f64,
        out: &mut [f32; ANCHOR_LANES],
    ) {
        // SAFETY: an `Avx2` value exists only when the CPU supports AVX2.
        unsafe { avx2::anchor_lods(p, texels0, u, out) }
    }

    #[inline(always)]
    fn depth(self, p: &RowPlanes, b: Block, z: &mut [f32; LANES]) {
        // SAFETY: an `Avx2` value exists only when the CPU supports AVX2.
        unsafe { avx2::depth(p, b, z) }
    }

    #[inline(always)]
    fn coords(self, p: &RowPlanes, b: Block, lod: LodRamp, out: BlockOut) {
        // SAFETY: an `Avx2` value exists only when the CPU supports AVX2.
        unsafe { avx2::coords(p, b, lod, out) }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{
        ANCHOR_LANES, Block, BlockOut, LANES, LevelDims, LevelRef, LodRamp, MIX_OTHER, Mix,
        NO_PIXEL, RowPlanes, SpanTest, TILE_BLOCKS, Tile,
    };
    use crate::render::sampler::{LANE_HALF, LOD_BLEND_SCALE, ROUND_F32, ROUND_F64, WEIGHT_ONE};
    use std::arch::x86_64::*;

    /// # Safety
    /// The CPU must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn tile(t: &SpanTest, tile: &Tile, w: &mut [f32], ids: &mut [u32]) {
        let (c0, len) = tile.cols;
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let blocks = len.div_ceil(8) as usize;
        // The column centres and lane masks of the blocks of a row, the
        // same for every row. Exact: small integers.
        let col = |k: i32| _mm256_add_epi32(_mm256_set1_epi32(c0 as i32 + 8 * k), lane);
        let block = std::array::from_fn::<i32, TILE_BLOCKS, _>(|k| k as i32);
        let u = block.map(|k| _mm256_add_ps(_mm256_cvtepi32_ps(col(k)), _mm256_set1_ps(0.5)));
        let inside = block.map(|k| {
            _mm256_castsi256_ps(_mm256_cmpgt_epi32(
                _mm256_set1_epi32(len as i32 - 8 * k),
                lane,
            ))
        });
        let edge_a = t.edge_a.map(|x| _mm256_set1_ps(x));
        let threshold = t.threshold.map(|x| _mm256_set1_ps(x));
        let w_a = _mm256_set1_ps(t.inv_depth_a);
        let inv_near = _mm256_set1_ps(t.inv_near);
        let id = _mm256_set1_epi32(t.id as i32);
        for k in 0..tile.rows.1 {
            let (_, r, rw) = tile.row(k);
            let edge_row = r.map(|x| _mm256_set1_ps(x));
            let w_row = _mm256_set1_ps(rw);
            let start = k as usize * tile.stride;
            let (Some(w), Some(ids)) = (
                w.get_mut(start..start + 8 * blocks),
                ids.get_mut(start..start + 8 * blocks),
            ) else {
                continue;
            };
            let row = w
                .as_chunks_mut::<8>()
                .0
                .iter_mut()
                .zip(ids.as_chunks_mut::<8>().0);
            for ((w_block, id_block), (&u, &inside)) in row.zip(u.iter().zip(&inside)) {
                let mut pass = inside;
                for e in 0..3 {
                    let value = _mm256_add_ps(_mm256_mul_ps(edge_a[e], u), edge_row[e]);
                    pass = _mm256_and_ps(pass, _mm256_cmp_ps::<_CMP_GE_OQ>(value, threshold[e]));
                }
                let wu = _mm256_add_ps(_mm256_mul_ps(w_a, u), w_row);
                let slot = load_f32x8(w_block);
                let pass = _mm256_and_ps(
                    pass,
                    _mm256_and_ps(
                        _mm256_cmp_ps::<_CMP_GT_OQ>(wu, slot),
                        _mm256_cmp_ps::<_CMP_LT_OQ>(wu, inv_near),
                    ),
                );
                store_f32x8(w_block, _mm256_blendv_ps(slot, wu, pass));
                let old = load_u32x8(id_block);
                store_u32x8(
                    id_block,
                    _mm256_blendv_epi8(old, id, _mm256_castps_si256(pass)),
                );
            }
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn span(
        t: &SpanTest,
        r: &[f32; 3],
        rw: f32,
        (c0, len): (u32, u32),
        w: &mut [f32],
        ids: &mut [u32],
    ) {
        let blocks = w
            .as_chunks_mut::<8>()
            .0
            .iter_mut()
            .zip(ids.as_chunks_mut::<8>().0)
            .take(len.div_ceil(8) as usize);
        let lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        // Exact: columns are small integers.
        let mut u = _mm256_add_ps(
            _mm256_cvtepi32_ps(_mm256_add_epi32(_mm256_set1_epi32(c0 as i32), lane)),
            _mm256_set1_ps(0.5),
        );
        let mut left = _mm256_set1_epi32(len as i32);
        let edge_a = t.edge_a.map(|x| _mm256_set1_ps(x));
        let edge_row = r.map(|x| _mm256_set1_ps(x));
        let threshold = t.threshold.map(|x| _mm256_set1_ps(x));
        let (w_a, w_row) = (_mm256_set1_ps(t.inv_depth_a), _mm256_set1_ps(rw));
        let inv_near = _mm256_set1_ps(t.inv_near);
        let id = _mm256_set1_epi32(t.id as i32);
        for (w_block, id_block) in blocks {
            let mut inside = _mm256_castsi256_ps(_mm256_cmpgt_epi32(left, lane));
            for e in 0..3 {
                let value = _mm256_add_ps(_mm256_mul_ps(edge_a[e], u), edge_row[e]);
                inside = _mm256_and_ps(inside, _mm256_cmp_ps::<_CMP_GE_OQ>(value, threshold[e]));
            }
            let wu = _mm256_add_ps(_mm256_mul_ps(w_a, u), w_row);
            let slot = load_f32x8(w_block);
            let pass = _mm256_and_ps(
                inside,
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GT_OQ>(wu, slot),
                    _mm256_cmp_ps::<_CMP_LT_OQ>(wu, inv_near),
                ),
            );
            store_f32x8(w_block, _mm256_blendv_ps(slot, wu, pass));
            let old = load_u32x8(id_block);
            store_u32x8(
                id_block,
                _mm256_blendv_epi8(old, id, _mm256_castps_si256(pass)),
            );
            u = _mm256_add_ps(u, _mm256_set1_ps(8.0));
            left = _mm256_sub_epi32(left, _mm256_set1_epi32(8));
        }
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn anchor_lods(
        p: &RowPlanes,
        (width0, height0): (f64, f64),
        u: f64,
        out: &mut [f32; ANCHOR_LANES],
    ) {
        let set = |x: f64| _mm256_set1_pd(x);
        // Exact: small integers plus 1/2.
        let u = _mm256_add_pd(set(u), _mm256_setr_pd(0.0, 8.0, 16.0, 24.0));
        let inv_z = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(set(p.w_u), u), set(p.w_v)),
            set(p.w_c),
        );
        let z = _mm256_div_pd(set(1.0), inv_z);
        let plane =
            |a: f64, row: f64| _mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(set(a), u), set(row)), z);
        let (tu, tv) = (plane(p.uz_u, p.uz_row), plane(p.vz_u, p.vz_row));
        let (sx, sy) = (
            _mm256_mul_pd(set(width0), z),
            _mm256_mul_pd(set(height0), z),
        );
        let slope = |a: f64, t: __m256d, w: f64, s: __m256d| {
            _mm256_mul_pd(_mm256_sub_pd(set(a), _mm256_mul_pd(t, set(w))), s)
        };
        let dtu_du = slope(p.uz_u, tu, p.w_u, sx);
        let dtv_du = slope(p.vz_u, tv, p.w_u, sy);
        let dtu_dv = slope(p.uz_dv, tu, p.w_dv, sx);
        let dtv_dv = slope(p.vz_dv, tv, p.w_dv, sy);
        let norm = |a: __m256d, b: __m256d| _mm256_add_pd(_mm256_mul_pd(a, a), _mm256_mul_pd(b, b));
        let (along_u, along_v) = (norm(dtu_du, dtv_du), norm(dtu_dv, dtv_dv));
        // `f64::max` takes the other operand where one is NaN; `max_pd`
        // returns its second then, so patch the case of a NaN second.
        let max = _mm256_max_pd(along_u, along_v);
        let nan_v = _mm256_cmp_pd::<_CMP_UNORD_Q>(along_v, along_v);
        let x = _mm256_cvtpd_ps(_mm256_blendv_pd(max, along_u, nan_v));
        // `log2_approx`.
        let bits = _mm_castps_si128(x);
        let tiny = _mm_or_ps(
            _mm_cmpunord_ps(x, x),
            _mm_cmple_ps(x, _mm_set1_ps(f32::MIN_POSITIVE)),
        );
        let exponent = _mm_sub_epi32(_mm_srli_epi32::<23>(bits), _mm_set1_epi32(127));
        let mantissa = _mm_castsi128_ps(_mm_or_si128(
            _mm_and_si128(bits, _mm_set1_epi32((1 << 23) - 1)),
            _mm_set1_epi32(0x3f80_0000),
        ));
        let log2 = _mm_add_ps(
            _mm_cvtepi32_ps(exponent),
            _mm_sub_ps(mantissa, _mm_set1_ps(1.0)),
        );
        let log2 = _mm_blendv_ps(log2, _mm_set1_ps(-126.0), tiny);
        let lod = _mm_mul_ps(_mm_set1_ps(0.5), log2);
        // NaN where the plane is behind the camera: the f64 mask as f32
        // lanes via 1.0 and 0.0 (exact in both widths).
        let ahead = _mm256_cmp_pd::<_CMP_GT_OQ>(inv_z, _mm256_setzero_pd());
        let ahead = _mm256_cvtpd_ps(_mm256_and_pd(ahead, set(1.0)));
        let ahead = _mm_cmpeq_ps(ahead, _mm_set1_ps(1.0));
        store_f32x4(out, _mm_blendv_ps(_mm_set1_ps(f32::NAN), lod, ahead));
    }

    /// `1/z` and the column centres of a block.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn inv_depth(p: &RowPlanes, b: Block) -> (__m256d, __m256d) {
        let u = _mm256_add_pd(
            _mm256_set1_pd(f64::from(b.col)),
            _mm256_setr_pd(0.5, 1.5, 2.5, 3.5),
        );
        let inv_z = _mm256_add_pd(
            _mm256_add_pd(
                _mm256_mul_pd(_mm256_set1_pd(p.w_u), u),
                _mm256_set1_pd(p.w_v),
            ),
            _mm256_set1_pd(p.w_c),
        );
        (u, inv_z)
    }

    /// The block's depths in f32, [`NO_PIXEL`] where `1/z > 0` fails (NaN
    /// too: an ordered comparison), merged into `z` for the lanes inside.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn merge_depth(b: Block, inv_z: __m256d, depth: __m256d, z: &mut [f32; LANES]) {
        let seen = _mm256_cmp_pd::<_CMP_GT_OQ>(inv_z, _mm256_setzero_pd());
        let d = _mm256_cvtpd_ps(_mm256_blendv_pd(
            _mm256_set1_pd(f64::from(NO_PIXEL)),
            depth,
            seen,
        ));
        // Columns are below 2^31 (they index an image).
        let col = _mm_add_epi32(_mm_set1_epi32(b.col as i32), _mm_setr_epi32(0, 1, 2, 3));
        let inside = _mm_andnot_si128(
            _mm_cmpgt_epi32(_mm_set1_epi32(b.start as i32), col),
            _mm_cmpgt_epi32(_mm_set1_epi32(b.end as i32), col),
        );
        let old = load_f32x4(z);
        store_f32x4(z, _mm_blendv_ps(old, d, _mm_castsi128_ps(inside)));
    }

    /// [`super::wrap_unit`] on four lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn wrap_unit(x: __m256d) -> __m128 {
        let r = _mm256_set1_pd(ROUND_F64);
        let nearest = _mm256_sub_pd(_mm256_add_pd(x, r), r);
        let above = _mm256_cmp_pd::<_CMP_GT_OQ>(nearest, x);
        let floor = _mm256_blendv_pd(nearest, _mm256_sub_pd(nearest, _mm256_set1_pd(1.0)), above);
        _mm256_cvtpd_ps(_mm256_sub_pd(x, floor))
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn depth(p: &RowPlanes, b: Block, z: &mut [f32; LANES]) {
        let (_, inv_z) = inv_depth(p, b);
        let depth = _mm256_div_pd(_mm256_set1_pd(1.0), inv_z);
        merge_depth(b, inv_z, depth, z);
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn coords(p: &RowPlanes, b: Block, lod: LodRamp, out: BlockOut) {
        let (u, inv_z) = inv_depth(p, b);
        let depth = _mm256_div_pd(_mm256_set1_pd(1.0), inv_z);
        merge_depth(b, inv_z, depth, out.z);
        let plane = |a: f64, row: f64| {
            _mm256_mul_pd(
                _mm256_add_pd(_mm256_mul_pd(_mm256_set1_pd(a), u), _mm256_set1_pd(row)),
                depth,
            )
        };
        let fu = wrap_unit(plane(p.uz_u, p.uz_row));
        let fv = wrap_unit(plane(p.vz_u, p.vz_row));
        store_f32x4(out.fu, fu);
        store_f32x4(out.fv, fv);
        let ramp = _mm_mul_ps(_mm_set1_ps(lod.right - lod.left), load_f32x4(lod.along));
        let l = _mm_add_ps(_mm_set1_ps(lod.left), ramp);
        store_f32x4(out.lod, l);
        let sample = |(d, texels): &LevelRef| {
            let (index, weight) = taps(d, fu, fv);
            fetch(texels, index, weight)
        };
        match (out.levels, out.mix) {
            ([level], _) => store_u64x4(out.colour, sample(level)),
            ([first, second], Some((m, w))) => {
                let weight = mix_weight(&m, l);
                store_u32x4(w, weight);
                let t = _mm_min_epu32(weight, splat_u32(WEIGHT_ONE));
                // Where every lane weighs one level alone, the lerp gives
                // that level's samples exactly: skip the other.
                let all = |w: u32| {
                    _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(t, splat_u32(w)))) == 0xf
                };
                let colour = if all(0) {
                    sample(first)
                } else if all(WEIGHT_ONE) {
                    sample(second)
                } else {
                    lerp(sample(first), sample(second), t)
                };
                store_u64x4(out.colour, colour);
            }
            _ => {}
        }
    }

    /// Each 64-bit lane's low 32 bits of `x` (below 2^16) in all four of
    /// its 16-bit lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn spread_u16(x: __m128i) -> __m256i {
        let pattern = _mm256_setr_epi8(
            0, 1, 0, 1, 0, 1, 0, 1, 8, 9, 8, 9, 8, 9, 8, 9, 0, 1, 0, 1, 0, 1, 0, 1, 8, 9, 8, 9, 8,
            9, 8, 9,
        );
        _mm256_shuffle_epi8(_mm256_cvtepu32_epi64(x), pattern)
    }

    /// `sampler::fetch` on four lanes: the packed texels by a masked gather
    /// (lanes past the level read 0, as there), widened to the unpacked
    /// layout (a byte to a 16-bit lane, the zero fourth byte included) and
    /// weighted in 16-bit lanes (every product and sum stays below 2^16, as
    /// in the scalar SWAR sum).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn fetch(texels: &[u32], index: [__m128i; 4], weight: [__m128i; 4]) -> __m256i {
        // Levels hold at most 2^28 texels (`MAX_SIDE_TEXELS`), so the
        // gather's signed 32-bit indices are exact for every lane it reads.
        let Some(last) = texels.len().min(i32::MAX as usize).checked_sub(1) else {
            return _mm256_setzero_si256();
        };
        let last = splat_u32(last as u32);
        let mut sum = _mm256_set1_epi64x(LANE_HALF as i64);
        for (i, w) in index.into_iter().zip(weight) {
            let inside = _mm_cmpeq_epi32(_mm_min_epu32(i, last), i);
            // SAFETY: the lanes read are those with `i <= last`, that is
            // inside `texels` (4-byte elements from its start); the others
            // are masked off and take 0.
            let packed = unsafe {
                _mm_mask_i32gather_epi32::<4>(
                    _mm_setzero_si128(),
                    texels.as_ptr().cast(),
                    i,
                    inside,
                )
            };
            let texel = _mm256_cvtepu8_epi16(packed);
            sum = _mm256_add_epi16(sum, _mm256_mullo_epi16(texel, spread_u16(w)));
        }
        _mm256_srli_epi16::<8>(sum)
    }

    /// `sampler::lerp` on four lanes, for weights `t` in `0..=256`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lerp(a: __m256i, b: __m256i, t: __m128i) -> __m256i {
        let t = spread_u16(t);
        let s = _mm256_sub_epi16(_mm256_set1_epi16(WEIGHT_ONE as i16), t);
        let sum = _mm256_add_epi16(
            _mm256_set1_epi64x(LANE_HALF as i64),
            _mm256_add_epi16(_mm256_mullo_epi16(a, s), _mm256_mullo_epi16(b, t)),
        );
        _mm256_srli_epi16::<8>(sum)
    }

    /// `_mm_set1_epi32` of a non-negative `u32` below 2^31.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn splat_u32(x: u32) -> __m128i {
        _mm_set1_epi32(x as i32)
    }

    /// `round_to_i32` of `sampler.rs` on four lanes.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn round_to_i32(x: __m128) -> __m128i {
        _mm_sub_epi32(
            _mm_castps_si128(_mm_add_ps(x, _mm_set1_ps(ROUND_F32))),
            _mm_set1_epi32(ROUND_F32.to_bits() as i32),
        )
    }

    /// [`Mix::weight`] on four lanes (the steps of `levels_at`; `max` and
    /// `min` take their second operand for NaN, as `f32::max` does here,
    /// and `clamp` on a non-NaN value is `max` then `min` up to the sign of
    /// zero, which the rounding below erases).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn mix_weight(m: &Mix, lod: __m128) -> __m128i {
        let lod = _mm_min_ps(_mm_max_ps(lod, _mm_setzero_ps()), _mm_set1_ps(m.max_lod));
        let half = _mm_set1_ps(0.5);
        let base = _mm_max_epi32(round_to_i32(_mm_sub_ps(lod, half)), _mm_setzero_si128());
        let t = _mm_add_ps(
            _mm_mul_ps(
                _mm_sub_ps(_mm_sub_ps(lod, _mm_cvtepi32_ps(base)), half),
                _mm_set1_ps(LOD_BLEND_SCALE),
            ),
            half,
        );
        let t = _mm_min_ps(_mm_max_ps(t, _mm_setzero_ps()), _mm_set1_ps(1.0));
        let t8 = round_to_i32(_mm_mul_ps(t, _mm_set1_ps(WEIGHT_ONE as f32)));
        // Level counts are small, so the signed comparisons are exact.
        let low = _mm_or_si128(
            _mm_cmpeq_epi32(t8, _mm_setzero_si128()),
            _mm_cmpgt_epi32(base, _mm_set1_epi32(m.count as i32 - 2)),
        );
        let high = _mm_andnot_si128(low, _mm_cmpgt_epi32(t8, splat_u32(WEIGHT_ONE - 1)));
        // `high` is all ones, i.e. -1: subtracting it steps up a level.
        let level = _mm_sub_epi32(base, high);
        let weight = _mm_andnot_si128(_mm_or_si128(low, high), t8);
        let is_first = _mm_cmpeq_epi32(level, splat_u32(m.first));
        let is_second = _mm_and_si128(
            _mm_cmpeq_epi32(level, splat_u32(m.first + 1)),
            _mm_cmpeq_epi32(weight, _mm_setzero_si128()),
        );
        let other = _mm_andnot_si128(_mm_or_si128(is_first, is_second), splat_u32(MIX_OTHER));
        _mm_or_si128(
            _mm_or_si128(
                _mm_and_si128(is_first, weight),
                _mm_and_si128(is_second, splat_u32(WEIGHT_ONE)),
            ),
            other,
        )
    }

    /// The scalar `wrap_pair` of `sampler.rs` on four lanes: the two texel
    /// indices and the weight of the second.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn wrap_pair(f: __m128, size_sub: f32, size: u32) -> (__m128i, __m128i, __m128i) {
        let x = _mm_sub_epi32(
            _mm_sub_epi32(
                _mm_castps_si128(_mm_add_ps(
                    _mm_mul_ps(f, _mm_set1_ps(size_sub)),
                    _mm_set1_ps(ROUND_F32),
                )),
                _mm_set1_epi32(ROUND_F32.to_bits() as i32),
            ),
            _mm_set1_epi32(128),
        );
        let t = _mm_and_si128(x, _mm_set1_epi32(255));
        let i = _mm_srai_epi32::<8>(x);
        let size = size as i32;
        let i0 = _mm_add_epi32(
            i,
            _mm_and_si128(_mm_set1_epi32(size), _mm_srai_epi32::<31>(i)),
        );
        let i1 = _mm_add_epi32(i, _mm_set1_epi32(1));
        let i1 = _mm_andnot_si128(_mm_cmpgt_epi32(i1, _mm_set1_epi32(size - 1)), i1);
        (i0, i1, t)
    }

    /// [`super::taps`] on four lanes: indices and weights by tap.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn taps(d: &LevelDims, fu: __m128, fv: __m128) -> ([__m128i; 4], [__m128i; 4]) {
        let (x0, x1, tx) = wrap_pair(fu, d.width_sub, d.width);
        let (y0, y1, ty) = wrap_pair(fv, d.height_sub, d.height);
        let width = _mm_set1_epi32(d.width as i32);
        let (row0, row1) = (_mm_mullo_epi32(y0, width), _mm_mullo_epi32(y1, width));
        let index = [
            _mm_add_epi32(row0, x0),
            _mm_add_epi32(row0, x1),
            _mm_add_epi32(row1, x0),
            _mm_add_epi32(row1, x1),
        ];
        let one = _mm_set1_epi32(256);
        let (sx, sy) = (_mm_sub_epi32(one, tx), _mm_sub_epi32(one, ty));
        let round =
            |a, b| _mm_srli_epi32::<8>(_mm_add_epi32(_mm_mullo_epi32(a, b), _mm_set1_epi32(128)));
        let (w00, w10, w01) = (round(sx, sy), round(tx, sy), round(sx, ty));
        // All ones (-1) where the three sum to 257: the first gives one back.
        let over = _mm_cmpgt_epi32(_mm_add_epi32(_mm_add_epi32(w00, w10), w01), one);
        let w00 = _mm_add_epi32(w00, over);
        let w11 = _mm_sub_epi32(one, _mm_add_epi32(_mm_add_epi32(w00, w10), w01));
        (index, [w00, w10, w01, w11])
    }

    // SAFETY (these three and `store_u64x4`): the reference covers exactly
    // the bytes accessed, and the unaligned forms need no alignment.
    #[inline(always)]
    fn load_f32x4(a: &[f32; LANES]) -> __m128 {
        unsafe { _mm_loadu_ps(a.as_ptr()) }
    }

    #[inline(always)]
    fn store_f32x4(a: &mut [f32; LANES], v: __m128) {
        unsafe { _mm_storeu_ps(a.as_mut_ptr(), v) }
    }

    #[inline(always)]
    fn store_u32x4(a: &mut [u32; LANES], v: __m128i) {
        unsafe { _mm_storeu_si128(a.as_mut_ptr().cast(), v) }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn store_u64x4(a: &mut [u64; LANES], v: __m256i) {
        unsafe { _mm256_storeu_si256(a.as_mut_ptr().cast(), v) }
    }

    // SAFETY (all four): the reference covers exactly the 32 bytes accessed,
    // and the unaligned forms need no alignment; the callers have AVX.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn load_f32x8(a: &[f32; 8]) -> __m256 {
        unsafe { _mm256_loadu_ps(a.as_ptr()) }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn store_f32x8(a: &mut [f32; 8], v: __m256) {
        unsafe { _mm256_storeu_ps(a.as_mut_ptr(), v) }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn load_u32x8(a: &[u32; 8]) -> __m256i {
        unsafe { _mm256_loadu_si256(a.as_ptr().cast()) }
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn store_u32x8(a: &mut [u32; 8], v: __m256i) {
        unsafe { _mm256_storeu_si256(a.as_mut_ptr().cast(), v) }
    }
}

/// Unaligned whole-array loads and stores for the baseline SSE2 code.
// SAFETY (all four): the reference covers exactly the 16 bytes accessed, and
// the unaligned forms need no alignment.
#[cfg(target_arch = "x86_64")]
mod sse {
    use std::arch::x86_64::*;

    #[inline(always)]
    pub(super) fn load_f32x4(a: &[f32; 4]) -> __m128 {
        unsafe { _mm_loadu_ps(a.as_ptr()) }
    }

    #[inline(always)]
    pub(super) fn store_f32x4(a: &mut [f32; 4], v: __m128) {
        unsafe { _mm_storeu_ps(a.as_mut_ptr(), v) }
    }

    #[inline(always)]
    pub(super) fn load_u32x4(a: &[u32; 4]) -> __m128i {
        unsafe { _mm_loadu_si128(a.as_ptr().cast()) }
    }

    #[inline(always)]
    pub(super) fn store_u32x4(a: &mut [u32; 4], v: __m128i) {
        unsafe { _mm_storeu_si128(a.as_mut_ptr().cast(), v) }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Rows of planes with awkward values: behind the camera, NaN, large
    /// texture coordinates, exact integers.
    fn planes() -> Vec<RowPlanes> {
        let mut out = Vec::new();
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for k in 0..400 {
            let scale = [1e-4, 1e-2, 1.0, 1e3][k % 4];
            out.push(RowPlanes {
                w_u: next() * 1e-3,
                w_v: next() * 0.1,
                w_c: next() + 0.2,
                uz_u: next() * scale,
                uz_row: next() * scale * 100.0,
                vz_u: next() * scale,
                vz_row: if k % 7 == 0 { f64::NAN } else { next() * 3.0 },
                w_dv: next() * 1e-3,
                uz_dv: next() * scale,
                vz_dv: if k % 11 == 0 {
                    f64::INFINITY
                } else {
                    next() * scale
                },
            });
        }
        out
    }

    #[test]
    fn span_tests_agree() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u32 << 24) as f32 * 2.0 - 1.0
        };
        for k in 0..3000 {
            let t = SpanTest {
                edge_a: [next(), next() * 1e-3, -next()],
                threshold: [0.0, f32::from_bits(1), 0.0],
                inv_depth_a: next() * 1e-3,
                inv_near: 50.0,
                id: k,
            };
            let r = [next() * 300.0, next() + 0.5, next() * 100.0];
            let rw = next() + 0.5;
            let c0 = (k * 37) % 500;
            let len = 1 + (k * 13) % 40;
            let n = len as usize + 7;
            let slots: Vec<f32> = (0..n).map(|_| next() + 0.5).collect();
            let run = |f: &dyn Fn(&mut [f32], &mut [u32])| {
                let (mut w, mut ids) = (slots.clone(), vec![u32::MAX; n]);
                f(&mut w, &mut ids);
                (w.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), ids)
            };
            let tile = Tile {
                edge_b: [next(), next(), next()],
                edge_c: [next() * 100.0, next() * 100.0, next() * 100.0],
                inv_depth_bc: [next() * 1e-2, next() + 0.5],
                rows: (k % 300, 1 + k % 5),
                cols: (c0, 1 + k % 48),
                stride: 56,
            };
            let n_tile = 4 * 56 + 48 + 7;
            let tile_run = |f: &dyn Fn(&mut [f32], &mut [u32])| {
                let mut w: Vec<f32> = (0..n_tile).map(|i| (i % 7) as f32 * 0.1).collect();
                let mut ids = vec![u32::MAX; n_tile];
                f(&mut w, &mut ids);
                (w.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), ids)
            };
            let base = tile_run(&|w, ids| Scalar.tile(&t, &tile, w, ids));
            if let Some(avx2) = Avx2::detect() {
                assert_eq!(base, tile_run(&|w, ids| avx2.tile(&t, &tile, w, ids)));
            }
            let scalar = run(&|w, ids| span_scalar(&t, &r, rw, (c0, len), w, ids));
            let sse2 = run(&|w, ids| Scalar.span(&t, &r, rw, (c0, len), w, ids));
            assert_eq!(scalar, sse2);
            if let Some(avx2) = Avx2::detect() {
                let v = run(&|w, ids| avx2.span(&t, &r, rw, (c0, len), w, ids));
                assert_eq!(scalar, v);
            }
        }
    }

    #[test]
    fn avx2_matches_scalar() {
        let Some(avx2) = Avx2::detect() else {
            return;
        };
        let along = [0.5, 0.625, 0.75, 0.875];
        let dims = [
            LevelDims {
                width_sub: 512.0 * 256.0,
                height_sub: 256.0 * 256.0,
                width: 512,
                height: 256,
            },
            LevelDims {
                width_sub: 3.0 * 256.0,
                height_sub: 256.0,
                width: 3,
                height: 1,
            },
        ];
        let texels = |n: usize| -> Vec<u32> {
            (0..n as u32)
                .map(|i| (i * 7 % 256) | (i * 13 % 256) << 8 | (i * 29 % 256) << 16)
                .collect()
        };
        let (big, small) = (texels(512 * 256), texels(3));
        let levels = [(dims[0], &big[..]), (dims[1], &small[..])];
        // Level-of-detail ramps across the blend bands, the ends and NaN.
        let ramps: Vec<(f32, f32)> = (0..40)
            .map(|k| (k as f32 * 0.137 - 1.0, k as f32 * 0.071 + 0.3))
            .chain([(f32::NAN, 1.0), (9.5, 12.0), (0.55, 0.65)])
            .collect();
        for (k, p) in planes().iter().enumerate() {
            let (left, right) = ramps[k % ramps.len()];
            let mix = Mix {
                first: (k % 3) as u32,
                max_lod: [2.0, 5.0, 9.0][k % 3],
                count: [3, 6, 10][k % 3],
            };
            for col in [0u32, 4, 96, 508] {
                for (start, end) in [(0, 4), (1, 3), (3, 4), (0, 1)] {
                    let b = Block {
                        col,
                        start: col + start,
                        end: col + end,
                    };
                    let lod = LodRamp {
                        left,
                        right,
                        along: &along,
                    };
                    let run = |lanes: &dyn Fn(BlockOut), levels: &[LevelRef]| {
                        let mut f = [[7.0f32; LANES]; 4];
                        let mut colour = [3u64; LANES];
                        let mut w = [5u32; LANES];
                        let [z, fu, fv, lod] = &mut f;
                        lanes(BlockOut {
                            z,
                            fu,
                            fv,
                            lod,
                            levels,
                            colour: &mut colour,
                            mix: (levels.len() == 2).then_some((mix, &mut w)),
                        });
                        // Any NaN is as good as another (such pixels are not drawn).
                        let canon = |x: f32| if x.is_nan() { u32::MAX } else { x.to_bits() };
                        (f.map(|x| x.map(canon)), colour, w)
                    };
                    for levels in [&levels[..], &levels[..1], &levels[1..], &[]] {
                        let s = run(&|out| Scalar.coords(p, b, lod, out), levels);
                        let v = run(&|out| avx2.coords(p, b, lod, out), levels);
                        assert_eq!(s, v);
                    }
                    let canon = |x: f32| if x.is_nan() { u32::MAX } else { x.to_bits() };
                    let (mut zs, mut zv) = ([3.0f32; LANES], [3.0f32; LANES]);
                    Scalar.depth(p, b, &mut zs);
                    avx2.depth(p, b, &mut zv);
                    assert_eq!(zs.map(canon), zv.map(canon));
                }
            }
        }
    }

    #[test]
    fn anchor_lods_agree() {
        let Some(avx2) = Avx2::detect() else {
            return;
        };
        for (k, p) in planes().iter().enumerate() {
            let texels0 = [(512.0, 256.0), (1.0, 1.0), (4096.0, 64.0)][k % 3];
            for u in [0.5, 8.5, 400.5, 1000.5] {
                let (mut s, mut v) = ([0.0; ANCHOR_LANES], [0.0; ANCHOR_LANES]);
                Scalar.anchor_lods(p, texels0, u, &mut s);
                avx2.anchor_lods(p, texels0, u, &mut v);
                // Any NaN is as good as another (it means "no anchor").
                let canon = |x: f32| if x.is_nan() { u32::MAX } else { x.to_bits() };
                assert_eq!(s.map(canon), v.map(canon), "{k} {u}");
            }
        }
    }

    /// The mix weights cover every case: pure levels, blends, other levels.
    #[test]
    fn mix_weight_cases() {
        let m = Mix {
            first: 1,
            max_lod: 4.0,
            count: 5,
        };
        let w = |lod: f32| m.weight(lod);
        assert_eq!(w(1.2), 0);
        assert_eq!(w(2.0), WEIGHT_ONE);
        assert_eq!(w(2.2), WEIGHT_ONE);
        assert!((1..WEIGHT_ONE).contains(&w(1.5)));
        assert_eq!(w(0.2), MIX_OTHER);
        assert_eq!(w(2.5), MIX_OTHER);
    }
}

//! CPU rasteriser: RGB, exact metric z-depth and validity.
//!
//! # Method
//! Homogeneous rasterisation, in two passes per frame:
//! 1. **Visibility.** Every vertex is moved into the camera frame (f64). For a
//!    triangle with camera-frame vertices `P0, P1, P2` and a pixel ray
//!    `r = (x, y, 1)`, the edge functions `E_i(r) = (P_j x P_k) . r` (with
//!    `(i, j, k)` cyclic) divided by `D = P0 . (P1 x P2)` are the perspective
//!    barycentrics divided by depth, `lambda_i / z`. They are linear in the
//!    pixel coordinates, need no perspective divide, and stay valid for
//!    triangles that cross the camera plane. A pixel centre is covered when all
//!    three (oriented by `sign(D)`) are non-negative; their sum is `1/z`,
//!    which the z-buffer keeps (larger is nearer) along with a triangle id.
//! 2. **Resolve.** Each row is walked in runs of pixels won by the same
//!    triangle. Per pixel, the triangle's f64 plane forms give the exact
//!    metric depth `z = 1 / (sum lambda_i / z)` and the perspective-correct
//!    texture coordinates; the mip level comes from their analytic screen
//!    derivatives, evaluated on the triangle's plane at fixed anchor columns
//!    (every 8) and interpolated linearly in between. A run's pixels are
//!    shaded four at a time (AVX2, or baseline code with identical results):
//!    depth, texture coordinates, level of detail, bilinear footprints and
//!    texel fetches (gathers); the level choice is made once per run when
//!    its level-of-detail range allows. Runs of a few pixels are shaded pixel
//!    by pixel. The visibility pass tests triangles up to 48 columns wide as
//!    whole bounding-box tiles and wider ones by exact per-row spans, eight
//!    pixels at a time.
//!
//! # Guarantees
//! - **Near plane**: points closer than [`NEAR_PLANE_M`] are not drawn (per
//!   pixel, which is exactly clipping at `z = near`); triangles crossing the
//!   near plane are clipped (Sutherland-Hodgman) to find their screen bounds.
//! - **Both faces** are drawn; there is no back-face culling. Meshes (bounding
//!   spheres) and triangles outside the view frustum are skipped.
//! - **Fill rule**: the edge function of an edge shared by two triangles is
//!   evaluated bit-identically (negated) for both, and a pixel centre exactly
//!   on an edge belongs to the triangle whose oriented edge has
//!   `a > 0 || (a == 0 && b > 0)` (a "top-left" rule), so shared edges have
//!   neither cracks nor double coverage.
//! - **Depth** is exact metric z-depth in f32 (computed in f64 from the
//!   triangle's plane, not from an interpolated or quantised buffer value);
//!   `valid` is false where no triangle covers the pixel centre.
//! - **Colour** is the unlit base colour: wrap addressing, mipmapping with a
//!   level of detail from analytic derivatives (continuous in the camera
//!   pose), bilinear within a level (8-bit fixed-point weights) and a
//!   continuous blend between levels in a band around their midpoint
//!   ("brilinear"), so a small camera motion changes the image smoothly.
//!   Texture coordinate `(0, 0)` is the top-left of the image.
//! - **Determinism**: the image does not depend on the thread count (rows are
//!   split into bands; every pixel's computation is the same in any band).

mod lanes;
mod sampler;

use mpcvs_scenes::Scene;
use nalgebra::{Isometry3, Matrix3, Vector3};
use rayon::prelude::*;

use crate::{DepthImage, EnvError, Intrinsics, RgbImage};
#[cfg(target_arch = "x86_64")]
use lanes::Avx2;
use lanes::{
    ANCHOR_LANES, Block, BlockOut, LANES as SHADE_LANES, Lanes, LodRamp, MIX_OTHER, Mix, RowPlanes,
    Scalar, SpanTest, Tile,
};
use sampler::{Plan, Sampler, to_rgb8, wrap_unit};

/// Distance of the near clipping plane, metres.
pub const NEAR_PLANE_M: f64 = 0.02;

/// Triangle id meaning "no triangle" in the visibility buffer.
const NO_TRIANGLE: u32 = u32::MAX;

/// Extra pixels around a triangle's projected bounds and per-row spans, so that
/// rounding never excludes a pixel the exact edge test accepts.
const BOUNDS_MARGIN_PX: f64 = 0.5;

/// Relative f32 rounding allowance of an edge-function evaluation, used to
/// widen per-row spans (the exact test still decides).
const EDGE_ROUNDING_REL: f32 = 1e-5;

/// Below this `|D| / (|P0| |P1| |P2|)` a triangle is edge-on (or degenerate)
/// and covers no pixel centre.
const DEGENERATE_TRIPLE_PRODUCT_REL: f64 = 1e-12;

/// Spacing, in columns, of the anchors where the level of detail is
/// evaluated exactly (it is interpolated in between).
const LOD_ANCHOR_PX: usize = 8;

/// Runs at most this long are shaded pixel by pixel.
const SHORT_RUN_PX: usize = 3;

/// Triangles at most this many columns wide skip the per-row span search.
const NARROW_TRIANGLE_PX: u32 = 48;
const _: () = assert!(NARROW_TRIANGLE_PX as usize <= 8 * lanes::TILE_BLOCKS);

/// Padding of the visibility buffers past a band's last pixel, so that a
/// span's last block (up to eight pixels) stays in bounds.
const RASTER_PAD: usize = 7;

/// Rows per band when the frame is split over several threads.
const BAND_ROWS_MIN: usize = 16;

/// Colour of pixels that see nothing.
const BACKGROUND_RGB: [u8; 3] = [0, 0, 0];

/// Depth of a pixel in the resolve pass's row buffer that shows nothing (no
/// triangle, or its plane behind the camera there); real depths are `>= 0`.
const NO_PIXEL: f32 = -1.0;

// Blocks start at multiples of their width, so each lies between two LOD
// anchors (see `LANE_ALONG`).
const _: () = assert!(LOD_ANCHOR_PX == 2 * SHADE_LANES);

/// Per-thread buffers, reused across frames (fresh megabyte buffers cost page
/// faults).
struct Scratch {
    /// Visibility buffers: `1/z` and triangle id per pixel of a band.
    inv_depth: Vec<f32>,
    ids: Vec<u32>,
    /// The resolve pass's buffers for one row.
    row: RowScratch,
}

/// One row of the resolve pass, by column (padded to whole blocks): depth
/// (or [`NO_PIXEL`]), wrapped texture coordinates and level of detail.
struct RowScratch {
    z: Vec<f32>,
    fu: Vec<f32>,
    fv: Vec<f32>,
    lod: Vec<f32>,
    /// Level of detail at the anchors of the current run, by anchor.
    anchor_lod: Vec<f32>,
    /// Per pixel, the colour from the mip levels the current run reads, and
    /// the blend weight of the second (see [`Mix`]).
    colour: Vec<u64>,
    mix: Vec<u32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = const {
        std::cell::RefCell::new(Scratch {
            inv_depth: Vec::new(),
            ids: Vec::new(),
            row: RowScratch {
                z: Vec::new(),
                fu: Vec::new(),
                fv: Vec::new(),
                lod: Vec::new(),
                anchor_lod: Vec::new(),
                colour: Vec::new(),
                mix: Vec::new(),
            },
        })
    };
}

/// One rendered view.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthImage,
}

/// A mesh's slice of the flattened arrays and its bounding sphere.
struct MeshRange {
    first_vertex: usize,
    vertex_count: usize,
    first_triangle: usize,
    triangle_count: usize,
    material: u32,
    center_m: Vector3<f64>,
    radius_m: f64,
}

/// A scene prepared for rendering (textures baked, triangles flattened).
pub struct Renderer {
    /// World-frame vertex positions, all meshes concatenated.
    positions_m: Vec<[f32; 3]>,
    uvs: Vec<[f32; 2]>,
    /// Triangles with indices into the concatenated vertex arrays.
    triangles: Vec<[u32; 3]>,
    meshes: Vec<MeshRange>,
    /// One sampler per material; empty for a geometry-only renderer.
    samplers: Vec<Sampler>,
}

/// Per-triangle data of the visibility pass (f32, pixel units).
struct RasterTri {
    /// Oriented edge functions `a u + b v + c`, positive inside.
    edge: [[f32; 3]; 3],
    /// Per edge: 0 for an inclusive ("top-left") edge, the smallest positive
    /// f32 for an exclusive one; a pixel is inside when `E >= threshold`.
    threshold: [f32; 3],
    /// `1/z` as `a u + b v + c`.
    inv_depth: [f32; 3],
    /// Per edge `1/a` (0 when `a` is 0): spans need no division per row.
    inv_edge_a: [f32; 3],
    row_first: u32,
    row_last: u32,
    col_first: u32,
    col_last: u32,
}

/// Per-triangle data of the resolve pass (f64, pixel units).
struct ShadeTri {
    /// `1/z`, `tu/z` and `tv/z` as `a u + b v + c`.
    inv_depth: [f64; 3],
    u_over_z: [f64; 3],
    v_over_z: [f64; 3],
    material: u32,
}

/// The frustum of one camera as half-spaces `n . p <= offset` in the camera frame.
struct Frustum {
    /// Unit outward normals of the left, right, top and bottom planes (all
    /// through the camera centre).
    side_normals: [Vector3<f64>; 4],
}

impl Frustum {
    fn new(k: &Intrinsics) -> Self {
        // Normalised image-plane bounds of the pixel grid.
        let x_min = -k.cx / k.fx;
        let x_max = (f64::from(k.width) - k.cx) / k.fx;
        let y_min = -k.cy / k.fy;
        let y_max = (f64::from(k.height) - k.cy) / k.fy;
        let unit = |v: Vector3<f64>| v / v.norm();
        Frustum {
            side_normals: [
                unit(Vector3::new(-1.0, 0.0, x_min)),
                unit(Vector3::new(1.0, 0.0, -x_max)),
                unit(Vector3::new(0.0, -1.0, y_min)),
                unit(Vector3::new(0.0, 1.0, -y_max)),
            ],
        }
    }

    /// Whether a sphere lies entirely outside the frustum.
    fn culls_sphere(&self, center: &Vector3<f64>, radius_m: f64) -> bool {
        center.z < NEAR_PLANE_M - radius_m
            || self.side_normals.iter().any(|n| n.dot(center) > radius_m)
    }

    /// Whether a triangle lies entirely outside one frustum plane.
    fn culls_triangle(&self, p: &[Vector3<f64>; 3]) -> bool {
        p.iter().all(|q| q.z < NEAR_PLANE_M)
            || self
                .side_normals
                .iter()
                .any(|n| p.iter().all(|q| n.dot(q) > 0.0))
    }
}

impl Renderer {
    /// Prepare a scene: validates it and bakes its textures.
    pub fn new(scene: &Scene) -> Result<Self, EnvError> {
        let mut r = Renderer::new_geometry_only(scene)?;
        r.samplers = scene.bake_textures()?.iter().map(Sampler::new).collect();
        Ok(r)
    }

    /// Prepare a scene for depth-only rendering (no textures are baked;
    /// [`Renderer::render`] then returns a black image).
    pub fn new_geometry_only(scene: &Scene) -> Result<Self, EnvError> {
        scene.validate()?;
        let mut positions_m = Vec::new();
        let mut uvs = Vec::new();
        let mut triangles = Vec::new();
        let mut meshes = Vec::new();
        for mesh in &scene.meshes {
            if mesh.triangles.is_empty() {
                continue;
            }
            let first_vertex = positions_m.len();
            let first_triangle = triangles.len();
            let offset = u32::try_from(first_vertex)
                .map_err(|_| EnvError::Size("more than 2^32 vertices".into()))?;
            positions_m.extend_from_slice(&mesh.positions_m);
            uvs.extend_from_slice(&mesh.uvs);
            triangles.extend(mesh.triangles.iter().map(|t| t.map(|i| i + offset)));
            let (center_m, radius_m) = bounding_sphere(&mesh.positions_m);
            meshes.push(MeshRange {
                first_vertex,
                vertex_count: mesh.positions_m.len(),
                first_triangle,
                triangle_count: mesh.triangles.len(),
                material: u32::try_from(mesh.material)
                    .map_err(|_| EnvError::Size("material index".into()))?,
                center_m,
                radius_m,
            });
        }
        if u32::try_from(triangles.len()).map_or(true, |n| n == NO_TRIANGLE) {
            return Err(EnvError::Size("too many triangles".into()));
        }
        Ok(Renderer {
            positions_m,
            uvs,
            triangles,
            meshes,
            samplers: Vec::new(),
        })
    }

    /// Number of triangles the renderer draws.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Render RGB and depth from `world_from_camera`. The depth is exactly 0
    /// wherever `valid` is false (callers may hand the buffer on as is).
    pub fn render(&self, world_from_camera: &Isometry3<f64>, k: &Intrinsics) -> Frame {
        let (rgb, depth) = self.render_impl(world_from_camera, k, true, true);
        Frame { rgb, depth }
    }

    /// Render depth only.
    pub fn render_depth(&self, world_from_camera: &Isometry3<f64>, k: &Intrinsics) -> DepthImage {
        self.render_impl(world_from_camera, k, false, true).1
    }

    /// `simd`: whether the passes may use AVX2 (false tests the baseline
    /// code, which gives the same images).
    fn render_impl(
        &self,
        world_from_camera: &Isometry3<f64>,
        k: &Intrinsics,
        with_colour: bool,
        simd: bool,
    ) -> (RgbImage, DepthImage) {
        let width = k.width as usize;
        let height = k.height as usize;
        let n = width * height;
        let mut rgb = RgbImage::new(k.width, k.height);
        let mut depth = DepthImage {
            width: k.width,
            height: k.height,
            depth_m: vec![0.0; n],
            valid: vec![false; n],
        };
        let pose_ok = world_from_camera
            .translation
            .vector
            .iter()
            .all(|v| v.is_finite())
            && world_from_camera
                .rotation
                .coords
                .iter()
                .all(|v| v.is_finite());
        if n == 0 || k.validate().is_err() || !pose_ok {
            return (rgb, depth);
        }
        let colour = with_colour && !self.samplers.is_empty();
        // `RgbImage::new` is already black: fill only for another background.
        if colour && BACKGROUND_RGB != [0; 3] {
            for px in rgb.rgb.chunks_exact_mut(3) {
                px.copy_from_slice(&BACKGROUND_RGB);
            }
        }
        let (raster, shade) = self.setup(&world_from_camera.inverse(), k);

        let threads = rayon::current_num_threads().max(1);
        // One band on one thread: no per-band triangle loop overhead.
        let band_rows = if threads == 1 {
            height
        } else {
            height.div_ceil(4 * threads).max(BAND_ROWS_MIN)
        };
        let band_px = band_rows * width;
        rgb.rgb
            .par_chunks_mut(3 * band_px)
            .zip(depth.depth_m.par_chunks_mut(band_px))
            .zip(depth.valid.par_chunks_mut(band_px))
            .enumerate()
            .for_each(|(band, ((rgb_band, depth_band), valid_band))| {
                let row_first = band * band_rows;
                let rows = depth_band.len() / width;
                SCRATCH.with_borrow_mut(|scratch| {
                    // Padded for the last block of the last row.
                    let padded = rows * width + RASTER_PAD;
                    scratch.inv_depth.clear();
                    scratch.inv_depth.resize(padded, 0.0);
                    scratch.ids.clear();
                    scratch.ids.resize(padded, NO_TRIANGLE);
                    // Every entry is written before it is read.
                    let row = &mut scratch.row;
                    let row_len = width.next_multiple_of(SHADE_LANES);
                    for buf in [&mut row.z, &mut row.fu, &mut row.fv, &mut row.lod] {
                        buf.resize(row_len, 0.0);
                    }
                    row.anchor_lod.resize(width / LOD_ANCHOR_PX + 2, 0.0);
                    row.colour.resize(row_len, 0);
                    row.mix.resize(row_len, 0);
                    let job = BandJob {
                        renderer: self,
                        raster: &raster,
                        shade: &shade,
                        row_first,
                        rows,
                        width,
                        simd,
                    };
                    job.run(scratch, depth_band, valid_band, colour.then_some(rgb_band));
                });
            });
        (rgb, depth)
    }

    /// Transform, cull and set up every triangle for this view.
    fn setup(
        &self,
        camera_from_world: &Isometry3<f64>,
        k: &Intrinsics,
    ) -> (Vec<RasterTri>, Vec<ShadeTri>) {
        let frustum = Frustum::new(k);
        let rotation: Matrix3<f64> = camera_from_world.rotation.to_rotation_matrix().into_inner();
        let translation = camera_from_world.translation.vector;
        let mut camera_m = vec![Vector3::zeros(); self.positions_m.len()];
        let mut raster = Vec::new();
        let mut shade = Vec::new();
        for mesh in &self.meshes {
            let center = rotation * mesh.center_m + translation;
            if frustum.culls_sphere(&center, mesh.radius_m) {
                continue;
            }
            let range = mesh.first_vertex..mesh.first_vertex + mesh.vertex_count;
            for (out, p) in camera_m[range.clone()]
                .iter_mut()
                .zip(&self.positions_m[range])
            {
                let world = Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                *out = rotation * world + translation;
            }
            let tris = mesh.first_triangle..mesh.first_triangle + mesh.triangle_count;
            for tri in &self.triangles[tris] {
                let idx = tri.map(|i| i as usize);
                let p = idx.map(|i| camera_m[i]);
                if frustum.culls_triangle(&p) {
                    continue;
                }
                let uv = idx.map(|i| self.uvs[i]);
                if let Some((r, s)) = setup_triangle(&p, &uv, mesh.material, k) {
                    raster.push(r);
                    shade.push(s);
                }
            }
        }
        (raster, shade)
    }

    /// Depth, validity and colour of one band from its visibility buffer.
    /// Each row is walked in runs of pixels won by the same triangle, so the
    /// triangle's constants and sampler are fetched once per run; a run's
    /// depth and texture coordinates go into `row` (see [`Run::shade`]) and
    /// the row's depth and validity are written from there at the end.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn resolve_band<L: Lanes>(
        &self,
        lanes: L,
        shade: &[ShadeTri],
        row_first: usize,
        width: usize,
        ids: &[u32],
        scratch: &mut RowScratch,
        depth_m: &mut [f32],
        valid: &mut [bool],
        mut rgb: Option<&mut [u8]>,
    ) {
        let rows = ids
            .chunks_exact(width)
            .zip(depth_m.chunks_exact_mut(width))
            .zip(valid.chunks_exact_mut(width));
        for (row, ((ids_row, depth_row), valid_row)) in rows.enumerate() {
            let v = (row_first + row) as f64 + 0.5;
            let mut rgb_row = rgb
                .as_deref_mut()
                .and_then(|c| c.get_mut(3 * row * width..3 * (row + 1) * width));
            scratch.z.fill(NO_PIXEL);
            let mut c0 = 0;
            while let Some(rest) = ids_row.get(c0..) {
                let Some(&id) = rest.first() else {
                    break;
                };
                let c1 = c0 + rest.iter().position(|&x| x != id).unwrap_or(rest.len());
                if let Some(t) = shade.get(id as usize) {
                    let run = Run {
                        tri: t,
                        v,
                        cols: c0..c1,
                    };
                    let sampler = self.samplers.get(t.material as usize);
                    match (rgb_row.as_deref_mut(), sampler) {
                        (Some(rgb_row), Some(sampler)) => {
                            run.shade(lanes, sampler, scratch, rgb_row)
                        }
                        _ => run.depth(lanes, &mut scratch.z),
                    }
                }
                c0 = c1;
            }
            for ((d, ok), &z) in depth_row.iter_mut().zip(valid_row).zip(&scratch.z) {
                let seen = z >= 0.0;
                *d = if seen { z } else { 0.0 };
                *ok = seen;
            }
        }
    }
}

/// Both passes over one band of rows.
struct BandJob<'a> {
    renderer: &'a Renderer,
    raster: &'a [RasterTri],
    shade: &'a [ShadeTri],
    row_first: usize,
    rows: usize,
    width: usize,
    /// Whether AVX2 may be used (read on x86-64 only).
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    simd: bool,
}

impl BandJob<'_> {
    /// Runs the passes compiled for AVX2 where the CPU has it: the same
    /// source and IEEE operations (Rust never fuses them), so the same
    /// pixels, in fewer instructions (three-operand forms, wider blends,
    /// and the resolve pass's block arithmetic in f64x4).
    fn run(
        &self,
        scratch: &mut Scratch,
        depth_m: &mut [f32],
        valid: &mut [bool],
        rgb: Option<&mut [u8]>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.simd && std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            unsafe { self.run_avx2(scratch, depth_m, valid, rgb) };
            return;
        }
        self.run_any(Scalar, scratch, depth_m, valid, rgb);
    }

    /// # Safety
    /// The CPU must support AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn run_avx2(
        &self,
        scratch: &mut Scratch,
        depth_m: &mut [f32],
        valid: &mut [bool],
        rgb: Option<&mut [u8]>,
    ) {
        // SAFETY: this function's contract.
        let lanes = unsafe { Avx2::new_unchecked() };
        self.run_any(lanes, scratch, depth_m, valid, rgb);
    }

    #[inline(always)]
    fn run_any<L: Lanes>(
        &self,
        lanes: L,
        scratch: &mut Scratch,
        depth_m: &mut [f32],
        valid: &mut [bool],
        rgb: Option<&mut [u8]>,
    ) {
        let Scratch {
            inv_depth,
            ids,
            row,
        } = scratch;
        rasterise_band(
            lanes,
            self.raster,
            self.row_first,
            self.rows,
            self.width,
            inv_depth,
            ids,
        );
        self.renderer.resolve_band(
            lanes,
            self.shade,
            self.row_first,
            self.width,
            ids.get(..self.rows * self.width).unwrap_or_default(),
            row,
            depth_m,
            valid,
            rgb,
        );
    }
}

/// Column centre of LOD anchor `anchor` (exact: a small integer plus 1/2).
#[inline(always)]
fn anchor_u(anchor: usize) -> f64 {
    f64::from((anchor * LOD_ANCHOR_PX) as u32) + 0.5
}

/// Blocks `blocks` of a row buffer.
#[inline(always)]
fn block_chunks<'a, T>(
    v: &'a mut [T],
    blocks: &std::ops::Range<usize>,
) -> &'a mut [[T; SHADE_LANES]] {
    let chunks = v.as_chunks_mut::<SHADE_LANES>().0;
    chunks.get_mut(blocks.clone()).unwrap_or_default()
}

/// Consecutive pixels of one row won by the same triangle.
struct Run<'a> {
    tri: &'a ShadeTri,
    /// Row centre, pixels.
    v: f64,
    /// Columns of the run's pixels.
    cols: std::ops::Range<usize>,
}

/// Positions of a block's lanes between its LOD anchors, for blocks starting
/// on an anchor and halfway between two (exact: multiples of 1/8).
const LANE_ALONG: [[f32; SHADE_LANES]; 2] = [[0.0, 0.125, 0.25, 0.375], [0.5, 0.625, 0.75, 0.875]];

impl Run<'_> {
    #[inline(always)]
    fn planes(&self) -> RowPlanes {
        let t = self.tri;
        let (w, uz, vz) = (&t.inv_depth, &t.u_over_z, &t.v_over_z);
        let v = self.v;
        RowPlanes {
            w_u: w[0],
            w_v: w[1] * v,
            w_c: w[2],
            uz_u: uz[0],
            uz_row: uz[1] * v + uz[2],
            vz_u: vz[0],
            vz_row: vz[1] * v + vz[2],
            w_dv: w[1],
            uz_dv: uz[1],
            vz_dv: vz[1],
        }
    }

    /// The blocks covering the run: their indices and which lanes are in it.
    #[inline(always)]
    fn blocks(&self) -> impl Iterator<Item = (usize, Block)> + use<> {
        let cols = self.cols.clone();
        let first = cols.start / SHADE_LANES;
        let last = cols.end.div_ceil(SHADE_LANES);
        (first..last).map(move |b| {
            let c = b * SHADE_LANES;
            let block = Block {
                col: c as u32,
                start: cols.start as u32,
                end: cols.end as u32,
            };
            (b, block)
        })
    }

    /// Exact metric depth of the run's pixels, `z = 1 / (1/z plane)` in f64,
    /// into the row's depths ([`NO_PIXEL`] where the plane is behind the
    /// camera). Four pixels at a time: lanes outside the run keep their value.
    #[inline(always)]
    fn depth<L: Lanes>(&self, lanes: L, z: &mut [f32]) {
        let p = self.planes();
        let blocks = z.as_chunks_mut::<SHADE_LANES>().0;
        for (b, block) in self.blocks() {
            if let Some(z) = blocks.get_mut(b) {
                lanes.depth(&p, block, z);
            }
        }
    }

    /// Depth and colour of the run's pixels: perspective-correct texture
    /// coordinates from the `tu/z`, `tv/z` planes, and a level of detail from
    /// their analytic screen derivatives.
    ///
    /// The level of detail varies slowly, so it is evaluated exactly only at
    /// fixed anchor columns (every [`LOD_ANCHOR_PX`], on the triangle's plane)
    /// and interpolated linearly in between: per pixel it is two flops instead
    /// of some fifty, and it stays a continuous function of the camera pose,
    /// independent of where runs start (no popping). Where an anchor falls
    /// behind the camera on the plane, the pixel's own value is used.
    ///
    /// Two stages: a block stage ([`Lanes::coords`]) computes depth,
    /// wrapped texture coordinates, level of detail and the filtered colour
    /// four pixels at a time into the row buffers; then the drawn pixels'
    /// colours are copied out. The levels to read are planned per run from
    /// the anchors, which bound its level of detail: one level, two
    /// consecutive ones (blend weights per pixel; a pixel needing another
    /// level falls back to [`Sampler::sample`]), or any (every pixel
    /// through [`Sampler::sample`]).
    #[inline(always)]
    fn shade<'s, L: Lanes>(
        &self,
        lanes: L,
        sampler: &'s Sampler,
        row: &mut RowScratch,
        rgb: &mut [u8],
    ) {
        let p = self.planes();
        let texels0 = sampler.texels0();
        let cols = self.cols.clone();
        let anchors = cols.start / LOD_ANCHOR_PX..(cols.end - 1) / LOD_ANCHOR_PX + 2;
        if cols.len() <= SHORT_RUN_PX && anchors.len() <= ANCHOR_LANES {
            // Short runs: the blocks' set-up would cost more than it saves.
            let mut lods = [0.0; ANCHOR_LANES];
            lanes.anchor_lods(&p, texels0, anchor_u(anchors.start), &mut lods);
            let lod = |a: usize| lods.get(a - anchors.start).copied().unwrap_or(f32::NAN);
            self.shade_pixels(&p, sampler, &mut row.z, rgb, lod);
            return;
        }
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for first in anchors.clone().step_by(ANCHOR_LANES) {
            let mut lods = [0.0; ANCHOR_LANES];
            lanes.anchor_lods(&p, texels0, anchor_u(first), &mut lods);
            let slots = row
                .anchor_lod
                .get_mut(first..anchors.end)
                .unwrap_or_default();
            for (slot, &lod) in slots.iter_mut().zip(&lods) {
                if lod.is_nan() {
                    self.shade_scalar(sampler, &mut row.z, rgb);
                    return;
                }
                *slot = lod;
                lo = lo.min(lod);
                hi = hi.max(lod);
            }
        }
        let plan = sampler.plan(lo, hi);
        let level = |l: &'s sampler::Level| (l.dims(), l.texels());
        let (pair, one);
        let levels: &[lanes::LevelRef] = match plan {
            Plan::One(l) => {
                one = [level(l)];
                &one
            }
            Plan::Two(_, first, second) => {
                pair = [level(first), level(second)];
                &pair
            }
            Plan::Any => &[],
        };
        let (max_lod, count) = sampler.lod_range();
        let mix = match plan {
            Plan::Two(first, ..) => Some(Mix {
                first: first as u32,
                max_lod,
                count: count as u32,
            }),
            _ => None,
        };
        {
            let blocks = cols.start / SHADE_LANES..cols.end.div_ceil(SHADE_LANES);
            let (z, fu, fv, lod) = (
                block_chunks(&mut row.z, &blocks),
                block_chunks(&mut row.fu, &blocks),
                block_chunks(&mut row.fv, &blocks),
                block_chunks(&mut row.lod, &blocks),
            );
            let colour = block_chunks(&mut row.colour, &blocks);
            let weights = block_chunks(&mut row.mix, &blocks);
            let outs = z
                .iter_mut()
                .zip(fu)
                .zip(fv)
                .zip(lod)
                .zip(colour)
                .zip(weights);
            for (b, (((((z, fu), fv), lod), colour), w)) in blocks.clone().zip(outs) {
                let a = b * SHADE_LANES / LOD_ANCHOR_PX;
                let ramp = LodRamp {
                    left: row.anchor_lod.get(a).copied().unwrap_or(0.0),
                    right: row.anchor_lod.get(a + 1).copied().unwrap_or(0.0),
                    along: &LANE_ALONG[b % 2],
                };
                let block = Block {
                    col: (b * SHADE_LANES) as u32,
                    start: cols.start as u32,
                    end: cols.end as u32,
                };
                // Lanes outside the run write neighbours' coordinates: the
                // left ones are used up, the right ones not yet written.
                let out = BlockOut {
                    z,
                    fu,
                    fv,
                    lod,
                    levels,
                    colour,
                    mix: mix.map(|m| (m, w)),
                };
                lanes.coords(&p, block, ramp, out);
            }
        }
        let rgb = rgb
            .as_chunks_mut::<3>()
            .0
            .get_mut(cols.clone())
            .unwrap_or_default();
        let z = row.z.get(cols.clone()).unwrap_or_default();
        let pixels = rgb.iter_mut().zip(z).zip(cols.clone());
        let sample = |c: usize| {
            let at = |buf: &[f32]| buf.get(c).copied().unwrap_or(0.0);
            sampler.sample(at(&row.fu), at(&row.fv), at(&row.lod))
        };
        let colour = row.colour.get(cols.clone()).unwrap_or_default();
        match plan {
            Plan::One(_) => {
                for ((o, &z), &c) in rgb.iter_mut().zip(z).zip(colour) {
                    if z >= 0.0 {
                        *o = to_rgb8(c);
                    }
                }
            }
            Plan::Two(..) => {
                let weights = row.mix.get(cols.clone()).unwrap_or_default();
                for (((o, &z), c), (&colour, &w)) in pixels.zip(colour.iter().zip(weights)) {
                    if z >= 0.0 {
                        *o = to_rgb8(if w == MIX_OTHER { sample(c) } else { colour });
                    }
                }
            }
            Plan::Any => {
                for ((o, &z), c) in pixels {
                    if z >= 0.0 {
                        *o = to_rgb8(sample(c));
                    }
                }
            }
        }
    }

    /// [`Run::shade`] pixel by pixel, for runs where an anchor's level of
    /// detail is undefined (behind the camera): such pixels use their own.
    #[inline(never)]
    fn shade_scalar(&self, sampler: &Sampler, z: &mut [f32], rgb: &mut [u8]) {
        let p = self.planes();
        let texels0 = sampler.texels0();
        self.shade_pixels(&p, sampler, z, rgb, |a| p.lod_at(texels0, anchor_u(a)));
    }

    /// [`Run::shade`] pixel by pixel, with the level of detail at anchor
    /// `a` from `anchor_lod(a)`.
    #[inline(always)]
    fn shade_pixels(
        &self,
        p: &RowPlanes,
        sampler: &Sampler,
        z: &mut [f32],
        rgb: &mut [u8],
        anchor_lod: impl Fn(usize) -> f32,
    ) {
        let texels0 = sampler.texels0();
        let cols = self.cols.clone();
        let rgb = rgb
            .as_chunks_mut::<3>()
            .0
            .get_mut(cols.clone())
            .unwrap_or_default();
        let z = z.get_mut(cols.clone()).unwrap_or_default();
        let pixels = z.iter_mut().zip(rgb);
        let mut anchor = None;
        let (mut lod_left, mut lod_right) = (f32::NAN, f32::NAN);
        for (c, (d, o)) in cols.zip(pixels) {
            let u = f64::from(c as u32) + 0.5;
            let a = c / LOD_ANCHOR_PX;
            if anchor != Some(a) {
                // The right anchor of the previous interval is this one's left.
                lod_left = if anchor.is_some_and(|prev| prev + 1 == a) {
                    lod_right
                } else {
                    anchor_lod(a)
                };
                lod_right = anchor_lod(a + 1);
                anchor = Some(a);
            }
            let inv_z = p.inv_depth(u);
            if inv_z.is_nan() || inv_z <= 0.0 {
                continue;
            }
            let depth = 1.0 / inv_z;
            *d = depth as f32;
            let tu = (p.uz_u * u + p.uz_row) * depth;
            let tv = (p.vz_u * u + p.vz_row) * depth;
            let along = LANE_ALONG[(c / SHADE_LANES) % 2][c % SHADE_LANES];
            let mut lod = lod_left + (lod_right - lod_left) * along;
            if lod.is_nan() {
                lod = p.lod_from(texels0, depth, tu, tv);
            }
            *o = to_rgb8(sampler.sample(wrap_unit(tu), wrap_unit(tv), lod));
        }
    }
}

/// A bounding sphere of a point set (box centre and the farthest point).
fn bounding_sphere(points: &[[f32; 3]]) -> (Vector3<f64>, f64) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(f64::from(p[a]));
            hi[a] = hi[a].max(f64::from(p[a]));
        }
    }
    let center = (lo + hi) * 0.5;
    let radius = points
        .iter()
        .map(|p| (Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])) - center).norm())
        .fold(0.0, f64::max);
    // Pad for the f32 -> f64 round trip of the positions.
    (center, radius * (1.0 + 1e-6) + 1e-6)
}

/// A linear form over the ray `(x, y, 1)` as one over pixel coordinates `(u, v)`.
/// Written so that negating `e` negates the result bit for bit.
fn pixel_form(e: &Vector3<f64>, k: &Intrinsics) -> [f64; 3] {
    let a = e.x / k.fx;
    let b = e.y / k.fy;
    [a, b, e.z - a * k.cx - b * k.cy]
}

/// Set up one camera-frame triangle, or `None` when it covers no pixel.
fn setup_triangle(
    p: &[Vector3<f64>; 3],
    uv: &[[f32; 2]; 3],
    material: u32,
    k: &Intrinsics,
) -> Option<(RasterTri, ShadeTri)> {
    let edges = [p[1].cross(&p[2]), p[2].cross(&p[0]), p[0].cross(&p[1])];
    let det = p[0].dot(&edges[0]);
    let scale = p[0].norm() * p[1].norm() * p[2].norm();
    if !det.is_finite() || det.abs() <= DEGENERATE_TRIPLE_PRODUCT_REL * scale {
        return None;
    }
    // Orient so that the inside is positive; `lambda_i / z = e_i / |D|`.
    let sign = det.signum();
    let inv_abs_det = 1.0 / det.abs();
    let oriented = edges.map(|e| pixel_form(&(e * sign), k));

    let (rows, cols) = screen_bounds(p, k)?;

    let mut inv_depth = [0.0; 3];
    let mut u_over_z = [0.0; 3];
    let mut v_over_z = [0.0; 3];
    for (i, e) in oriented.iter().enumerate() {
        let tu = f64::from(uv[i][0]);
        let tv = f64::from(uv[i][1]);
        for c in 0..3 {
            let l = e[c] * inv_abs_det;
            inv_depth[c] += l;
            u_over_z[c] += l * tu;
            v_over_z[c] += l * tv;
        }
    }
    let edge32 = oriented.map(|e| e.map(|c| c as f32));
    if edge32.iter().flatten().any(|c| !c.is_finite()) || inv_depth.iter().any(|c| !c.is_finite()) {
        return None;
    }
    let threshold = edge32.map(|e| {
        let inclusive = e[0] > 0.0 || (e[0] == 0.0 && e[1] > 0.0);
        if inclusive { 0.0 } else { f32::from_bits(1) }
    });
    Some((
        RasterTri {
            edge: edge32,
            threshold,
            inv_depth: inv_depth.map(|c| c as f32),
            inv_edge_a: edge32.map(|e| if e[0] == 0.0 { 0.0 } else { 1.0 / e[0] }),
            row_first: rows.0,
            row_last: rows.1,
            col_first: cols.0,
            col_last: cols.1,
        },
        ShadeTri {
            inv_depth,
            u_over_z,
            v_over_z,
            material,
        },
    ))
}

/// Inclusive pixel row and column ranges that may hold covered pixel centres:
/// the triangle clipped to `z >= near`, projected, padded, clamped to the image.
fn screen_bounds(p: &[Vector3<f64>; 3], k: &Intrinsics) -> Option<((u32, u32), (u32, u32))> {
    let mut poly = [Vector3::zeros(); 4];
    let mut count = 0;
    for i in 0..3 {
        let a = p[i];
        let b = p[(i + 1) % 3];
        let a_in = a.z >= NEAR_PLANE_M;
        let b_in = b.z >= NEAR_PLANE_M;
        if a_in {
            poly[count] = a;
            count += 1;
        }
        if a_in != b_in {
            let t = (NEAR_PLANE_M - a.z) / (b.z - a.z);
            let mut q = a + (b - a) * t;
            q.z = NEAR_PLANE_M;
            poly[count] = q;
            count += 1;
        }
    }
    if count < 3 {
        return None;
    }
    let (mut u_lo, mut u_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut v_lo, mut v_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for q in &poly[..count] {
        let u = k.fx * q.x / q.z + k.cx;
        let v = k.fy * q.y / q.z + k.cy;
        u_lo = u_lo.min(u);
        u_hi = u_hi.max(u);
        v_lo = v_lo.min(v);
        v_hi = v_hi.max(v);
    }
    let cols = pixel_range(u_lo, u_hi, k.width)?;
    let rows = pixel_range(v_lo, v_hi, k.height)?;
    Some((rows, cols))
}

/// Inclusive range of pixel indices whose centres `i + 0.5` may fall in
/// `[lo, hi]` (padded), or `None` when it misses `0..size`.
fn pixel_range(lo: f64, hi: f64, size: u32) -> Option<(u32, u32)> {
    let first = (lo - 0.5 - BOUNDS_MARGIN_PX).ceil().max(0.0);
    let last = (hi - 0.5 + BOUNDS_MARGIN_PX)
        .floor()
        .min(f64::from(size) - 1.0);
    if first.is_nan() || last.is_nan() || first > last {
        return None;
    }
    Some((first as u32, last as u32))
}

/// The visibility pass over rows `row_first..row_first + rows`: for each pixel
/// centre keep the nearest covering triangle (`1/z` and id). Triangles are
/// visited in a fixed order and ties keep the earlier one.
#[inline(always)]
fn rasterise_band<L: Lanes>(
    lanes: L,
    tris: &[RasterTri],
    row_first: usize,
    rows: usize,
    width: usize,
    inv_depth: &mut [f32],
    ids: &mut [u32],
) {
    let band_last = (row_first + rows) as u32;
    let inv_near = (1.0 / NEAR_PLANE_M) as f32;
    for (id, t) in tris.iter().enumerate() {
        let r0 = t.row_first.max(row_first as u32);
        let r1 = (t.row_last + 1).min(band_last);
        let test = SpanTest {
            edge_a: t.edge.map(|e| e[0]),
            threshold: t.threshold,
            inv_depth_a: t.inv_depth[0],
            inv_near,
            id: id as u32,
        };
        if r0 >= r1 {
            continue;
        }
        // A narrow triangle's rows are tested whole, as one tile: cheaper
        // than intersecting its edges with every row.
        if t.col_last - t.col_first < NARROW_TRIANGLE_PX {
            let tile = Tile {
                edge_b: t.edge.map(|e| e[1]),
                edge_c: t.edge.map(|e| e[2]),
                inv_depth_bc: [t.inv_depth[1], t.inv_depth[2]],
                rows: (r0, r1 - r0),
                cols: (t.col_first, t.col_last - t.col_first + 1),
                stride: width,
            };
            // The buffers are padded so that the last block of a row stays
            // in bounds; lanes past the span are masked and keep their values.
            let start = (r0 as usize - row_first) * width + t.col_first as usize;
            let end =
                start + (tile.rows.1 as usize - 1) * width + tile.cols.1 as usize + RASTER_PAD;
            let (Some(wd), Some(idd)) = (inv_depth.get_mut(start..end), ids.get_mut(start..end))
            else {
                continue;
            };
            lanes.tile(&test, &tile, wd, idd);
            continue;
        }
        for row in r0..r1 {
            let v = row as f32 + 0.5;
            let r = [
                t.edge[0][1] * v + t.edge[0][2],
                t.edge[1][1] * v + t.edge[1][2],
                t.edge[2][1] * v + t.edge[2][2],
            ];
            let Some((c0, c1)) = row_span(t, &r) else {
                continue;
            };
            let rw = t.inv_depth[1] * v + t.inv_depth[2];
            let len = c1 - c0 + 1;
            // The buffers are padded so that the last block of a row stays
            // in bounds; lanes past the span are masked and keep their values.
            let start = (row as usize - row_first) * width + c0 as usize;
            let span = start..start + len as usize + RASTER_PAD;
            let (Some(wd), Some(idd)) = (inv_depth.get_mut(span.clone()), ids.get_mut(span)) else {
                continue;
            };
            lanes.span(&test, &r, rw, (c0, len), wd, idd);
        }
    }
}

/// `floor` without a libm call (the baseline x86-64 target has no rounding
/// instruction). Exact for `|x| < 2^31`; saturates beyond, which callers clamp.
#[inline(always)]
pub(crate) fn floor_f32(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x { t - 1.0 } else { t }
}

/// `ceil` counterpart of [`floor_f32`].
#[inline(always)]
fn ceil_f32(x: f32) -> f32 {
    -floor_f32(-x)
}

/// The exact coverage test of pixel column centre `u` in a row whose edge
/// function row parts are `r` (the visibility pass inlines it in [`SpanTest`]).
#[cfg(test)]
fn covers(t: &RasterTri, u: f32, r: &[f32; 3]) -> bool {
    (t.edge[0][0] * u + r[0] >= t.threshold[0])
        & (t.edge[1][0] * u + r[1] >= t.threshold[1])
        & (t.edge[2][0] * u + r[2] >= t.threshold[2])
}

/// The columns of one row that may be inside the triangle, given the row
/// parts `r` of its three edge functions; `None` when the row misses it.
#[inline]
fn row_span(t: &RasterTri, r: &[f32; 3]) -> Option<(u32, u32)> {
    let mut lo = t.col_first as f32;
    let mut hi = t.col_last as f32;
    for ((e, &rk), &inv_a) in t.edge.iter().zip(r).zip(&t.inv_edge_a) {
        let a = e[0];
        if a == 0.0 {
            if rk < 0.0 {
                return None;
            }
            continue;
        }
        // a u + r >= 0 at u = -r / a, pixel index = u - 0.5, padded for
        // rounding (of the reciprocal too: the pad dwarfs it).
        let crossing = rk * inv_a;
        let boundary = -crossing - 0.5;
        let pad = 1.0 + EDGE_ROUNDING_REL * (crossing.abs() + boundary.abs());
        if a > 0.0 {
            lo = lo.max(ceil_f32(boundary - pad));
        } else {
            hi = hi.min(floor_f32(boundary + pad));
        }
    }
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return None;
    }
    Some((lo as u32, hi as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Count, per pixel, how many triangles cover its centre (ignoring depth).
    fn coverage(tris: &[RasterTri], k: &Intrinsics) -> Vec<u32> {
        let w = k.width as usize;
        let mut count = vec![0u32; k.pixel_count()];
        for t in tris {
            for row in t.row_first..=t.row_last {
                let v = row as f32 + 0.5;
                let r = [0, 1, 2].map(|e| t.edge[e][1] * v + t.edge[e][2]);
                let span = row_span(t, &r);
                for col in 0..k.width {
                    let inside = covers(t, col as f32 + 0.5, &r);
                    if inside {
                        // The span must contain every covered pixel.
                        let (c0, c1) = span.unwrap_or((1, 0));
                        assert!(c0 <= col && col <= c1, "span misses a covered pixel");
                        count[row as usize * w + col as usize] += 1;
                    }
                }
            }
        }
        count
    }

    /// The AVX2 passes and the baseline code give the same images.
    #[test]
    fn simd_and_baseline_render_alike() {
        let k = Intrinsics::from_hfov(160, 120, 70.0).unwrap();
        let e = crate::episodes::builtin_episode("test-library-a", 0, &k).unwrap();
        let r = Renderer::new(&e.scene).unwrap();
        let poses = [
            e.episode.poses.world_from_goal,
            e.episode.poses.world_from_initial,
        ];
        // Also a width that is no multiple of the block widths.
        let odd = Intrinsics::from_hfov(101, 37, 70.0).unwrap();
        for (k, pose) in [k, odd]
            .iter()
            .flat_map(|k| poses.iter().map(move |p| (k, p)))
        {
            let simd = r.render_impl(pose, k, true, true);
            let baseline = r.render_impl(pose, k, true, false);
            assert!(simd.1.valid.iter().any(|&v| v));
            // Not assert_eq: the images would flood the log.
            assert!(simd == baseline, "the AVX2 and baseline images differ");
        }
    }

    #[test]
    fn shared_edges_have_no_cracks_and_no_double_coverage() {
        let k = Intrinsics::from_hfov(64, 48, 90.0).unwrap();
        // A fronto-parallel fan and grid whose edges pass exactly through pixel
        // centres (vertical edges at half-integer u, fan spokes through centres),
        // so the fill rule's ties are exercised. Vertices avoid pixel centres:
        // there, f32 rounding of several edges at once decides (a known gap).
        let z = 1.0;
        let at = |u: f64, v: f64| Vector3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        let mut tris = Vec::new();
        let uv = [[0.0f32; 2]; 3];
        let (u0, v0, u1, v1) = (-3.0, -2.0, 67.0, 50.0);
        let centre = at(31.5, 23.25);
        let ring: Vec<Vector3<f64>> = (0..=10)
            .map(|s| at(u0 + (u1 - u0) * s as f64 / 10.0, v0))
            .chain((1..=10).map(|s| at(u1, v0 + (v1 - v0) * s as f64 / 10.0)))
            .chain((1..=10).map(|s| at(u1 - (u1 - u0) * s as f64 / 10.0, v1)))
            .chain((1..=10).map(|s| at(u0, v1 - (v1 - v0) * s as f64 / 10.0)))
            .collect();
        for pair in ring.windows(2) {
            // Alternate the winding: both faces are drawn.
            let p = if tris.len() % 2 == 0 {
                [centre, pair[0], pair[1]]
            } else {
                [pair[1], pair[0], centre]
            };
            if let Some((r, _)) = setup_triangle(&p, &uv, 0, &k) {
                tris.push(r);
            }
        }
        assert!(coverage(&tris, &k).iter().all(|&c| c == 1));

        let mut grid = Vec::new();
        for j in 0..6 {
            for i in 0..8 {
                let (ua, va) = (i as f64 * 8.5 - 1.0, j as f64 * 8.5 - 1.25);
                let (ub, vb) = (ua + 8.5, va + 8.5);
                for p in [
                    [at(ua, va), at(ub, va), at(ub, vb)],
                    [at(ua, va), at(ub, vb), at(ua, vb)],
                ] {
                    if let Some((r, _)) = setup_triangle(&p, &uv, 0, &k) {
                        grid.push(r);
                    }
                }
            }
        }
        assert!(coverage(&grid, &k).iter().all(|&c| c == 1));
    }
}

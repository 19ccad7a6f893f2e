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
//!    (every 8) and interpolated linearly in between.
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

mod sampler;

use mpcvs_scenes::Scene;
use nalgebra::{Isometry3, Matrix3, Vector3};
use rayon::prelude::*;

use crate::{DepthImage, EnvError, Intrinsics, RgbImage};
use sampler::{Sampler, log2_approx, to_rgb8, wrap_unit};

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

/// Triangles at most this many columns wide skip the per-row span search.
const NARROW_TRIANGLE_PX: u32 = 16;

/// Rows per band when the frame is split over several threads.
const BAND_ROWS_MIN: usize = 16;

/// Colour of pixels that see nothing.
const BACKGROUND_RGB: [u8; 3] = [0, 0, 0];

thread_local! {
    /// Per-thread visibility buffers (`1/z` and triangle id), reused across frames.
    static SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<u32>)> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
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

    /// Render RGB and depth from `world_from_camera`.
    pub fn render(&self, world_from_camera: &Isometry3<f64>, k: &Intrinsics) -> Frame {
        let (rgb, depth) = self.render_impl(world_from_camera, k, true);
        Frame { rgb, depth }
    }

    /// Render depth only.
    pub fn render_depth(&self, world_from_camera: &Isometry3<f64>, k: &Intrinsics) -> DepthImage {
        self.render_impl(world_from_camera, k, false).1
    }

    fn render_impl(
        &self,
        world_from_camera: &Isometry3<f64>,
        k: &Intrinsics,
        with_colour: bool,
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
                SCRATCH.with_borrow_mut(|(inv_depth, ids)| {
                    // Reused per thread: fresh megabyte buffers cost page faults.
                    inv_depth.clear();
                    inv_depth.resize(rows * width, 0.0);
                    ids.clear();
                    ids.resize(rows * width, NO_TRIANGLE);
                    rasterise_band(&raster, row_first, rows, width, inv_depth, ids);
                    self.resolve_band(
                        &shade,
                        row_first,
                        width,
                        ids,
                        depth_band,
                        valid_band,
                        colour.then_some(rgb_band),
                    );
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
    /// triangle's constants and sampler are fetched once per run.
    #[allow(clippy::too_many_arguments)]
    fn resolve_band(
        &self,
        shade: &[ShadeTri],
        row_first: usize,
        width: usize,
        ids: &[u32],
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
            let mut c0 = 0;
            while let Some(rest) = ids_row.get(c0..) {
                let Some(&id) = rest.first() else {
                    break;
                };
                let c1 = c0 + rest.iter().position(|&x| x != id).unwrap_or(rest.len());
                let runs = (depth_row.get_mut(c0..c1), valid_row.get_mut(c0..c1));
                if let (Some(t), (Some(depth_run), Some(valid_run))) =
                    (shade.get(id as usize), runs)
                {
                    let run = Run {
                        tri: t,
                        v,
                        col_first: c0,
                    };
                    let sampler = self.samplers.get(t.material as usize);
                    let rgb_run = rgb_row
                        .as_deref_mut()
                        .and_then(|c| c.get_mut(3 * c0..3 * c1));
                    match (rgb_run, sampler) {
                        (Some(rgb_run), Some(sampler)) => {
                            run.shade(sampler, depth_run, valid_run, rgb_run);
                        }
                        _ => run.depth(depth_run, valid_run),
                    }
                }
                c0 = c1;
            }
        }
    }
}

/// Consecutive pixels of one row won by the same triangle.
struct Run<'a> {
    tri: &'a ShadeTri,
    /// Row centre, pixels.
    v: f64,
    /// Column of the first pixel.
    col_first: usize,
}

impl Run<'_> {
    /// Exact metric depth of the run's pixels: `z = 1 / (1/z plane)` in f64.
    /// The plane's row part is hoisted but the sum keeps its
    /// `(a u + b v) + c` order, so depth is the same with or without colour.
    #[inline]
    fn depth(&self, depth_m: &mut [f32], valid: &mut [bool]) {
        let w = &self.tri.inv_depth;
        let bv = w[1] * self.v;
        let mut u = self.col_first as f64 - 0.5;
        for (d, ok) in depth_m.iter_mut().zip(valid) {
            u += 1.0;
            let inv_z = w[0] * u + bv + w[2];
            // NaN fails the test too.
            if inv_z > 0.0 {
                *d = (1.0 / inv_z) as f32;
                *ok = true;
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
    #[inline]
    fn shade(&self, sampler: &Sampler, depth_m: &mut [f32], valid: &mut [bool], rgb: &mut [u8]) {
        let t = self.tri;
        let (w, uz, vz) = (&t.inv_depth, &t.u_over_z, &t.v_over_z);
        let v = self.v;
        let (w_bv, uz_row, vz_row) = (w[1] * v, uz[1] * v + uz[2], vz[1] * v + vz[2]);
        let (width0, height0) = (sampler.width0_texels, sampler.height0_texels);
        // Level of detail at column centre u from the texture coordinates
        // there: d(U/W)/du = (U_u - tu W_u) / W, in level-0 texels.
        let lod_from = |z: f64, tu: f64, tv: f64| {
            let sx = width0 * z;
            let sy = height0 * z;
            let dtu_du = (uz[0] - tu * w[0]) * sx;
            let dtv_du = (vz[0] - tv * w[0]) * sy;
            let dtu_dv = (uz[1] - tu * w[1]) * sx;
            let dtv_dv = (vz[1] - tv * w[1]) * sy;
            let footprint_sq =
                (dtu_du * dtu_du + dtv_du * dtv_du).max(dtu_dv * dtu_dv + dtv_dv * dtv_dv) as f32;
            0.5 * log2_approx(footprint_sq)
        };
        // NaN where the plane is behind the camera at u.
        let lod_at = |u: f64| {
            let inv_z = w[0] * u + w_bv + w[2];
            if inv_z > 0.0 {
                let z = 1.0 / inv_z;
                lod_from(z, (uz[0] * u + uz_row) * z, (vz[0] * u + vz_row) * z)
            } else {
                f32::NAN
            }
        };
        let anchor_u = |anchor: usize| (anchor * LOD_ANCHOR_PX) as f64 + 0.5;
        let pixels = depth_m.iter_mut().zip(valid).zip(rgb.chunks_exact_mut(3));
        // Stepped rather than converted from the column (exact: small integers).
        let mut u = self.col_first as f64 - 0.5;
        let mut anchor = usize::MAX;
        let (mut lod_left, mut lod_right) = (f32::NAN, f32::NAN);
        for (c, ((d, ok), o)) in (self.col_first..).zip(pixels) {
            u += 1.0;
            let a = c / LOD_ANCHOR_PX;
            if a != anchor {
                // The right anchor of the previous interval is this one's left.
                lod_left = if a == anchor.wrapping_add(1) {
                    lod_right
                } else {
                    lod_at(anchor_u(a))
                };
                lod_right = lod_at(anchor_u(a + 1));
                anchor = a;
            }
            let inv_z = w[0] * u + w_bv + w[2];
            if inv_z.is_nan() || inv_z <= 0.0 {
                continue;
            }
            let z = 1.0 / inv_z;
            *d = z as f32;
            *ok = true;
            let tu = (uz[0] * u + uz_row) * z;
            let tv = (vz[0] * u + vz_row) * z;
            let along = (c - a * LOD_ANCHOR_PX) as f32 * (1.0 / LOD_ANCHOR_PX as f32);
            let mut lod = lod_left + (lod_right - lod_left) * along;
            if lod.is_nan() {
                lod = lod_from(z, tu, tv);
            }
            let c = sampler.sample(wrap_unit(tu), wrap_unit(tv), lod);
            o.copy_from_slice(&to_rgb8(c));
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
fn rasterise_band(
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
        let id = id as u32;
        for row in r0..r1 {
            let v = row as f32 + 0.5;
            let r = [
                t.edge[0][1] * v + t.edge[0][2],
                t.edge[1][1] * v + t.edge[1][2],
                t.edge[2][1] * v + t.edge[2][2],
            ];
            // A narrow triangle's rows are tested whole: cheaper than
            // intersecting its edges with every row.
            let span = if t.col_last - t.col_first < NARROW_TRIANGLE_PX {
                Some((t.col_first, t.col_last))
            } else {
                row_span(t, &r)
            };
            let Some((c0, c1)) = span else {
                continue;
            };
            let rw = t.inv_depth[1] * v + t.inv_depth[2];
            let base = (row as usize - row_first) * width;
            let span = base + c0 as usize..base + c1 as usize + 1;
            let (Some(wd), Some(idd)) = (inv_depth.get_mut(span.clone()), ids.get_mut(span)) else {
                continue;
            };
            let wa = t.inv_depth[0];
            // i32 columns convert to f32 in SIMD lanes (usize would not).
            for (col, (w_slot, id_slot)) in (c0 as i32..).zip(wd.iter_mut().zip(idd.iter_mut())) {
                let u = col as f32 + 0.5;
                let inside = covers(t, u, &r);
                let w = wa * u + rw;
                let pass = inside & (w > *w_slot) & (w < inv_near);
                *w_slot = if pass { w } else { *w_slot };
                *id_slot = if pass { id } else { *id_slot };
            }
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
/// function row parts are `r`.
#[inline(always)]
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

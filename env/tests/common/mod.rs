//! Test scenes for the renderer: tessellated textured quads, open boxes and a
//! furnished room, with smooth multi-scale noise textures. Shared by the
//! render tests and the render bench (which includes this file by path).
#![allow(dead_code)]

use mpcvs_scenes::{Material, Mesh, Scene, TextureSource};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Side of the generated noise textures, texels.
pub const NOISE_SIZE_PX: u32 = 256;
/// Texture repeats per metre on room surfaces.
pub const TEXTURE_REPEATS_PER_M: f32 = 0.5;

/// Integer hash to [0, 1).
fn hash01(x: u32, y: u32, seed: u32) -> f32 {
    let mut h = x
        .wrapping_mul(0x8da6_b343)
        .wrapping_add(y.wrapping_mul(0xd816_3841))
        .wrapping_add(seed.wrapping_mul(0xcb1a_b31f));
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    (h & 0x00ff_ffff) as f32 / 16_777_216.0
}

/// Tileable smooth value noise of period `cells` lattice cells over `size` texels.
fn value_noise(size: u32, cells: u32, seed: u32, x: u32, y: u32) -> f32 {
    let s = cells as f32 / size as f32;
    let fx = x as f32 * s;
    let fy = y as f32 * s;
    let (x0, y0) = (fx.floor() as u32, fy.floor() as u32);
    let (tx, ty) = (fx - fx.floor(), fy - fy.floor());
    let smooth = |t: f32| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (smooth(tx), smooth(ty));
    let l = |i: u32, j: u32| hash01(i % cells, j % cells, seed);
    let a = l(x0, y0) + (l(x0 + 1, y0) - l(x0, y0)) * sx;
    let b = l(x0, y0 + 1) + (l(x0 + 1, y0 + 1) - l(x0, y0 + 1)) * sx;
    a + (b - a) * sy
}

/// A smooth, tileable multi-scale colour noise image.
pub fn noise_texture(seed: u32) -> TextureSource {
    let n = NOISE_SIZE_PX;
    let mut rgb = Vec::with_capacity((n * n * 3) as usize);
    for y in 0..n {
        for x in 0..n {
            for c in 0..3 {
                let mut v = 0.0;
                let mut amp = 0.5;
                let mut norm = 0.0;
                for (o, cells) in [4u32, 8, 16, 32].iter().enumerate() {
                    v += amp * value_noise(n, *cells, seed * 7 + c * 31 + o as u32, x, y);
                    norm += amp;
                    amp *= 0.6;
                }
                rgb.push((30.0 + 200.0 * v / norm) as u8);
            }
        }
    }
    TextureSource::Image {
        width: n,
        height: n,
        rgb,
    }
}

/// A quad `origin + s * edge_u + t * edge_v`, `s, t` in [0, 1], split into
/// `cells_u x cells_v` cells of two triangles, uv in texture repeats.
pub fn grid_quad(
    origin: [f32; 3],
    edge_u: [f32; 3],
    edge_v: [f32; 3],
    cells_u: u32,
    cells_v: u32,
    repeats_per_m: f32,
    material: usize,
) -> Mesh {
    let len = |e: [f32; 3]| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    let (lu, lv) = (len(edge_u), len(edge_v));
    let mut positions_m = Vec::new();
    let mut uvs = Vec::new();
    for j in 0..=cells_v {
        for i in 0..=cells_u {
            let s = i as f32 / cells_u as f32;
            let t = j as f32 / cells_v as f32;
            positions_m.push([
                origin[0] + s * edge_u[0] + t * edge_v[0],
                origin[1] + s * edge_u[1] + t * edge_v[1],
                origin[2] + s * edge_u[2] + t * edge_v[2],
            ]);
            uvs.push([s * lu * repeats_per_m, t * lv * repeats_per_m]);
        }
    }
    let mut triangles = Vec::new();
    let row = cells_u + 1;
    for j in 0..cells_v {
        for i in 0..cells_u {
            let a = j * row + i;
            triangles.push([a, a + 1, a + row + 1]);
            triangles.push([a, a + row + 1, a + row]);
        }
    }
    Mesh {
        positions_m,
        uvs,
        triangles,
        material,
    }
}

/// The five visible faces (no bottom) of an axis-aligned box, tessellated.
pub fn open_box(min: [f32; 3], max: [f32; 3], cells: u32, material: usize) -> Vec<Mesh> {
    let [x0, y0, z0] = min;
    let [x1, y1, z1] = max;
    let (dx, dy, dz) = (x1 - x0, y1 - y0, z1 - z0);
    let r = TEXTURE_REPEATS_PER_M;
    vec![
        grid_quad(
            [x0, y0, z1],
            [dx, 0.0, 0.0],
            [0.0, dy, 0.0],
            cells,
            cells,
            r,
            material,
        ),
        grid_quad(
            [x0, y0, z0],
            [dx, 0.0, 0.0],
            [0.0, 0.0, dz],
            cells,
            cells,
            r,
            material,
        ),
        grid_quad(
            [x0, y1, z0],
            [dx, 0.0, 0.0],
            [0.0, 0.0, dz],
            cells,
            cells,
            r,
            material,
        ),
        grid_quad(
            [x0, y0, z0],
            [0.0, dy, 0.0],
            [0.0, 0.0, dz],
            cells,
            cells,
            r,
            material,
        ),
        grid_quad(
            [x1, y0, z0],
            [0.0, dy, 0.0],
            [0.0, 0.0, dz],
            cells,
            cells,
            r,
            material,
        ),
    ]
}

/// A closed axis-aligned box (six faces, two triangles each).
pub fn closed_box(min: [f32; 3], max: [f32; 3], material: usize) -> Vec<Mesh> {
    let mut m = open_box(min, max, 1, material);
    let [x0, y0, z0] = min;
    let [x1, y1, _] = max;
    m.push(grid_quad(
        [x0, y0, z0],
        [x1 - x0, 0.0, 0.0],
        [0.0, y1 - y0, 0.0],
        1,
        1,
        1.0,
        material,
    ));
    m
}

/// Room extent, metres: `[0, ROOM_M[0]] x [0, ROOM_M[1]] x [0, ROOM_M[2]]`.
pub const ROOM_M: [f32; 3] = [6.0, 5.0, 3.0];

/// A furnished room: tessellated walls, floor and ceiling, and `boxes` open
/// boxes on the floor (placed by a fixed pseudo-random sequence), each face
/// split into `box_cells^2` cells. Four noise materials.
pub fn room(boxes: u32, wall_cell_m: f32, box_cells: u32) -> Scene {
    let [sx, sy, sz] = ROOM_M;
    let cu = |l: f32| (l / wall_cell_m).ceil() as u32;
    let r = TEXTURE_REPEATS_PER_M;
    let mut meshes = vec![
        grid_quad(
            [0.0, 0.0, 0.0],
            [sx, 0.0, 0.0],
            [0.0, sy, 0.0],
            cu(sx),
            cu(sy),
            r,
            0,
        ),
        grid_quad(
            [0.0, 0.0, sz],
            [sx, 0.0, 0.0],
            [0.0, sy, 0.0],
            cu(sx),
            cu(sy),
            r,
            1,
        ),
        grid_quad(
            [0.0, 0.0, 0.0],
            [sx, 0.0, 0.0],
            [0.0, 0.0, sz],
            cu(sx),
            cu(sz),
            r,
            2,
        ),
        grid_quad(
            [0.0, sy, 0.0],
            [sx, 0.0, 0.0],
            [0.0, 0.0, sz],
            cu(sx),
            cu(sz),
            r,
            3,
        ),
        grid_quad(
            [0.0, 0.0, 0.0],
            [0.0, sy, 0.0],
            [0.0, 0.0, sz],
            cu(sy),
            cu(sz),
            r,
            2,
        ),
        grid_quad(
            [sx, 0.0, 0.0],
            [0.0, sy, 0.0],
            [0.0, 0.0, sz],
            cu(sy),
            cu(sz),
            r,
            3,
        ),
    ];
    let mut k = 0u32;
    let mut next = || {
        k += 1;
        hash01(k, 17, 99)
    };
    for b in 0..boxes {
        let w = 0.2 + 0.5 * next();
        let d = 0.2 + 0.5 * next();
        let h = 0.2 + 1.0 * next();
        // Keep the middle of the room free for the camera.
        let mut x = 0.2 + (sx - 0.4 - w) * next();
        let y = 0.2 + (sy - 0.4 - d) * next();
        if (x + w * 0.5 - sx * 0.5).abs() < 1.2 && (y + d * 0.5 - sy * 0.5).abs() < 1.2 {
            x = if x < sx * 0.5 { 0.3 } else { sx - 0.3 - w };
        }
        meshes.extend(open_box(
            [x, y, 0.0],
            [x + w, y + d, h],
            box_cells,
            (b % 4) as usize,
        ));
    }
    Scene {
        name: "render-test-room".into(),
        meshes,
        materials: (0..4)
            .map(|s| Material {
                name: format!("noise-{s}"),
                texture: noise_texture(s + 1),
            })
            .collect(),
        solids: vec![],
        interior: None,
    }
}

/// The bench room: 40 boxes, 0.25 m wall cells, 3x3 cells per box face.
pub fn bench_room() -> Scene {
    room(40, 0.25, 3)
}

/// `world_from_camera` for a camera at `eye` looking at `target`, world z up.
pub fn look_at(eye: [f64; 3], target: [f64; 3]) -> Isometry3<f64> {
    let eye = Point3::from(eye);
    let forward = (Point3::from(target) - eye).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// A camera in the bench room looking into a furnished corner.
pub fn room_pose() -> Isometry3<f64> {
    look_at([3.0, 2.5, 1.4], [0.5, 0.6, 0.6])
}

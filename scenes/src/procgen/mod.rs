//! Procedural indoor rooms, deterministic per seed.

pub mod textures;

use crate::{Aabb, Material, Mesh, Scene, TextureSource};

/// Generate a room from a seed. (Placeholder shell; replaced by the full generator.)
pub fn generate_room(name: &str, seed: u64) -> Scene {
    let _ = seed;
    let (sx, sy, sz) = (4.0f32, 3.0f32, 2.5f32);
    let quad = |a: [f32; 3], b: [f32; 3], c: [f32; 3], d: [f32; 3]| Mesh {
        positions_m: vec![a, b, c, d],
        uvs: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        material: 0,
    };
    let meshes = vec![
        quad(
            [0.0, 0.0, 0.0],
            [sx, 0.0, 0.0],
            [sx, sy, 0.0],
            [0.0, sy, 0.0],
        ),
        quad([0.0, 0.0, sz], [0.0, sy, sz], [sx, sy, sz], [sx, 0.0, sz]),
    ];
    Scene {
        name: name.to_string(),
        meshes,
        materials: vec![Material {
            name: "grey".into(),
            texture: TextureSource::Solid {
                rgb: [128, 128, 128],
            },
        }],
        solids: vec![],
        interior: Some(Aabb {
            min_m: [0.0, 0.0, 0.0],
            max_m: [sx, sy, sz],
        }),
    }
}

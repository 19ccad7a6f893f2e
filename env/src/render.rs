//! CPU rasteriser: RGB, z-depth and validity. (Placeholder API; the real
//! rasteriser replaces the bodies.)

use mpcvs_scenes::Scene;
use nalgebra::Isometry3;

use crate::{DepthImage, EnvError, Intrinsics, RgbImage};

/// One rendered view.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub rgb: RgbImage,
    pub depth: DepthImage,
}

/// A scene prepared for rendering (textures baked, triangles flattened).
pub struct Renderer {
    _private: (),
}

impl Renderer {
    /// Prepare a scene: validates it and bakes its textures.
    pub fn new(scene: &Scene) -> Result<Self, EnvError> {
        scene.validate()?;
        Ok(Renderer { _private: () })
    }

    /// Prepare a scene for depth-only rendering (no textures are baked).
    pub fn new_geometry_only(scene: &Scene) -> Result<Self, EnvError> {
        scene.validate()?;
        Ok(Renderer { _private: () })
    }

    /// Render RGB and depth from `world_from_camera`.
    pub fn render(&self, world_from_camera: &Isometry3<f64>, k: &Intrinsics) -> Frame {
        Frame {
            rgb: RgbImage::new(k.width, k.height),
            depth: self.render_depth(world_from_camera, k),
        }
    }

    /// Render depth only.
    pub fn render_depth(&self, _world_from_camera: &Isometry3<f64>, k: &Intrinsics) -> DepthImage {
        let n = k.pixel_count();
        DepthImage {
            width: k.width,
            height: k.height,
            depth_m: vec![0.0; n],
            valid: vec![false; n],
        }
    }
}

//! Exact optical flow from depth and relative pose. (Placeholder API.)

use nalgebra::Isometry3;

use crate::{DepthImage, EnvError, Intrinsics};

/// A dense flow field with a validity mask.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowField {
    pub width: u32,
    pub height: u32,
    /// Per pixel `(du, dv)` in pixels.
    pub flow_px: Vec<[f32; 2]>,
    /// False where the flow is unknown (no geometry, out of view, occluded).
    pub valid: Vec<bool>,
}

/// Exact forward flow `F(a, b)` from view a's depth and the two poses, with an
/// occlusion test against view b's depth.
pub fn exact_flow(
    depth_a: &DepthImage,
    _world_from_a: &Isometry3<f64>,
    depth_b: &DepthImage,
    _world_from_b: &Isometry3<f64>,
    k: &Intrinsics,
) -> Result<FlowField, EnvError> {
    if depth_a.width != depth_b.width || depth_a.height != depth_b.height {
        return Err(EnvError::Size("depth images differ".into()));
    }
    let n = k.pixel_count();
    Ok(FlowField {
        width: k.width,
        height: k.height,
        flow_px: vec![[0.0; 2]; n],
        valid: vec![false; n],
    })
}

//! Procedural texture recipes. (Placeholder; replaced by the full texture set.)

use serde::{Deserialize, Serialize};

/// A procedural texture recipe: baked into an RGB8 image on demand.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProceduralTexture {
    pub seed: u64,
    pub size_px: u32,
}

impl ProceduralTexture {
    /// Bake to `(width, height, rgb8)`.
    pub fn bake(&self) -> (u32, u32, Vec<u8>) {
        let n = self.size_px.max(1);
        (n, n, vec![128; n as usize * n as usize * 3])
    }
}

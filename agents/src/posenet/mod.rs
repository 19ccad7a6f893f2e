//! A small CNN that regresses the relative pose between two views (ServoNet-like),
//! the data it trains on, and its training loop.
//!
//! # Input and output
//! The current and goal RGB images are area-resampled to [`INPUT_WIDTH`] x
//! [`INPUT_HEIGHT`], normalised, and stacked as 6 channels (current first).
//! The 6 outputs are the pose of the goal camera in the current camera frame,
//! `current_from_goal = world_from_current^-1 * world_from_goal`: its
//! translation in metres divided by [`TRANSLATION_SCALE_M`] and its rotation
//! vector (`scaled_axis`) in radians divided by [`ROTATION_SCALE_RAD`], so
//! both halves of the regression target have comparable spread.
//!
//! Computation runs on burn's pure-Rust `flex` CPU backend.

pub mod data;
pub mod model;
pub mod train;

use burn::tensor::{Device, Tensor, TensorData};
use mpcvs_env::RgbImage;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

pub use model::PoseNet;

/// Network input width, pixels (512 / 4: the benchmark images box-filter exactly).
pub const INPUT_WIDTH: usize = 128;
/// Network input height, pixels (384 / 4).
pub const INPUT_HEIGHT: usize = 96;
/// Channels per image (RGB).
pub const IMAGE_CHANNELS: usize = 3;
/// Channels of the network input: current and goal image stacked.
pub const INPUT_CHANNELS: usize = 2 * IMAGE_CHANNELS;
/// Values in one resampled image.
pub const IMAGE_LEN: usize = IMAGE_CHANNELS * INPUT_WIDTH * INPUT_HEIGHT;
/// Outputs: translation (3) and rotation vector (3).
pub const OUTPUT_LEN: usize = 6;
/// Normalised translation output 1.0 means this many metres.
pub const TRANSLATION_SCALE_M: f64 = 0.5;
/// Normalised rotation output 1.0 means this many radians (about 11.5 deg).
pub const ROTATION_SCALE_RAD: f64 = 0.2;
/// Grey level subtracted before scaling (mid grey).
const PIXEL_MEAN: f32 = 127.5;
/// Grey-level spread the input is divided by.
const PIXEL_SPREAD: f32 = 64.0;

/// Why a pose network could not be built, loaded, saved or run.
#[derive(Debug, thiserror::Error)]
pub enum PoseNetError {
    /// The weights file is missing, unreadable, or does not fit the architecture.
    #[error("pose-network weights {path}: {message}")]
    Weights { path: String, message: String },
    /// Inputs of the wrong size.
    #[error("pose-network input: {0}")]
    Input(String),
    /// Training could not proceed (no data, non-finite loss...).
    #[error("pose-network training: {0}")]
    Training(String),
    #[error(transparent)]
    Env(#[from] mpcvs_env::EnvError),
    #[error(transparent)]
    Scene(#[from] mpcvs_scenes::SceneError),
}

/// The CPU device every pose-network computation runs on.
pub fn cpu_device() -> Device {
    Device::flex()
}

/// Area-resample an RGB image to the network's input size as 8-bit planar
/// channels (CHW). Each output pixel averages the source pixels whose centres
/// fall in its footprint, which is an exact box filter for integer factors
/// (512x384 -> 128x96 averages 4x4 blocks).
pub fn resample_rgb(image: &RgbImage) -> Result<Vec<u8>, PoseNetError> {
    let (w, h) = (image.width as usize, image.height as usize);
    if w < INPUT_WIDTH || h < INPUT_HEIGHT || image.rgb.len() != 3 * w * h {
        return Err(PoseNetError::Input(format!(
            "image {w}x{h} ({} bytes) must be at least {INPUT_WIDTH}x{INPUT_HEIGHT} RGB",
            image.rgb.len()
        )));
    }
    // Source column/row ranges of each output column/row.
    let span = |n_src: usize, n_dst: usize| -> Vec<(usize, usize)> {
        (0..n_dst)
            .map(|i| {
                let lo = (i * n_src).div_ceil(n_dst);
                let hi = ((i + 1) * n_src).div_ceil(n_dst).max(lo + 1).min(n_src);
                (lo, hi)
            })
            .collect()
    };
    let cols = span(w, INPUT_WIDTH);
    let rows = span(h, INPUT_HEIGHT);
    let plane = INPUT_WIDTH * INPUT_HEIGHT;
    let mut out = vec![0u8; IMAGE_LEN];
    for (oy, &(y0, y1)) in rows.iter().enumerate() {
        for (ox, &(x0, x1)) in cols.iter().enumerate() {
            let mut sum = [0u32; 3];
            for y in y0..y1 {
                let row = &image.rgb[3 * (y * w + x0)..3 * (y * w + x1)];
                for p in row.chunks_exact(3) {
                    sum[0] += u32::from(p[0]);
                    sum[1] += u32::from(p[1]);
                    sum[2] += u32::from(p[2]);
                }
            }
            let n = ((y1 - y0) * (x1 - x0)) as u32;
            for (c, s) in sum.iter().enumerate() {
                // Rounded mean; always <= 255.
                out[c * plane + oy * INPUT_WIDTH + ox] = ((s + n / 2) / n).min(255) as u8;
            }
        }
    }
    Ok(out)
}

/// Append the normalised network input of one (current, goal) pair of
/// resampled images to `out` (6 x H x W values, current channels first).
pub fn push_pair_input(current: &[u8], goal: &[u8], out: &mut Vec<f32>) {
    for img in [current, goal] {
        out.extend(
            img.iter()
                .map(|&v| (f32::from(v) - PIXEL_MEAN) / PIXEL_SPREAD),
        );
    }
}

/// A batch tensor `[n, 6, H, W]` from `n` concatenated pair inputs.
pub fn batch_tensor(values: Vec<f32>, n: usize, device: &Device) -> Tensor<4> {
    Tensor::from_data(
        TensorData::new(values, [n, INPUT_CHANNELS, INPUT_HEIGHT, INPUT_WIDTH]),
        device,
    )
}

/// The normalised regression target of a relative pose.
pub fn encode_pose(current_from_goal: &Isometry3<f64>) -> [f32; OUTPUT_LEN] {
    let t = current_from_goal.translation.vector / TRANSLATION_SCALE_M;
    let r = current_from_goal.rotation.scaled_axis() / ROTATION_SCALE_RAD;
    [t.x, t.y, t.z, r.x, r.y, r.z].map(|v| v as f32)
}

/// The relative pose a normalised network output stands for.
pub fn decode_pose(output: &[f32; OUTPUT_LEN]) -> Isometry3<f64> {
    let o = output.map(f64::from);
    let t = Vector3::new(o[0], o[1], o[2]) * TRANSLATION_SCALE_M;
    let r = Vector3::new(o[3], o[4], o[5]) * ROTATION_SCALE_RAD;
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resample_is_an_exact_box_filter_for_integer_factors() {
        let (w, h) = (4 * INPUT_WIDTH as u32, 4 * INPUT_HEIGHT as u32);
        let mut img = RgbImage::new(w, h);
        for y in 0..h as usize {
            for x in 0..w as usize {
                let i = 3 * (y * w as usize + x);
                // A 4x4 block averages to (x / 4) * 4 + 1.5 -> rounds up to +2.
                img.rgb[i] = (x % 256) as u8;
                img.rgb[i + 1] = 7;
                img.rgb[i + 2] = if (x / 4 + y / 4) % 2 == 0 { 200 } else { 0 };
            }
        }
        let r = resample_rgb(&img).unwrap();
        let plane = INPUT_WIDTH * INPUT_HEIGHT;
        assert_eq!(r[0], 2);
        assert_eq!(r[1], 6);
        assert_eq!(r[plane + 5], 7);
        assert_eq!(r[2 * plane], 200);
        assert_eq!(r[2 * plane + 1], 0);
    }

    #[test]
    fn resample_rejects_small_or_inconsistent_images() {
        assert!(resample_rgb(&RgbImage::new(64, 48)).is_err());
        let mut img = RgbImage::new(256, 192);
        img.rgb.pop();
        assert!(resample_rgb(&img).is_err());
        // Non-integer factors work.
        assert_eq!(
            resample_rgb(&RgbImage::new(200, 150)).unwrap().len(),
            IMAGE_LEN
        );
    }

    #[test]
    fn pose_encoding_round_trips() {
        let p = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 1.1),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.1, -0.25, 0.05)),
        );
        let q = decode_pose(&encode_pose(&p));
        assert!((p.translation.vector - q.translation.vector).norm() < 1e-6);
        assert!(p.rotation.angle_to(&q.rotation) < 1e-6);
    }
}

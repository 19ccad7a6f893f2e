//! What a visual-servoing agent perceives: the optical flow to the goal, a
//! depth estimate, and the quadratic form of the flow loss built from both.
//!
//! - [`DisFlow`]: dense optical flow from two images (below).
//! - [`depth`]: depth sources (exact, least-squares flow depth, the original
//!   code's heuristic, constant).
//! - [`interaction`]: the interaction matrix of a pixel and the flow loss
//!   `|L s - F|^2` summed over pixels as a 6x6 quadratic form.
//! - [`servo`]: the loop an agent runs each step: flow, depth and form, with
//!   warm starts, re-anchoring and a visibility check.
//!
//! This crate depends on `mpcvs-env` for its image and flow types only; it
//! has no learned component.
//!
//! Flow follows the project convention `F(Ia, Ib)`: pixel `p` of image `a` and
//! `p + F(p)` of image `b` see the same scene point, in pixels.
//!
//! [`DisFlow`] is a dense inverse search (Kroeger et al., ECCV 2016) estimator,
//! seeded by sparse feature matches on cold calls so it copes with displacements
//! of hundreds of pixels, and by a caller-provided warm start during servoing.
//! Its parameters, [`DisConfig`], are a few keys for the whole call and one
//! table per stage: [`FeatureParams`], [`DensifyParams`], [`SgmParams`],
//! [`LineSearchParams`], [`CandidateSearchParams`], [`EpiplaneParams`],
//! [`PatchParams`], [`VariationalParams`] and [`ValidityParams`].
//!
//! Results are deterministic: the same images give the same bits whatever the
//! thread count, and whether or not the CPU runs the AVX2 copies of the hot
//! pixel loops, which are chosen at run time ([`set_wide_simd`] switches them
//! off). Each estimator caches the last goal pyramids and keypoints it saw; a
//! cache hit returns exactly what recomputing would.

#![warn(missing_docs)]

pub mod depth;
pub mod depth_filter;
mod dis;
mod essential;
pub mod eval;
mod features;
pub mod fuse;
pub mod interaction;
pub mod pyramid;
pub mod servo;
mod simd;
pub mod synthetic;
pub mod visibility;

pub use dis::{
    CandidateSearchParams, DensifyParams, DisConfig, DisFlow, DisStats, EpiplaneParams,
    LineSearchParams, PatchParams, SgmParams, ValidityParams, VariationalParams,
};
pub use eval::{FlowErrorStats, flow_error};
pub use features::FeatureParams;
pub use fuse::{FusedFlow, fuse_by_residual, grey_image};
pub use mpcvs_env::FlowField;
pub use simd::set_wide_simd;

use mpcvs_env::RgbImage;

/// A flow estimate with per-pixel confidence.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowEstimate {
    /// The flow `F(a, b)`; `valid` marks the pixels the estimator trusts
    /// (target inside image `b` and photometrically consistent).
    pub flow: FlowField,
    /// Per-pixel confidence in `0..=1`, row-major like the flow.
    pub confidence: Vec<f32>,
}

/// Everything the servo perception can refuse ([`servo`], [`depth`],
/// [`interaction`]).
#[derive(Debug, thiserror::Error)]
pub enum PerceptionError {
    /// Inputs of the wrong size or kind.
    #[error("bad input: {0}")]
    Input(String),
    /// Inputs that carry no information (all-invalid flow, zero depth...).
    #[error("degenerate input: {0}")]
    Degenerate(String),
    /// A configuration value out of range or an unknown name.
    #[error("invalid configuration `{field}`: {message}")]
    Config {
        /// The offending key (`depth.kind`, `dis`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The flow estimator refused its input.
    #[error("flow estimation: {0}")]
    Flow(#[from] FlowError),
    /// The exact flow could not be computed.
    #[error(transparent)]
    Env(#[from] mpcvs_env::EnvError),
}

/// Everything a flow estimator can refuse.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FlowError {
    /// The two images differ in size.
    #[error("image sizes differ: {a_width}x{a_height} against {b_width}x{b_height}")]
    SizeMismatch {
        /// Width of image a (px).
        a_width: u32,
        /// Height of image a (px).
        a_height: u32,
        /// Width of image b (px).
        b_width: u32,
        /// Height of image b (px).
        b_height: u32,
    },
    /// An image with no pixels, or too small to estimate flow on.
    #[error("image too small: {width}x{height} (need at least {min_side_px} px a side)")]
    TooSmall {
        /// The image's width (px).
        width: u32,
        /// The image's height (px).
        height: u32,
        /// The smallest side accepted (px).
        min_side_px: u32,
    },
    /// An RGB buffer whose length is not `3 * width * height`.
    #[error("RGB buffer has {len} bytes, expected {expected}")]
    BadBuffer {
        /// The buffer's length (bytes).
        len: usize,
        /// `3 * width * height` (bytes).
        expected: usize,
    },
    /// A warm start whose size differs from the images.
    #[error("warm start is {width}x{height}, images are {image_width}x{image_height}")]
    WarmStartSize {
        /// The warm start's width (px).
        width: u32,
        /// The warm start's height (px).
        height: u32,
        /// The images' width (px).
        image_width: u32,
        /// The images' height (px).
        image_height: u32,
    },
    /// A warm start with a NaN or infinite value at a valid pixel.
    #[error("warm start has a non-finite value at pixel {index}")]
    NonFiniteWarmStart {
        /// Row-major index of the first such pixel.
        index: usize,
    },
    /// Intrinsics calibrated for another image size.
    #[error(
        "intrinsics are for {width}x{height} images, the images are {image_width}x{image_height}"
    )]
    IntrinsicsSize {
        /// The width the intrinsics are for (px).
        width: u32,
        /// The height the intrinsics are for (px).
        height: u32,
        /// The images' width (px).
        image_width: u32,
        /// The images' height (px).
        image_height: u32,
    },
    /// Fusion was asked to choose among no hypotheses.
    #[error("no flow hypothesis to fuse")]
    NoHypothesis,
    /// A configuration value out of its range.
    #[error("invalid configuration `{field}`: {message}")]
    Config {
        /// The offending key, as a path in [`DisConfig`] (`sgm.p1`).
        field: String,
        /// What is wrong with it.
        message: String,
    },
}

/// A dense optical-flow estimator `F(a, b)`.
pub trait FlowEstimator {
    /// A short name (`"dis"`, `"exact"`, ...).
    fn name(&self) -> &str;

    /// Estimate the flow from `a` to `b`. `warm_start`, when given, is a prior
    /// for `F(a, b)` (e.g. the previous estimate moved by the executed motion);
    /// estimators may use it to skip work.
    fn estimate(
        &mut self,
        a: &RgbImage,
        b: &RgbImage,
        warm_start: Option<&FlowField>,
    ) -> Result<FlowEstimate, FlowError>;
}

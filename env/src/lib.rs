//! A gym-like visual-servoing environment.
//!
//! A free-flying camera (a rapier rigid body) moves through a textured scene;
//! a CPU rasteriser renders RGB, metric depth and exact optical flow.
//!
//! # Conventions (binding for every crate)
//! - **World frame**: right-handed, metres, z up (as in `mpcvs-scenes`).
//! - **Camera frame**: OpenCV/ViSP: x right, y down, z forward (optical axis).
//! - **Poses** are `world_from_camera` isometries (camera-to-world), f64.
//! - **Twists** are body-frame `(vx, vy, vz, wx, wy, wz)` in m/s and rad/s; one
//!   control period applies `world_from_camera <- world_from_camera * exp(v dt)`.
//! - **Pixels**: pixel `(i, j)` (column, row) covers `[i, i+1) x [j, j+1)` and
//!   its centre has continuous coordinates `(u, v) = (i + 0.5, j + 0.5)`, so
//!   `cx = W/2, cy = H/2` is exactly the image centre.
//! - **Depth** is z-depth along the optical axis, f32 metres; `valid` marks the
//!   pixels that saw geometry.
//! - **Flow** `F(a, b)`: pixel `p` of image `a` and `p + F(p)` of image `b` see the
//!   same scene point (pixels).
//! - **Determinism**: the same seed gives the same episode bit for bit,
//!   whatever the thread count: parallel loops only split work over rows.

#![warn(missing_docs)]

pub mod camera;
pub mod clock;
pub mod dynamics;
pub mod env;
pub mod episodes;
mod error;
pub mod flow;
pub mod image;
pub mod io;
pub mod metrics;
pub mod perturb;
pub mod render;
pub mod se3;
pub mod simd;

pub use camera::Intrinsics;
pub use env::{
    ActionBounds, Env, EnvConfig, EpisodePoses, Info, Observation, Privileged, PrivilegedInputs,
    Step, StopReason,
};
pub use error::EnvError;
pub use flow::{FlowField, exact_flow, warp_backward};
pub use image::{DepthImage, RgbImage};
pub use perturb::PerturbConfig;
pub use render::{Frame, Renderer};
pub use se3::Twist;

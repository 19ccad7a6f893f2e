//! The camera as a rapier rigid body. (Placeholder API.)

use mpcvs_scenes::Scene;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::{EnvError, Twist};

/// Physical settings of the flying camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DynamicsConfig {
    /// Radius of the camera's ball collider, metres.
    pub collider_radius_m: f64,
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        DynamicsConfig {
            collider_radius_m: 0.05,
        }
    }
}

/// What one physics step did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionOutcome {
    pub world_from_camera: Isometry3<f64>,
    /// True if the camera's collider touched the scene during the step.
    pub collided: bool,
}

/// The camera body in its physics world.
pub struct CameraBody {
    world_from_camera: Isometry3<f64>,
}

impl CameraBody {
    pub fn new(
        scene: &Scene,
        world_from_camera: Isometry3<f64>,
        _cfg: &DynamicsConfig,
    ) -> Result<Self, EnvError> {
        scene.validate()?;
        Ok(CameraBody { world_from_camera })
    }

    pub fn pose(&self) -> Isometry3<f64> {
        self.world_from_camera
    }

    pub fn set_pose(&mut self, world_from_camera: Isometry3<f64>) {
        self.world_from_camera = world_from_camera;
    }

    /// Fly for `dt_s` with the (already limited and noised) body twist.
    pub fn step(&mut self, twist: &Twist, dt_s: f64) -> Result<MotionOutcome, EnvError> {
        self.world_from_camera *= crate::se3::exp_twist(twist, dt_s);
        Ok(MotionOutcome {
            world_from_camera: self.world_from_camera,
            collided: false,
        })
    }
}

/// Everything the environment can refuse.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    Scene(#[from] mpcvs_scenes::SceneError),
    /// Intrinsics that cannot describe a pinhole camera.
    #[error("degenerate intrinsics: {0}")]
    Intrinsics(String),
    /// A command with a NaN or infinite component; the state is unchanged.
    #[error("non-finite command {0:?}: the state is unchanged")]
    NonFiniteCommand([f64; 6]),
    /// A configuration value out of its range.
    #[error("invalid configuration `{field}`: {message}")]
    Config { field: String, message: String },
    /// `step` before `reset`, or after the episode ended.
    #[error("{0}")]
    State(String),
    /// Two images or fields that must match in size do not.
    #[error("size mismatch: {0}")]
    Size(String),
    /// No episode satisfying the sampling constraints was found.
    #[error("episode sampling failed for scene `{scene}`: {message}")]
    Sampling { scene: String, message: String },
    /// The physics engine could not be set up for this scene.
    #[error("physics: {0}")]
    Physics(String),
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
}

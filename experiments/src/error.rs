use std::path::PathBuf;

/// Errors of the command line, each naming what the user gave.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    #[error(transparent)]
    Env(#[from] mpcvs_env::EnvError),
    #[error(transparent)]
    Scene(#[from] mpcvs_scenes::SceneError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{0}")]
    Usage(String),
    /// A controller stopped the run (an exception in user code, an
    /// interrupt); the episode it was in is not recorded.
    #[error("run stopped: {0}")]
    Aborted(String),
}

impl CliError {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        CliError::Io {
            path: path.into(),
            source,
        }
    }
}

//! Turn what the user typed (`--scene NAME|EPISODE.toml`) into a scene, its
//! episode poses and the camera intrinsics.

use std::path::Path;

use mpcvs_env::episodes::builtin_episode;
use mpcvs_env::{EpisodePoses, Intrinsics};
use mpcvs_scenes::Scene;

use crate::error::CliError;

/// A scene with its episode, ready for an environment.
pub struct Resolved {
    /// What to call the run (the scene name or the episode file's stem).
    pub label: String,
    pub scene: Scene,
    pub poses: EpisodePoses,
    pub intrinsics: Intrinsics,
}

/// Resolve a built-in scene name or a path to an episode TOML file.
pub fn resolve(arg: &str, default_k: &Intrinsics) -> Result<Resolved, CliError> {
    let path = Path::new(arg);
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml")) {
        return resolve_file(path, default_k);
    }
    let e = builtin_episode(arg, 0, default_k)?;
    Ok(Resolved {
        label: e.info.name.clone(),
        scene: e.scene,
        poses: e.episode.poses,
        intrinsics: *default_k,
    })
}

fn resolve_file(path: &Path, default_k: &Intrinsics) -> Result<Resolved, CliError> {
    let _ = default_k;
    Err(CliError::Usage(format!(
        "{}: episode files are not supported yet",
        path.display()
    )))
}

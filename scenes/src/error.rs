use std::path::PathBuf;

/// Everything that can go wrong while building, loading or validating a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A glTF/GLB file is malformed or unsupported.
    #[error("glTF file {path}: {message}")]
    Gltf { path: PathBuf, message: String },
    /// An episode (TOML) file is malformed; `field` names the offending key.
    #[error("episode file {path}: field `{field}`: {message}")]
    Episode {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// An episode file is not valid TOML (the message gives line and column).
    #[error("episode file {path}: invalid TOML: {message}")]
    EpisodeSyntax { path: PathBuf, message: String },
    /// A camera pose cannot be resolved (e.g. a zero quaternion, or a look-at
    /// target equal to the position).
    #[error("invalid camera pose: {message}")]
    Pose { message: String },
    /// A texture image is malformed.
    #[error("texture `{name}`: {message}")]
    Texture { name: String, message: String },
    /// No built-in scene has this name.
    #[error("unknown scene `{name}`; run `mpcvs scenes` to list the built-in scenes")]
    UnknownScene { name: String },
    /// The scene description is inconsistent (bad indices, non-finite vertices...).
    #[error("scene `{scene}`: {message}")]
    Invalid { scene: String, message: String },
}

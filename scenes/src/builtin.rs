//! The built-in benchmark suite: named procedural scenes, split into test and train.

use serde::{Deserialize, Serialize};

use crate::{Scene, SceneError};

/// Which part of the suite a scene belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// One of the 10 benchmark scenes; never used for tuning.
    Test,
    /// For training and tuning agents.
    Train,
}

impl Split {
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Test => "test",
            Split::Train => "train",
        }
    }
}

/// A named built-in scene.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BuiltinScene {
    pub name: String,
    pub split: Split,
    pub seed: u64,
}

/// Every built-in scene, test scenes first.
pub fn suite() -> Vec<BuiltinScene> {
    let mut v: Vec<BuiltinScene> = (0..10)
        .map(|i| BuiltinScene {
            name: format!("test-{i:02}"),
            split: Split::Test,
            seed: 1000 + i,
        })
        .collect();
    v.extend((0..20).map(|i| BuiltinScene {
        name: format!("train-{i:02}"),
        split: Split::Train,
        seed: 5000 + i,
    }));
    v
}

/// Look a built-in scene up by name.
pub fn find(name: &str) -> Result<BuiltinScene, SceneError> {
    suite()
        .into_iter()
        .find(|s| s.name == name)
        .ok_or_else(|| SceneError::UnknownScene {
            name: name.to_string(),
        })
}

/// Generate a built-in scene by name.
pub fn generate(name: &str) -> Result<Scene, SceneError> {
    let s = find(name)?;
    Ok(crate::procgen::generate_room(&s.name, s.seed))
}

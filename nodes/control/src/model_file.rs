//! What DAJI-Act and DAJI-Flow model files share: a `manifest.toml` (or a folder holding one)
//! next to a safetensors weights file, one error type naming the file, and the
//! trained/UNTRAINED description every log line about a model carries.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// A model file that cannot be used, naming the file and what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct ModelError {
    pub file: PathBuf,
    pub message: String,
}

impl ModelError {
    pub fn new(file: &Path, message: impl Into<String>) -> Self {
        Self {
            file: file.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Reads and parses the manifest at `path` (a file, or a folder with `manifest.toml`);
/// returns its path and contents. `what` names the model kind in errors.
pub fn read_manifest<T: DeserializeOwned>(
    path: &Path,
    what: &str,
) -> Result<(PathBuf, T), ModelError> {
    let file = if path.is_dir() {
        path.join("manifest.toml")
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&file)
        .map_err(|e| ModelError::new(&file, format!("cannot read the {what} manifest: {e}")))?;
    let manifest = daji_runtime::config::parse_toml(&file, &text, "").map_err(|e| {
        let at = e
            .position
            .map_or(String::new(), |(l, c)| format!("line {l}:{c}: "));
        let key = if e.key.is_empty() {
            String::new()
        } else {
            format!("key `{}`: ", e.key)
        };
        ModelError::new(&file, format!("{at}{key}{}", e.message))
    })?;
    Ok((file, manifest))
}

/// The weights file a manifest names, relative to the manifest.
pub fn weights_path(manifest_file: &Path, weights: &str) -> PathBuf {
    manifest_file
        .parent()
        .unwrap_or(Path::new("."))
        .join(weights)
}

/// "NAME [trained] from FILE" or "NAME [UNTRAINED, seeded weights] from FILE".
pub fn describe(name: &str, trained: bool, file: &Path) -> String {
    format!(
        "{name} [{}] from {}",
        if trained {
            "trained"
        } else {
            "UNTRAINED, seeded weights"
        },
        file.display()
    )
}

/// Writes `dir/manifest.toml`; returns its path.
pub fn write_manifest<T: serde::Serialize>(dir: &Path, manifest: &T) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let file = dir.join("manifest.toml");
    std::fs::write(&file, toml::to_string(manifest)?)?;
    Ok(file)
}

//! The robot model's files for the client: the URDF names its meshes `package://daji_robot/…`
//! and the client fetches them over the WebSocket (the protocol's assets capability), so
//! Foxglove shows the G1 with no set-up on the viewing machine.

use std::path::{Path, PathBuf};

/// The URI prefix of every served file.
pub const PACKAGE: &str = "package://daji_robot";

/// Serves the files below one folder (the URDF's) and nothing else.
#[derive(Debug, Clone)]
pub struct RobotFiles {
    root: PathBuf,
}

impl RobotFiles {
    /// The folder holding `urdf` (its meshes are below it).
    pub fn beside(urdf: &Path) -> anyhow::Result<Self> {
        let root = urdf
            .canonicalize()
            .map_err(|e| anyhow::anyhow!("urdf {}: {e}", urdf.display()))?
            .parent()
            .map(Path::to_path_buf)
            .ok_or_else(|| anyhow::anyhow!("urdf {} has no folder", urdf.display()))?;
        Ok(Self { root })
    }

    /// The bytes behind `uri`; an error (sent to the client) for anything outside the folder.
    pub fn fetch(&self, uri: &str) -> Result<Vec<u8>, String> {
        let rel = uri
            .strip_prefix(PACKAGE)
            .and_then(|r| r.strip_prefix('/'))
            .ok_or_else(|| format!("{uri}: not a {PACKAGE}/ file"))?;
        let path = self
            .root
            .join(rel)
            .canonicalize()
            .map_err(|e| format!("{uri}: {e}"))?;
        if !path.starts_with(&self.root) || !path.is_file() {
            return Err(format!("{uri}: not a file of the robot model"));
        }
        std::fs::read(&path).map_err(|e| format!("{uri}: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serves_meshes_and_nothing_outside_the_robot_folder() {
        let files = RobotFiles::beside(&daji_msgs::assets::g1_urdf()).unwrap();
        let stl = files
            .fetch(&format!("{PACKAGE}/meshes/pelvis.STL"))
            .unwrap();
        assert!(stl.len() > 1000);
        assert!(files.fetch(&format!("{PACKAGE}/../g1/LICENSE")).is_ok());
        assert!(files
            .fetch(&format!("{PACKAGE}/../../Cargo.toml"))
            .unwrap_err()
            .contains("not a file of the robot model"));
        assert!(files.fetch("file:///etc/passwd").is_err());
        assert!(files.fetch(&format!("{PACKAGE}/meshes")).is_err());
    }
}

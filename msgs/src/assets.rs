//! The robot description files daji ships (`robots/` at the repository root): the Unitree G1
//! MuJoCo scene and URDF that every default path names.
//!
//! Defaults are absolute paths found here, so a graph file in any folder gets the shipped G1
//! without `../` hops; a graph that sets its own `model` or `urdf` is resolved against the graph
//! file as before.

use std::path::{Path, PathBuf};

/// A file every daji root holds: how a root is recognised.
const MARKER: &str = "robots/g1/scene_29dof.xml";

/// The folder that holds `robots/`: `$DAJI_HOME` when set; else the repository that holds the
/// running executable (`target/<profile>/daji`, or a test under `target/<profile>/deps/`);
/// else the source tree this crate was built from.
pub fn root() -> PathBuf {
    if let Some(home) = std::env::var_os("DAJI_HOME") {
        return PathBuf::from(home);
    }
    if let Some(found) = std::env::current_exe().ok().and_then(|exe| {
        exe.ancestors()
            .skip(1)
            .take(4)
            .find(|d| d.join(MARKER).is_file())
            .map(Path::to_path_buf)
    }) {
        return found;
    }
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
}

/// The G1's MuJoCo scene (floor, light, the 29-DoF robot).
pub fn g1_scene() -> PathBuf {
    root().join("robots/g1/scene_29dof.xml")
}

/// The G1's URDF (joint limits, link frames, meshes for `/robot_description`).
pub fn g1_urdf() -> PathBuf {
    root().join("robots/g1/g1_29dof.urdf")
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_shipped_g1_files_are_found() {
        assert!(
            super::g1_scene().is_file(),
            "{}",
            super::g1_scene().display()
        );
        assert!(super::g1_urdf().is_file(), "{}", super::g1_urdf().display());
    }
}

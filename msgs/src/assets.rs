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

/// A URDF whose relative mesh paths (`filename="meshes/…"`) point at `base` instead
/// (`file:///…/robots/g1/` for RViz, `package://…/` for a viewer that fetches assets): a
/// `/robot_description` is read by programs that do not know where the file was.
pub fn urdf_with_mesh_base(urdf: &str, base: &str) -> String {
    let base = base.trim_end_matches('/');
    urdf.replace("filename=\"meshes/", &format!("filename=\"{base}/meshes/"))
}

/// `file://` + the folder of `urdf`: the mesh base for a viewer on this machine.
pub fn file_uri_of_folder(urdf: &Path) -> String {
    let dir = urdf
        .canonicalize()
        .unwrap_or_else(|_| urdf.to_path_buf())
        .parent()
        .map_or_else(|| PathBuf::from("/"), Path::to_path_buf);
    format!("file://{}", dir.display())
}

#[cfg(test)]
mod tests {
    #[test]
    fn mesh_paths_point_at_the_given_base() {
        let u = r#"<mesh filename="meshes/pelvis.STL"/><mesh filename="/abs/x.STL"/>"#;
        assert_eq!(
            super::urdf_with_mesh_base(u, "package://daji/robots/g1/"),
            r#"<mesh filename="package://daji/robots/g1/meshes/pelvis.STL"/><mesh filename="/abs/x.STL"/>"#
        );
        let f = super::file_uri_of_folder(&super::g1_urdf());
        assert!(f.starts_with("file:///") && f.ends_with("robots/g1"), "{f}");
    }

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

//! # daji-reference: the independent numpy implementations, for tests and benchmarks only
//!
//! Runs the numpy reference implementations (`nodes/reference/*.py`) that the golden-vector
//! tests and `daji bench act` compare against. No node depends on it. numpy comes from set-up
//! (`.deps/numpy/`), never from the system.

use std::path::Path;
use std::process::Command;

use daji_control::nn::Tensors;

/// `python3 nodes/reference/SCRIPT` with set-up's numpy on the path; `root` is the repository.
pub fn command(root: &Path, script: &str) -> Command {
    let mut c = Command::new("python3");
    c.env("PYTHONPATH", root.join(".deps/numpy/wheel"))
        .arg(root.join("nodes/reference").join(script));
    c
}

/// `SCRIPT golden MANIFEST INPUTS OUT`: the reference's outputs for `inputs` (safetensors).
pub fn golden(
    root: &Path,
    script: &str,
    manifest: &Path,
    inputs: &Path,
) -> anyhow::Result<Tensors> {
    let out = inputs.with_file_name("golden.safetensors");
    let r = command(root, script)
        .arg("golden")
        .arg(manifest)
        .arg(inputs)
        .arg(&out)
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run python3: {e}"))?;
    anyhow::ensure!(
        r.status.success(),
        "numpy reference {script} failed (scripts/setup.sh puts numpy in .deps/numpy): {}",
        String::from_utf8_lossy(&r.stderr)
    );
    Ok(Tensors::load(&out)?)
}

//! DAJI-Act model files: `manifest.toml` (everything that is not a weight: joint order,
//! default pose, action scale, gains, observation scales, architecture, provenance) next to a
//! safetensors weights file. Loading checks the manifest against this build and every tensor's
//! shape against the manifest's architecture.

use std::path::{Path, PathBuf};

use daji_msgs::{JOINT_NAMES, LATENT_DIM, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use super::net::{ActArch, ActNet};
use crate::model_file;
use crate::obs::{ActObsScales, ACT_OBS_DIM};

/// The manifest format this build reads.
pub const MANIFEST_FORMAT: &str = "daji-act/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Motor order of actions and gains; must be daji's.
    pub joint_names: Vec<String>,
    pub default_q: Vec<f32>,
    /// q* = default_q + action_scale · clip(action, ±action_clip).
    pub action_scale: Vec<f32>,
    pub action_clip: f32,
    pub kp: Vec<f32>,
    pub kd: Vec<f32>,
    pub control_hz: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActManifest {
    pub format: String,
    pub name: String,
    /// false: seeded, untrained weights (tests, benchmarks). Logged at every load.
    pub trained: bool,
    /// Weights file, relative to the manifest.
    pub weights: String,
    /// Where the weights came from: teacher, data, training command, metrics.
    #[serde(default)]
    pub provenance: String,
    pub arch: ActArch,
    pub robot: RobotSpec,
    pub obs: ActObsScales,
    /// The learned stop (d_z values): E_ref's latent of the teacher's stand reference
    /// ([`crate::teacher::stop_latent`]). When no chunk covers a tick for longer than the grace
    /// period, Act decodes it: the trained transition to a stand from any motion. Without it
    /// Act stands by moving to the default pose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_latent: Option<Vec<f32>>,
}

pub use crate::model_file::ModelError;

impl ActManifest {
    pub fn check(&self) -> Result<(), String> {
        if self.format != MANIFEST_FORMAT {
            return Err(format!(
                "format is {:?}; this build reads {MANIFEST_FORMAT:?}",
                self.format
            ));
        }
        self.arch.check()?;
        let a = &self.arch;
        if let Some(z) = &self.stop_latent {
            if z.len() != a.d_z || z.iter().any(|v| !v.is_finite()) {
                return Err(format!(
                    "stop_latent must hold {} finite values (arch.d_z), found {} values",
                    a.d_z,
                    z.len()
                ));
            }
        }
        if a.d_prop != ACT_OBS_DIM {
            return Err(format!(
                "arch.d_prop is {}; the observation builder produces {ACT_OBS_DIM}",
                a.d_prop
            ));
        }
        if a.d_act != NUM_JOINTS {
            return Err(format!(
                "arch.d_act is {}; the G1 has {NUM_JOINTS}",
                a.d_act
            ));
        }
        if a.d_z > LATENT_DIM {
            return Err(format!(
                "arch.d_z is {}; intent chunks carry {LATENT_DIM}",
                a.d_z
            ));
        }
        let r = &self.robot;
        if r.joint_names.len() != NUM_JOINTS {
            return Err(format!(
                "robot.joint_names lists {} joints; expected {NUM_JOINTS}",
                r.joint_names.len()
            ));
        }
        if let Some((i, n)) = r
            .joint_names
            .iter()
            .enumerate()
            .find(|(i, n)| n.as_str() != JOINT_NAMES[*i])
        {
            return Err(format!(
                "robot.joint_names[{i}] is {n:?}; daji's motor {i} is {:?}",
                JOINT_NAMES[i]
            ));
        }
        for (k, v, nonneg) in [
            ("default_q", &r.default_q, false),
            ("action_scale", &r.action_scale, true),
            ("kp", &r.kp, true),
            ("kd", &r.kd, true),
        ] {
            if v.len() != NUM_JOINTS {
                return Err(format!(
                    "robot.{k} has {} values; expected {NUM_JOINTS}",
                    v.len()
                ));
            }
            if let Some((i, x)) = v
                .iter()
                .enumerate()
                .find(|(_, x)| !x.is_finite() || (nonneg && **x < 0.0))
            {
                return Err(format!(
                    "robot.{k}[{i}] is {x}; expected a finite number{}",
                    if nonneg { " ≥ 0" } else { "" }
                ));
            }
        }
        if !(r.action_clip.is_finite() && r.action_clip > 0.0) {
            return Err(format!(
                "robot.action_clip must be > 0, found {}",
                r.action_clip
            ));
        }
        if !(r.control_hz.is_finite() && r.control_hz > 0.0) {
            return Err(format!(
                "robot.control_hz must be > 0, found {}",
                r.control_hz
            ));
        }
        let o = &self.obs;
        if [o.ang_vel, o.gravity, o.joint_pos, o.joint_vel, o.action]
            .iter()
            .any(|v| !v.is_finite())
        {
            return Err("obs scales must be finite".into());
        }
        Ok(())
    }

    pub fn arr(v: &[f32]) -> [f32; NUM_JOINTS] {
        std::array::from_fn(|i| v[i])
    }
}

/// A loaded DAJI-Act model.
#[derive(Debug, Clone)]
pub struct ActModel {
    pub file: PathBuf,
    pub manifest: ActManifest,
    pub net: ActNet,
}

impl ActModel {
    /// Reads `manifest.toml` (or a folder holding one) and its weights.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let (file, manifest): (PathBuf, ActManifest) = model_file::read_manifest(path, "DAJI-Act")?;
        manifest.check().map_err(|m| ModelError::new(&file, m))?;
        let weights = model_file::weights_path(&file, &manifest.weights);
        let werr = |e: crate::nn::WeightsError| ModelError::new(&weights, e.message);
        let tensors = crate::nn::Tensors::load(&weights).map_err(werr)?;
        let net = ActNet::from_tensors(manifest.arch.clone(), tensors).map_err(werr)?;
        Ok(Self {
            file,
            manifest,
            net,
        })
    }

    /// Writes `dir/manifest.toml` and `dir/weights.safetensors`.
    pub fn save(manifest: &ActManifest, net: &ActNet, dir: &Path) -> anyhow::Result<PathBuf> {
        std::fs::create_dir_all(dir)?;
        let mut m = manifest.clone();
        m.weights = "weights.safetensors".into();
        m.arch = net.arch.clone();
        net.to_tensors().write(&dir.join(&m.weights))?;
        model_file::write_manifest(dir, &m)
    }

    /// "trained" or "UNTRAINED, seeded weights": said in every log line about the model.
    pub fn describe(&self) -> String {
        model_file::describe(&self.manifest.name, self.manifest.trained, &self.file)
    }
}

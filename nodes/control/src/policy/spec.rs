//! Policy configs: everything about a third-party ONNX controller that is not in its weights —
//! observation layout, scales, default pose, gains, action scale, gait clock — so a new policy
//! is added with a TOML file, not code.

use std::path::{Path, PathBuf};

use daji_msgs::{JOINT_NAMES, NUM_JOINTS};
use serde::Deserialize;

/// One observation term; the observation is the terms concatenated in the listed order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Term {
    /// The previous raw (unscaled, clipped) action, 29.
    LastAction,
    /// IMU angular velocity in the pelvis frame, 3.
    BaseAngVel,
    /// Gravity direction in the pelvis frame, 3.
    ProjectedGravity,
    /// Joint positions minus the default pose, 29.
    JointPosRel,
    /// Joint velocities, 29.
    JointVel,
    /// Commanded (vx, vy), 2.
    CommandLinVelXy,
    /// Commanded yaw rate, 1.
    CommandYawRate,
    /// sin of the two gait phases, 2.
    GaitPhaseSin,
    /// cos of the two gait phases, 2.
    GaitPhaseCos,
    /// Reference joint positions and velocities the model output on its previous call, 58.
    ReferenceMotion,
    /// First two columns (row-major) of R(robot body⁻¹ ⊗ reference body), yaw offsets at the
    /// clip start removed, 6.
    ReferenceOrientation,
}

impl Term {
    pub fn width(self) -> usize {
        match self {
            Term::LastAction | Term::JointPosRel | Term::JointVel => NUM_JOINTS,
            Term::BaseAngVel | Term::ProjectedGravity => 3,
            Term::CommandLinVelXy | Term::GaitPhaseSin | Term::GaitPhaseCos => 2,
            Term::CommandYawRate => 1,
            Term::ReferenceMotion => 2 * NUM_JOINTS,
            Term::ReferenceOrientation => 6,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsTerm {
    pub term: Term,
    #[serde(default = "one")]
    pub scale: f64,
}

fn one() -> f64 {
    1.0
}
fn clip() -> f64 {
    100.0
}

/// A number for all joints or one per joint.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum PerJoint {
    All(f64),
    Each(Vec<f64>),
}

/// Gains given in the config or read from the model's metadata (a JSON list under that key).
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum Gains {
    Each(Vec<f64>),
    Metadata { metadata: String },
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitSpec {
    pub period_s: f64,
    pub initial_phase: [f64; 2],
    pub stand_phase: [f64; 2],
    /// Commands below this (m/s and rad/s) count as "stand".
    pub stand_threshold: f64,
}

/// A motion-tracking policy that carries its reference clip (BeyondMimic-style): it is fed the
/// clip frame index and returns the reference it tracks next.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSpec {
    /// Input tensor [1, 1] fed with the clip frame index.
    pub time_input: String,
    /// Outputs: reference joint positions [1, 29], velocities [1, 29], body orientation [1, 4] (x, y, z, w).
    pub joint_pos: String,
    pub joint_vel: String,
    pub quat_xyzw: String,
    /// Metadata key holding the URDF (a JSON string) whose chain gives the robot's body orientation.
    pub urdf_metadata: String,
    pub root_link: String,
    pub body_link: String,
    /// Seconds to ramp from the measured pose to the clip's first frame before it starts.
    pub start_ramp_s: f64,
    /// Frames of the clip; after the last one the final pose is held.
    pub frames: u64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicySpec {
    pub name: String,
    /// ONNX file, relative to the policy config.
    pub model: PathBuf,
    pub input: String,
    pub output: String,
    /// Control rate the policy was trained at.
    pub control_hz: f64,
    pub action_scale: PerJoint,
    #[serde(default = "clip")]
    pub action_clip: f64,
    pub default_q: Vec<f64>,
    pub kp: Gains,
    pub kd: Gains,
    /// Metadata key holding the model's joint order (JSON list); checked against daji's.
    pub joint_names_metadata: Option<String>,
    /// Command limits [vx, vy, yaw]: commands are clamped to ±these.
    pub command_limits: Option<[f64; 3]>,
    pub obs: Vec<ObsTerm>,
    pub gait: Option<GaitSpec>,
    pub reference: Option<ReferenceSpec>,
}

/// A policy config problem: file, key, what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{}: {key}: {message}", file.display())]
pub struct SpecError {
    pub file: PathBuf,
    pub key: String,
    pub message: String,
}

impl PolicySpec {
    /// A fresh gait clock of this policy (None without a `[gait]`).
    pub fn gait_clock(&self) -> Option<crate::obs::GaitPhase> {
        self.gait.as_ref().map(|g| {
            crate::obs::GaitPhase::new(
                g.period_s,
                1.0 / self.control_hz,
                g.initial_phase,
                g.stand_phase,
                g.stand_threshold,
            )
        })
    }

    /// Reads and checks a policy config.
    pub fn load(file: &Path) -> Result<Self, SpecError> {
        let err = |key: &str, message: String| SpecError {
            file: file.to_path_buf(),
            key: key.to_string(),
            message,
        };
        let text = std::fs::read_to_string(file)
            .map_err(|e| err("file", format!("cannot read the policy config: {e}")))?;
        let spec: PolicySpec =
            daji_runtime::config::parse_toml(file, &text, "").map_err(|e| SpecError {
                file: file.to_path_buf(),
                key: e.key.clone(),
                message: e.message.clone(),
            })?;
        if spec.default_q.len() != NUM_JOINTS {
            return Err(err(
                "default_q",
                format!(
                    "expected {NUM_JOINTS} values in motor order, found {}",
                    spec.default_q.len()
                ),
            ));
        }
        if let PerJoint::Each(v) = &spec.action_scale {
            if v.len() != NUM_JOINTS {
                return Err(err(
                    "action_scale",
                    format!("expected one number or {NUM_JOINTS}, found {}", v.len()),
                ));
            }
        }
        for (k, g) in [("kp", &spec.kp), ("kd", &spec.kd)] {
            if let Gains::Each(v) = g {
                if v.len() != NUM_JOINTS || v.iter().any(|x| !x.is_finite() || *x < 0.0) {
                    return Err(err(
                        k,
                        format!("expected {NUM_JOINTS} non-negative gains, found {v:?}"),
                    ));
                }
            }
        }
        if spec.obs.is_empty() {
            return Err(err("obs", "expected at least one observation term".into()));
        }
        let uses_phase = spec
            .obs
            .iter()
            .any(|t| matches!(t.term, Term::GaitPhaseSin | Term::GaitPhaseCos));
        if uses_phase && spec.gait.is_none() {
            return Err(err(
                "gait",
                "the observation uses gait phases but there is no [gait] table".into(),
            ));
        }
        let uses_ref = spec
            .obs
            .iter()
            .any(|t| matches!(t.term, Term::ReferenceMotion | Term::ReferenceOrientation));
        if uses_ref && spec.reference.is_none() {
            return Err(err(
                "reference",
                "the observation uses reference terms but there is no [reference] table".into(),
            ));
        }
        if let Some(r) = &spec.reference {
            if !(r.start_ramp_s.is_finite() && r.start_ramp_s >= 0.0) || r.frames == 0 {
                return Err(err(
                    "reference",
                    "expected start_ramp_s ≥ 0 and frames ≥ 1".into(),
                ));
            }
        }
        if !(spec.control_hz.is_finite() && spec.control_hz > 0.0) {
            return Err(err(
                "control_hz",
                format!("expected a positive rate, found {}", spec.control_hz),
            ));
        }
        Ok(spec)
    }

    pub fn obs_len(&self) -> usize {
        self.obs.iter().map(|t| t.term.width()).sum()
    }

    /// The model path, resolved against the config's folder.
    pub fn model_path(&self, spec_file: &Path) -> PathBuf {
        spec_file
            .parent()
            .unwrap_or(Path::new("."))
            .join(&self.model)
    }

    /// Per-joint values of `g`, reading metadata through `meta`.
    pub fn resolve_gains(
        &self,
        g: &Gains,
        meta: &dyn Fn(&str) -> Option<String>,
    ) -> Result<[f32; NUM_JOINTS], String> {
        let v: Vec<f64> = match g {
            Gains::Each(v) => v.clone(),
            Gains::Metadata { metadata } => {
                let text = meta(metadata)
                    .ok_or_else(|| format!("the model has no metadata '{metadata}'"))?;
                serde_json::from_str(&text).map_err(|e| {
                    format!("metadata '{metadata}' is not a JSON list of numbers: {e}")
                })?
            }
        };
        if v.len() != NUM_JOINTS || v.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(format!(
                "expected {NUM_JOINTS} non-negative gains, got {} values",
                v.len()
            ));
        }
        Ok(std::array::from_fn(|i| v[i] as f32))
    }

    /// Checks the model's joint order (metadata) against daji's motor order.
    pub fn check_joint_order(&self, meta: &dyn Fn(&str) -> Option<String>) -> Result<(), String> {
        let Some(key) = &self.joint_names_metadata else {
            return Ok(());
        };
        let text = meta(key).ok_or_else(|| format!("the model has no metadata '{key}'"))?;
        let names: Vec<String> = serde_json::from_str(&text)
            .map_err(|e| format!("metadata '{key}' is not a JSON list: {e}"))?;
        if names.len() != NUM_JOINTS {
            return Err(format!(
                "metadata '{key}' lists {} joints, daji's G1 has {NUM_JOINTS}",
                names.len()
            ));
        }
        if let Some((i, n)) = names
            .iter()
            .enumerate()
            .find(|(i, n)| n.as_str() != JOINT_NAMES[*i])
        {
            return Err(format!(
                "joint {i} of the model is '{n}', daji's motor {i} is '{}'",
                JOINT_NAMES[i]
            ));
        }
        Ok(())
    }

    pub fn action_scales(&self) -> [f32; NUM_JOINTS] {
        match &self.action_scale {
            PerJoint::All(s) => [*s as f32; NUM_JOINTS],
            PerJoint::Each(v) => std::array::from_fn(|i| v[i] as f32),
        }
    }
}

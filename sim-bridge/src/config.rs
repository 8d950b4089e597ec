//! Parameters of the simulated G1 (the `params` table of a `sim` node in a graph file).

use std::collections::BTreeMap;
use std::path::PathBuf;

use daji_msgs::g1::G1_STAND_Q;
use daji_msgs::NUM_JOINTS;
use serde::Deserialize;

/// How the simulation advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SimMode {
    /// Paced to the wall clock at the control rate.
    #[default]
    Realtime,
    /// One control tick per received command, as fast as the controller answers; deterministic.
    Lockstep,
}

/// Per-joint changes to the model, by joint name.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointOverride {
    pub armature: Option<f64>,
    pub damping: Option<f64>,
    pub frictionloss: Option<f64>,
    /// Symmetric actuator torque limit, N·m (replaces the model's ctrlrange).
    pub torque_limit: Option<f64>,
}

/// Velocity kicks applied to the base at intervals (as legged-robot training does).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PushConfig {
    /// Seconds between pushes (simulation time).
    pub interval_s: f64,
    /// Each push adds a horizontal base velocity uniformly in ±max_velocity (m/s) per axis.
    pub max_velocity: f64,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// MJCF scene; relative paths are relative to the graph file's folder.
    pub model: PathBuf,
    pub mode: SimMode,
    /// Physics time step, s.
    pub physics_dt: f64,
    /// Physics steps per control tick (control rate = 1 / (physics_dt · decimation)).
    pub decimation: u32,
    /// Realtime mode: no valid command for this long → damping.
    pub command_timeout_s: f64,
    /// Realtime mode: keep the robot at its initial pose (as on a gantry), publishing its
    /// state, until the first valid command arrives; physics starts then.
    pub wait_for_first_command: bool,
    /// Velocity gain of damping mode (and e-stop), N·m·s/rad, all joints.
    pub damping_kd: f64,
    /// Initial joint positions in motor order (rad); the default is the G1's standing pose.
    pub initial_q: Vec<f64>,
    /// Initial pelvis height, m.
    pub initial_height: f64,
    /// Uniform noise (± rad) added to `initial_q` at every reset, drawn from `seed`.
    pub initial_q_noise: f64,
    /// Scales every geom's sliding friction.
    pub friction_scale: f64,
    /// Scales every body's mass.
    pub mass_scale: f64,
    pub push: Option<PushConfig>,
    /// Seed of the perturbations' random numbers.
    pub seed: u64,
    pub joints: BTreeMap<String, JointOverride>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            model: daji_msgs::assets::g1_scene(),
            mode: SimMode::Realtime,
            physics_dt: 0.005,
            decimation: 4,
            command_timeout_s: 0.1,
            wait_for_first_command: true,
            damping_kd: 2.0,
            initial_q: G1_STAND_Q.to_vec(),
            initial_height: 0.793,
            initial_q_noise: 0.0,
            friction_scale: 1.0,
            mass_scale: 1.0,
            push: None,
            seed: 0,
            joints: BTreeMap::new(),
        }
    }
}

impl SimConfig {
    /// Control period, ns.
    pub fn control_period_ns(&self) -> u64 {
        (self.physics_dt * self.decimation as f64 * 1e9).round() as u64
    }

    /// Checks values a type cannot: returns (key, what was expected and found).
    pub fn check(&self) -> Result<(), (String, String)> {
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    k.to_string(),
                    format!("expected a positive number, found {v}"),
                ))
            }
        };
        pos("physics_dt", self.physics_dt)?;
        pos("command_timeout_s", self.command_timeout_s)?;
        pos("friction_scale", self.friction_scale)?;
        pos("mass_scale", self.mass_scale)?;
        pos("initial_height", self.initial_height)?;
        if !(self.initial_q_noise.is_finite() && (0.0..=0.5).contains(&self.initial_q_noise)) {
            return Err((
                "initial_q_noise".into(),
                format!(
                    "expected 0 ≤ noise ≤ 0.5 rad, found {}",
                    self.initial_q_noise
                ),
            ));
        }
        if !(self.damping_kd.is_finite() && self.damping_kd >= 0.0) {
            return Err((
                "damping_kd".into(),
                format!("expected a number ≥ 0, found {}", self.damping_kd),
            ));
        }
        if self.decimation == 0 {
            return Err(("decimation".into(), "expected at least 1".into()));
        }
        if self.initial_q.len() != NUM_JOINTS {
            return Err((
                "initial_q".into(),
                format!(
                    "expected {NUM_JOINTS} joint positions in motor order, found {}",
                    self.initial_q.len()
                ),
            ));
        }
        if let Some(i) = self.initial_q.iter().position(|v| !v.is_finite()) {
            return Err((format!("initial_q[{i}]"), "expected a finite angle".into()));
        }
        if let Some(p) = &self.push {
            pos("push.interval_s", p.interval_s)?;
            if !(p.max_velocity.is_finite() && p.max_velocity >= 0.0) {
                return Err((
                    "push.max_velocity".into(),
                    format!("expected a number ≥ 0, found {}", p.max_velocity),
                ));
            }
        }
        for (name, o) in &self.joints {
            for (k, v) in [
                ("armature", o.armature),
                ("damping", o.damping),
                ("frictionloss", o.frictionloss),
                ("torque_limit", o.torque_limit),
            ] {
                if let Some(v) = v {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err((
                            format!("joints.{name}.{k}"),
                            format!("expected a number ≥ 0, found {v}"),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

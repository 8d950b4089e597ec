//! Loading and checking the G1 model: every joint daji commands must exist, be actuated by a
//! torque motor and have its position, velocity and torque sensors.

use std::path::{Path, PathBuf};

use daji_msgs::{JOINT_NAMES, NUM_JOINTS};
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::MjtObjBase;

use crate::config::SimConfig;

/// A model problem, naming the file and what is wrong in it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct ModelError {
    pub file: PathBuf,
    pub message: String,
}

/// Indices into the MuJoCo model for each motor (motor order = [`JOINT_NAMES`]).
#[derive(Debug, Clone)]
pub struct JointMap {
    pub qpos: [usize; NUM_JOINTS],
    pub qvel: [usize; NUM_JOINTS],
    pub actuator: [usize; NUM_JOINTS],
    /// (min, max) torque of each motor, N·m.
    pub torque_range: [(f64, f64); NUM_JOINTS],
    pub sensor_q: [usize; NUM_JOINTS],
    pub sensor_dq: [usize; NUM_JOINTS],
    pub sensor_tau: [usize; NUM_JOINTS],
    pub imu_quat: usize,
    pub imu_gyro: usize,
    pub imu_acc: usize,
    /// qpos / qvel address of the free base joint.
    pub base_qpos: usize,
    pub base_qvel: usize,
    pub pelvis_body: usize,
}

/// The loaded model with its joint map.
pub struct G1Model {
    pub model: MjModel,
    pub path: PathBuf,
    pub map: JointMap,
}

const SENS_JOINTPOS: i32 = 9;
const SENS_JOINTVEL: i32 = 10;
const SENS_JOINTACTFRC: i32 = 16;
const TRN_JOINT: i32 = 0;
const JNT_FREE: i32 = 0;

impl G1Model {
    /// Loads `cfg.model` (relative to `base_dir`), applies the config's physics step, joint
    /// overrides and mass/friction scaling, and checks the model against daji's G1 layout.
    pub fn load(cfg: &SimConfig, base_dir: &Path) -> Result<Self, ModelError> {
        let path = if cfg.model.is_absolute() {
            cfg.model.clone()
        } else {
            base_dir.join(&cfg.model)
        };
        let err = |message: String| ModelError {
            file: path.clone(),
            message,
        };
        if !path.is_file() {
            return Err(err(
                "model file not found (set params.model to a MuJoCo MJCF scene of the G1)".into(),
            ));
        }
        let mut model =
            MjModel::from_xml(&path).map_err(|e| err(format!("MuJoCo could not load it: {e}")))?;
        let map = Self::map(&model).map_err(err)?;
        Self::configure(&mut model, &map, cfg).map_err(err)?;
        Ok(Self { model, path, map })
    }

    fn map(model: &MjModel) -> Result<JointMap, String> {
        let m = model.ffi();
        if m.nu as usize != NUM_JOINTS {
            return Err(format!(
                "the model has {} actuators; daji's G1 needs {NUM_JOINTS}, one torque motor per joint ({} … {})",
                m.nu,
                JOINT_NAMES[0],
                JOINT_NAMES[NUM_JOINTS - 1]
            ));
        }
        let free = (0..m.njnt as usize).find(|&j| model.jnt_type()[j] as i32 == JNT_FREE);
        let Some(free) = free else {
            return Err("the model has no free joint for the floating base".into());
        };
        let pelvis_body = model.jnt_bodyid()[free] as usize;
        let mut map = JointMap {
            qpos: [0; NUM_JOINTS],
            qvel: [0; NUM_JOINTS],
            actuator: [0; NUM_JOINTS],
            torque_range: [(0.0, 0.0); NUM_JOINTS],
            sensor_q: [0; NUM_JOINTS],
            sensor_dq: [0; NUM_JOINTS],
            sensor_tau: [0; NUM_JOINTS],
            imu_quat: 0,
            imu_gyro: 0,
            imu_acc: 0,
            base_qpos: model.jnt_qposadr()[free] as usize,
            base_qvel: model.jnt_dofadr()[free] as usize,
            pelvis_body,
        };
        let sensor_of = |ty: i32, joint: usize| {
            (0..m.nsensor as usize)
                .find(|&s| {
                    model.sensor_type()[s] as i32 == ty && model.sensor_objid()[s] as usize == joint
                })
                .map(|s| model.sensor_adr()[s] as usize)
        };
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            let j = model
                .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
                .ok_or_else(|| format!("no joint named '{name}' (daji motor {i})"))?;
            map.qpos[i] = model.jnt_qposadr()[j] as usize;
            map.qvel[i] = model.jnt_dofadr()[j] as usize;
            let a = (0..m.nu as usize)
                .find(|&a| {
                    model.actuator_trntype()[a] as i32 == TRN_JOINT
                        && model.actuator_trnid()[a][0] as usize == j
                })
                .ok_or_else(|| format!("joint '{name}' has no actuator"))?;
            if model.actuator_gainprm()[a][0] != 1.0 || model.actuator_biasprm()[a][1] != 0.0 {
                return Err(format!(
                    "the actuator of joint '{name}' is not a torque motor (gain 1, no bias)"
                ));
            }
            map.actuator[i] = a;
            let r = model.actuator_ctrlrange()[a];
            map.torque_range[i] = if model.actuator_ctrllimited()[a] {
                (r[0], r[1])
            } else {
                (f64::NEG_INFINITY, f64::INFINITY)
            };
            map.sensor_q[i] = sensor_of(SENS_JOINTPOS, j)
                .ok_or_else(|| format!("joint '{name}' has no jointpos sensor"))?;
            map.sensor_dq[i] = sensor_of(SENS_JOINTVEL, j)
                .ok_or_else(|| format!("joint '{name}' has no jointvel sensor"))?;
            map.sensor_tau[i] = sensor_of(SENS_JOINTACTFRC, j)
                .ok_or_else(|| format!("joint '{name}' has no jointactuatorfrc sensor"))?;
        }
        let named = |n: &str, dim: usize| -> Result<usize, String> {
            let s = model
                .name_to_id(MjtObjBase::mjOBJ_SENSOR, n)
                .ok_or_else(|| format!("no sensor named '{n}' (the pelvis IMU)"))?;
            if model.sensor_dim()[s] as usize != dim {
                return Err(format!(
                    "sensor '{n}' has {} values, expected {dim}",
                    model.sensor_dim()[s]
                ));
            }
            Ok(model.sensor_adr()[s] as usize)
        };
        map.imu_quat = named("imu_quat", 4)?;
        map.imu_gyro = named("imu_gyro", 3)?;
        map.imu_acc = named("imu_acc", 3)?;
        Ok(map)
    }

    fn configure(model: &mut MjModel, map: &JointMap, cfg: &SimConfig) -> Result<(), String> {
        model.opt_mut().timestep = cfg.physics_dt;
        for (name, o) in &cfg.joints {
            let Some(i) = JOINT_NAMES.iter().position(|n| n == name) else {
                return Err(format!(
                    "params.joints names joint '{name}', which daji's G1 does not have (expected one of {})",
                    JOINT_NAMES.join(", ")
                ));
            };
            let d = map.qvel[i];
            if let Some(v) = o.armature {
                model.dof_armature_mut()[d] = v;
            }
            if let Some(v) = o.damping {
                model.dof_damping_mut()[d] = v;
            }
            if let Some(v) = o.frictionloss {
                model.dof_frictionloss_mut()[d] = v;
            }
            if let Some(v) = o.torque_limit {
                let a = map.actuator[i];
                model.actuator_ctrlrange_mut()[a] = [-v, v];
                model.actuator_ctrllimited_mut()[a] = true;
            }
        }
        if cfg.mass_scale != 1.0 {
            for b in 0..model.ffi().nbody as usize {
                model.body_mass_mut()[b] *= cfg.mass_scale;
                for k in 0..3 {
                    model.body_inertia_mut()[b][k] *= cfg.mass_scale;
                }
            }
        }
        if cfg.friction_scale != 1.0 {
            for g in 0..model.ffi().ngeom as usize {
                model.geom_friction_mut()[g][0] *= cfg.friction_scale;
            }
        }
        Ok(())
    }

    /// Torque ranges after overrides.
    pub fn torque_ranges(&self) -> [(f64, f64); NUM_JOINTS] {
        let mut r = self.map.torque_range;
        for (i, a) in self.map.actuator.iter().enumerate() {
            if self.model.actuator_ctrllimited()[*a] {
                let c = self.model.actuator_ctrlrange()[*a];
                r[i] = (c[0], c[1]);
            }
        }
        r
    }
}

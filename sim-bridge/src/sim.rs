//! The simulated robot: Unitree MotorCmd PD at every physics step, modes, sensing, resets and
//! perturbations. Deterministic: the same commands from the same reset give bit-identical states.

use daji_msgs::Rng;
use std::path::Path;
use std::sync::Arc;

use daji_msgs::{CommandLatch, JointCommand, Message, RobotState, StateSource, NUM_JOINTS};
use mujoco_rs::prelude::*;

use crate::config::SimConfig;
use crate::model::{G1Model, JointMap, ModelError};

pub use daji_msgs::AppliedMode;

pub struct G1Sim {
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    map: JointMap,
    torque_range: [(f64, f64); NUM_JOINTS],
    cfg: SimConfig,
    tick: u64,
    /// The command in force and what it means per motor (shared with the hardware bridge).
    latch: CommandLatch,
    rng: Rng,
    next_push_s: f64,
    /// Torques applied in the last physics step.
    applied_tau: [f64; NUM_JOINTS],
    /// When set, the torques of every physics step are appended (benchmarks, replay).
    torque_log: Option<Vec<[f64; NUM_JOINTS]>>,
}

impl G1Sim {
    /// Loads the model (relative paths against `base_dir`) and resets to the initial pose.
    pub fn new(cfg: &SimConfig, base_dir: &Path) -> Result<Self, ModelError> {
        let G1Model { model, path, map } = G1Model::load(cfg, base_dir)?;
        cfg.check().map_err(|(k, m)| ModelError {
            file: path.clone(),
            message: format!("params.{k}: {m}"),
        })?;
        let mut torque_range = map.torque_range;
        for (i, a) in map.actuator.iter().enumerate() {
            if model.actuator_ctrllimited()[*a] {
                let c = model.actuator_ctrlrange()[*a];
                torque_range[i] = (c[0], c[1]);
            }
        }
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let mut sim = Self {
            model,
            data,
            map,
            torque_range,
            cfg: cfg.clone(),
            tick: 0,
            latch: CommandLatch::new((cfg.command_timeout_s * 1e9) as u64, cfg.damping_kd),
            rng: Rng(cfg.seed),
            next_push_s: f64::INFINITY,
            applied_tau: [0.0; NUM_JOINTS],
            torque_log: None,
        };
        sim.reset();
        Ok(sim)
    }

    /// Back to the initial pose at time 0; forgets commands, e-stop and perturbation state.
    pub fn reset(&mut self) {
        self.data.reset();
        let b = self.map.base_qpos;
        {
            let q = self.data.qpos_mut();
            q[b..b + 3].copy_from_slice(&[0.0, 0.0, self.cfg.initial_height]);
            q[b + 3..b + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        }
        self.rng = Rng(self.cfg.seed);
        for i in 0..NUM_JOINTS {
            let a = self.map.qpos[i];
            let noise = if self.cfg.initial_q_noise > 0.0 {
                self.rng.symmetric() * self.cfg.initial_q_noise
            } else {
                0.0
            };
            self.data.qpos_mut()[a] = self.cfg.initial_q[i] + noise;
        }
        self.data.forward();
        self.tick = 0;
        self.latch.reset();
        self.next_push_s = self
            .cfg
            .push
            .as_ref()
            .map_or(f64::INFINITY, |p| p.interval_s);
        self.applied_tau = [0.0; NUM_JOINTS];
    }

    pub fn model(&self) -> &Arc<MjModel> {
        &self.model
    }
    pub fn data(&self) -> &MjData<Arc<MjModel>> {
        &self.data
    }
    pub fn map(&self) -> &JointMap {
        &self.map
    }
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }
    pub fn tick_count(&self) -> u64 {
        self.tick
    }
    /// Commands refused because they were not finite, had negative gains or an unknown mode.
    pub fn rejected_commands(&self) -> u64 {
        self.latch.rejected()
    }
    pub fn sim_time(&self) -> f64 {
        self.data.time()
    }
    pub fn pelvis_height(&self) -> f64 {
        self.data.qpos()[self.map.base_qpos + 2]
    }
    /// Torques applied in the last physics step, motor order.
    pub fn applied_torques(&self) -> &[f64; NUM_JOINTS] {
        &self.applied_tau
    }

    /// Advances one control tick (`decimation` physics steps). `cmd` is the command received for
    /// this tick, if any; `now_ns` is the clock the command timeout is measured on (wall time in
    /// realtime mode, simulation time in lockstep).
    pub fn tick(&mut self, cmd: Option<&JointCommand>, now_ns: u64) -> AppliedMode {
        let map = &self.map;
        let data = &self.data;
        let (mode, targets) = self.latch.update(cmd, now_ns, || {
            std::array::from_fn(|i| data.qpos()[map.qpos[i]])
        });

        for sub in 0..self.cfg.decimation {
            // Positions, velocities and their sensors for the current state. The previous tick
            // (or reset) ended with exactly this computation for the unchanged state: skip it.
            if sub > 0 {
                self.data.step1();
            }
            for (i, &(q_t, dq_t, kp, kd, ff)) in targets.iter().enumerate() {
                let q = self.data.qpos()[self.map.qpos[i]];
                let dq = self.data.qvel()[self.map.qvel[i]];
                let (lo, hi) = self.torque_range[i];
                let mut tau = (kp * (q_t - q) + kd * (dq_t - dq) + ff).clamp(lo, hi);
                if !tau.is_finite() {
                    tau = 0.0;
                }
                self.applied_tau[i] = tau;
                self.data.ctrl_mut()[self.map.actuator[i]] = tau;
            }
            if let Some(log) = self.torque_log.as_mut() {
                log.push(self.applied_tau);
            }
            // Actuation, acceleration (and acceleration-stage sensors), integration.
            self.data.step2();
        }
        self.tick += 1;

        if self.data.time() + 1e-9 >= self.next_push_s {
            let v = self.cfg.push.as_ref().map_or(0.0, |p| p.max_velocity);
            let b = self.map.base_qvel;
            let (kx, ky) = (self.rng.symmetric() * v, self.rng.symmetric() * v);
            self.data.qvel_mut()[b] += kx;
            self.data.qvel_mut()[b + 1] += ky;
            self.next_push_s += self
                .cfg
                .push
                .as_ref()
                .map_or(f64::INFINITY, |p| p.interval_s);
        }
        // Position and velocity sensors of the state the next tick starts from.
        self.data.step1();
        mode
    }

    /// Starts (or stops, returning it) logging the torques of every physics step.
    pub fn log_torques(&mut self, on: bool) -> Option<Vec<[f64; NUM_JOINTS]>> {
        if on {
            self.torque_log.get_or_insert_with(Vec::new);
            None
        } else {
            self.torque_log.take()
        }
    }

    /// One plain `mj_step` with the given motor torques: no PD, no modes, no sensing work
    /// beyond MuJoCo's own. The baseline of `daji bench sim`, and a way to replay a torque log.
    pub fn step_raw(&mut self, torques: &[f64; NUM_JOINTS]) {
        for (i, &t) in torques.iter().enumerate() {
            self.data.ctrl_mut()[self.map.actuator[i]] = t;
        }
        self.data.step();
    }

    /// The measurement a hardware driver would report now (header left for the publisher).
    pub fn state(&self) -> RobotState {
        let s = self.data.sensordata();
        let mut st = RobotState::zeroed();
        st.robot_time_ns = (self.data.time() * 1e9).round() as u64;
        st.tick = self.tick;
        st.source = StateSource::Simulation as u32;
        for i in 0..NUM_JOINTS {
            st.joints.q[i] = s[self.map.sensor_q[i]] as f32;
            st.joints.dq[i] = s[self.map.sensor_dq[i]] as f32;
            st.joints.tau[i] = s[self.map.sensor_tau[i]] as f32;
        }
        for k in 0..4 {
            st.imu.quat_wxyz[k] = s[self.map.imu_quat + k] as f32;
        }
        for k in 0..3 {
            st.imu.gyro[k] = s[self.map.imu_gyro + k] as f32;
            st.imu.acc[k] = s[self.map.imu_acc + k] as f32;
        }
        let (q, v) = (self.data.qpos(), self.data.qvel());
        let (b, bv) = (self.map.base_qpos, self.map.base_qvel);
        let p = &mut st.privileged;
        p.valid = 1;
        for k in 0..3 {
            p.base_pos[k] = q[b + k] as f32;
            p.base_lin_vel[k] = v[bv + k] as f32;
            p.base_ang_vel[k] = v[bv + 3 + k] as f32;
        }
        for k in 0..4 {
            p.base_quat_wxyz[k] = q[b + 3 + k] as f32;
        }
        st
    }
}

/// Body positions of the G1 for given joint angles with the pelvis at the origin, unrotated:
/// the "local" frame of the paper's MPJPE.
pub struct LocalBodies {
    data: MjData<Arc<MjModel>>,
    map: JointMap,
}

impl LocalBodies {
    pub fn new(model: Arc<MjModel>, map: JointMap) -> Self {
        Self {
            data: MjData::new(model),
            map,
        }
    }

    /// Index of body `name` in what [`Self::positions`] returns.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.data
            .model()
            .name_to_id(mujoco_rs::wrappers::mj_model::MjtObjBase::mjOBJ_BODY, name)
            .filter(|&id| id >= 1)
            .map(|id| id - 1)
    }

    /// Positions (m) of every body but the world, pelvis-relative, for joint angles `q`.
    pub fn positions(&mut self, q: &[f32; NUM_JOINTS], out: &mut Vec<[f64; 3]>) {
        let b = self.map.base_qpos;
        {
            let qp = self.data.qpos_mut();
            qp[b..b + 3].copy_from_slice(&[0.0; 3]);
            qp[b + 3..b + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            for i in 0..NUM_JOINTS {
                qp[self.map.qpos[i]] = q[i] as f64;
            }
        }
        self.data.kinematics();
        out.clear();
        out.extend(self.data.xpos().iter().skip(1).copied());
    }

    /// Joint torques (motor order, N·m) that hold pose `q` still against gravity with the
    /// pelvis upright: MuJoCo's bias force at zero velocity. Scripted arm targets add τ/kp to
    /// their PD targets so the arms reach the pose instead of sagging under their weight.
    pub fn gravity_torques(&mut self, q: &[f32; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
        let b = self.map.base_qpos;
        {
            let qp = self.data.qpos_mut();
            qp[b..b + 3].copy_from_slice(&[0.0, 0.0, 0.8]);
            qp[b + 3..b + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
            for i in 0..NUM_JOINTS {
                qp[self.map.qpos[i]] = q[i] as f64;
            }
        }
        self.data.qvel_mut().iter_mut().for_each(|v| *v = 0.0);
        self.data.forward();
        let bias = self.data.qfrc_bias();
        std::array::from_fn(|i| bias[self.map.qvel[i]])
    }

    /// Mean distance (m) between corresponding bodies of two poses.
    pub fn mpjpe(&mut self, a: &[f32; NUM_JOINTS], b: &[f32; NUM_JOINTS]) -> f64 {
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        self.positions(a, &mut pa);
        self.positions(b, &mut pb);
        let n = pa.len().max(1) as f64;
        pa.iter()
            .zip(&pb)
            .map(|(x, y)| {
                ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
            })
            .sum::<f64>()
            / n
    }
}

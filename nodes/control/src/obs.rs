//! Observation and action primitives shared by every controller (ONNX teachers now, DAJI-Act
//! next): one implementation of each term, so deployment, tests and evaluation agree.

use daji_msgs::{JointCommand, MotorCommand, RobotState, NUM_JOINTS};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Gravity direction in the pelvis frame: R(q)ᵀ · (0, 0, −1), from the IMU quaternion (w, x, y, z).
pub fn projected_gravity(quat_wxyz: [f32; 4]) -> [f32; 3] {
    let [w, x, y, z] = quat_wxyz.map(|v| v as f64);
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let g = q.inverse_transform_vector(&Vector3::new(0.0, 0.0, -1.0));
    [g.x as f32, g.y as f32, g.z as f32]
}

/// Yaw of a (w, x, y, z) quaternion, rad.
pub fn yaw(quat_wxyz: [f32; 4]) -> f64 {
    let [w, x, y, z] = quat_wxyz.map(|v| v as f64);
    yaw_of(UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
}

/// Yaw (Z of the roll-pitch-yaw decomposition) of a rotation, rad.
pub fn yaw_of(q: UnitQuaternion<f64>) -> f64 {
    q.euler_angles().2
}

/// A two-foot gait clock: phases advance 2π per period, are pinned to `stand` while the
/// command is (near) zero, and restart from `initial` when motion resumes.
#[derive(Debug, Clone)]
pub struct GaitPhase {
    pub phase: [f64; 2],
    initial: [f64; 2],
    stand: [f64; 2],
    dphi: f64,
    standing: bool,
    threshold: f64,
}

impl GaitPhase {
    pub fn new(
        period_s: f64,
        control_dt: f64,
        initial: [f64; 2],
        stand: [f64; 2],
        threshold: f64,
    ) -> Self {
        Self {
            phase: initial,
            initial,
            stand,
            dphi: 2.0 * std::f64::consts::PI * control_dt / period_s,
            standing: false,
            threshold,
        }
    }

    /// One control tick with the current command (vx, vy, yaw rate).
    pub fn advance(&mut self, cmd: [f64; 3]) {
        let pi = std::f64::consts::PI;
        for p in &mut self.phase {
            *p = (*p + self.dphi + pi).rem_euclid(2.0 * pi) - pi;
        }
        let lin = (cmd[0] * cmd[0] + cmd[1] * cmd[1]).sqrt();
        if lin < self.threshold && cmd[2].abs() < self.threshold {
            self.phase = self.stand;
            self.standing = true;
        } else if self.standing {
            self.phase = self.initial;
            self.standing = false;
        }
    }
}

/// Turns a policy's raw action into joint targets: clip, scale, add the default pose.
pub fn action_to_targets(
    raw: &[f32],
    clip: f32,
    scale: &[f32; NUM_JOINTS],
    default_q: &[f32; NUM_JOINTS],
) -> [f32; NUM_JOINTS] {
    std::array::from_fn(|i| default_q[i] + scale[i] * raw[i].clamp(-clip, clip))
}

/// A position command for `state` with fixed gains; a non-finite target falls back to the
/// measured position (the motors then only damp), so nothing non-finite reaches a motor.
pub fn position_command(
    state: &RobotState,
    q: &[f32; NUM_JOINTS],
    kp: &[f32; NUM_JOINTS],
    kd: &[f32; NUM_JOINTS],
) -> JointCommand {
    let mut c: JointCommand = daji_msgs::Message::zeroed();
    c.state_tick = state.tick;
    for i in 0..NUM_JOINTS {
        let (target, kp_i) = if q[i].is_finite() {
            (q[i], kp[i])
        } else {
            (state.joints.q[i], 0.0)
        };
        c.motors[i] = MotorCommand {
            q: target,
            dq: 0.0,
            kp: kp_i,
            kd: kd[i],
            tau: 0.0,
        };
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_in_the_pelvis_frame() {
        let g = projected_gravity([1.0, 0.0, 0.0, 0.0]);
        assert_eq!(g, [0.0, 0.0, -1.0]);
        // Pitched forward 90° about y: gravity points along −x... of the world, +x of the body.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let g = projected_gravity([h, 0.0, h, 0.0]);
        assert!((g[0] - 1.0).abs() < 1e-6 && g[2].abs() < 1e-6, "{g:?}");
    }

    #[test]
    fn gait_phase_pins_while_standing_and_restarts() {
        let pi = std::f64::consts::PI;
        let mut g = GaitPhase::new(1.0, 0.02, [0.0, pi], [pi, pi], 0.01);
        g.advance([0.5, 0.0, 0.0]);
        assert!((g.phase[0] - 2.0 * pi / 50.0).abs() < 1e-12);
        assert!(
            (g.phase[1] - (-pi + 2.0 * pi / 50.0)).abs() < 1e-9,
            "wrapped to [-π, π): {:?}",
            g.phase
        );
        g.advance([0.0, 0.0, 0.0]);
        assert_eq!(g.phase, [pi, pi]);
        g.advance([0.0, 0.0, 0.3]);
        assert_eq!(g.phase, [0.0, pi], "motion resumes from the initial phase");
    }

    #[test]
    fn targets_are_clipped_scaled_and_offset() {
        let mut raw = [0.0f32; NUM_JOINTS];
        raw[0] = 1.0;
        raw[1] = 1000.0;
        let t = action_to_targets(&raw, 100.0, &[0.25; NUM_JOINTS], &[0.1; NUM_JOINTS]);
        assert!((t[0] - 0.35).abs() < 1e-6);
        assert!((t[1] - 25.1).abs() < 1e-4);
        assert_eq!(t[2], 0.1);
    }

    #[test]
    fn non_finite_targets_never_reach_the_motors() {
        let s: RobotState = daji_msgs::Message::zeroed();
        let mut q = [0.2f32; NUM_JOINTS];
        q[4] = f32::NAN;
        let c = position_command(&s, &q, &[40.0; NUM_JOINTS], &[1.0; NUM_JOINTS]);
        assert!(c.is_valid());
        assert_eq!((c.motors[4].q, c.motors[4].kp), (0.0, 0.0));
        assert_eq!(c.motors[5].q, 0.2);
    }
}

/// History offsets (control ticks back) of DAJI-Act's proprioceptive observation.
pub const ACT_HISTORY_OFFSETS: [usize; 9] = [0, 1, 2, 3, 4, 8, 12, 16, 20];
/// Previous actions in DAJI-Act's observation.
pub const ACT_PREV_ACTIONS: usize = 8;
/// Size of DAJI-Act's deployment observation (paper Table "Deployment proprioceptive/state
/// observation"): 27 + 27 + 261 + 261 + 232 + 1 + 3.
pub const ACT_OBS_DIM: usize = 812;

const FRAME: usize = 3 + 3 + 2 * NUM_JOINTS;
const RING: usize = 21;

/// Per-block scales of the DAJI-Act observation (from the model's manifest).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActObsScales {
    pub ang_vel: f32,
    pub gravity: f32,
    /// Joint positions enter relative to the default pose, times this.
    pub joint_pos: f32,
    pub joint_vel: f32,
    pub action: f32,
}

impl Default for ActObsScales {
    fn default() -> Self {
        Self {
            ang_vel: 1.0,
            gravity: 1.0,
            joint_pos: 1.0,
            joint_vel: 1.0,
            action: 1.0,
        }
    }
}

/// DAJI-Act's 812-D deployment observation, built from the stream of robot states and the
/// actions the policy took. Blocks, in order:
/// - root angular velocity (IMU gyro, 3) at each of [`ACT_HISTORY_OFFSETS`] (27);
/// - projected gravity (3) at each offset (27);
/// - joint positions − default (29) at each offset (261);
/// - joint velocities (29) at each offset (261);
/// - previous actions a_{t−1} … a_{t−8} (232);
/// - boot indicator: 1 until 20 ticks of history exist, then 0 (1);
/// - compliance flags (raw, threshold-scaled, stiffness-scaled), given by the caller (3).
///
/// Offsets reaching before the first state repeat the first state; missing actions are zero.
/// Everything lives in fixed arrays: pushing and building never allocate.
#[derive(Debug, Clone)]
pub struct ActObservation {
    frames: [[f32; FRAME]; RING],
    actions: [[f32; NUM_JOINTS]; ACT_PREV_ACTIONS],
    seen: usize,
    actions_seen: usize,
    default_q: [f32; NUM_JOINTS],
    scales: ActObsScales,
}

impl ActObservation {
    pub fn new(default_q: [f32; NUM_JOINTS], scales: ActObsScales) -> Self {
        Self {
            frames: [[0.0; FRAME]; RING],
            actions: [[0.0; NUM_JOINTS]; ACT_PREV_ACTIONS],
            seen: 0,
            actions_seen: 0,
            default_q,
            scales,
        }
    }

    /// Forgets all history (a new episode).
    pub fn reset(&mut self) {
        self.seen = 0;
        self.actions_seen = 0;
        self.actions = [[0.0; NUM_JOINTS]; ACT_PREV_ACTIONS];
    }

    /// Adds the newest state (once per control tick, before [`Self::build`]).
    pub fn push_state(&mut self, state: &RobotState) {
        let f = &mut self.frames[self.seen % RING];
        f[0..3].copy_from_slice(&state.imu.gyro);
        f[3..6].copy_from_slice(&projected_gravity(state.imu.quat_wxyz));
        f[6..6 + NUM_JOINTS].copy_from_slice(&state.joints.q);
        f[6 + NUM_JOINTS..].copy_from_slice(&state.joints.dq);
        self.seen += 1;
    }

    /// Records the action the policy produced this tick (after [`Self::build`]).
    pub fn push_action(&mut self, action: &[f32; NUM_JOINTS]) {
        self.actions.rotate_right(1);
        self.actions[0] = *action;
        self.actions_seen += 1;
    }

    /// Replaces the newest recorded action: the action actually executed this tick was
    /// another one (teacher-driven ticks of distillation).
    pub fn replace_newest_action(&mut self, action: &[f32; NUM_JOINTS]) {
        self.actions[0] = *action;
    }

    /// The frame `offset` ticks before the newest (clamped to the first one).
    fn frame(&self, offset: usize) -> &[f32; FRAME] {
        let back = offset.min(self.seen - 1);
        &self.frames[(self.seen - 1 - back) % RING]
    }

    /// Writes the observation. Panics if no state was pushed yet.
    pub fn build(&self, compliance: [f32; 3], out: &mut [f32; ACT_OBS_DIM]) {
        assert!(self.seen > 0, "ActObservation::build before any state");
        let s = self.scales;
        let mut k = 0;
        let mut put = |v: f32| {
            out[k] = v;
            k += 1;
        };
        for &o in &ACT_HISTORY_OFFSETS {
            self.frame(o)[0..3].iter().for_each(|&v| put(v * s.ang_vel));
        }
        for &o in &ACT_HISTORY_OFFSETS {
            self.frame(o)[3..6].iter().for_each(|&v| put(v * s.gravity));
        }
        for &o in &ACT_HISTORY_OFFSETS {
            let f = self.frame(o);
            (0..NUM_JOINTS).for_each(|i| put((f[6 + i] - self.default_q[i]) * s.joint_pos));
        }
        for &o in &ACT_HISTORY_OFFSETS {
            self.frame(o)[6 + NUM_JOINTS..]
                .iter()
                .for_each(|&v| put(v * s.joint_vel));
        }
        for a in &self.actions {
            a.iter().for_each(|&v| put(v * s.action));
        }
        put(if self.seen <= 20 { 1.0 } else { 0.0 });
        compliance.iter().for_each(|&v| put(v));
        debug_assert_eq!(k, ACT_OBS_DIM);
    }
}

#[cfg(test)]
mod act_obs_tests {
    use super::*;

    /// State k of a scripted sequence: gyro (k, −k, 0.5), upright or pitched 90°, q = default + 0.01·k·(i+1), dq = k + i.
    fn state(k: usize, pitched: bool, default_q: &[f32; NUM_JOINTS]) -> RobotState {
        let mut s: RobotState = daji_msgs::Message::zeroed();
        s.tick = k as u64;
        s.imu.gyro = [k as f32, -(k as f32), 0.5];
        let h = std::f32::consts::FRAC_1_SQRT_2;
        s.imu.quat_wxyz = if pitched {
            [h, 0.0, h, 0.0]
        } else {
            [1.0, 0.0, 0.0, 0.0]
        };
        s.joints.q = std::array::from_fn(|i| default_q[i] + 0.01 * k as f32 * (i + 1) as f32);
        s.joints.dq = std::array::from_fn(|i| k as f32 + i as f32);
        s
    }

    #[test]
    fn history_offsets_actions_boot_and_gravity_match_hand_computed_values() {
        let default_q: [f32; NUM_JOINTS] = std::array::from_fn(|i| 0.1 * i as f32);
        let scales = ActObsScales {
            ang_vel: 0.25,
            gravity: 1.0,
            joint_pos: 1.0,
            joint_vel: 0.05,
            action: 1.0,
        };
        let mut b = ActObservation::new(default_q, scales);
        let mut out = [0.0f32; ACT_OBS_DIM];
        for k in 0..30 {
            b.push_state(&state(k, k == 25, &default_q));
            b.build([1.0, 0.5, 0.25], &mut out);
            b.push_action(&[k as f32; NUM_JOINTS]);
        }
        // After states 0..29 (newest 29) and actions 0..29 (the last one, 29, after the build).
        // Angular velocity block: offset o → state 29 − o, gyro x = (29 − o) · 0.25.
        for (j, &o) in ACT_HISTORY_OFFSETS.iter().enumerate() {
            assert_eq!(
                out[3 * j],
                (29 - o) as f32 * 0.25,
                "ang vel x at offset {o}"
            );
            assert_eq!(out[3 * j + 1], -((29 - o) as f32) * 0.25);
            assert_eq!(out[3 * j + 2], 0.125);
        }
        // Gravity block: upright gives (0, 0, −1); state 25 (offset 4) was pitched 90° about y → (1, 0, 0).
        let g = 27;
        assert_eq!(&out[g..g + 3], &[0.0, 0.0, -1.0]);
        let g4 = g + 3 * 4;
        assert!(
            (out[g4] - 1.0).abs() < 1e-6 && out[g4 + 2].abs() < 1e-6,
            "{:?}",
            &out[g4..g4 + 3]
        );
        // Joint positions relative to default: offset 8 → state 21, joint 5 → 0.01·21·6.
        let jp = 54 + 5 * NUM_JOINTS + 5;
        assert!((out[jp] - 0.01 * 21.0 * 6.0).abs() < 1e-5, "{}", out[jp]);
        // Joint velocities × 0.05: offset 20 → state 9, joint 3 → (9 + 3) · 0.05.
        let jv = 54 + 261 + 8 * NUM_JOINTS + 3;
        assert!((out[jv] - 0.6).abs() < 1e-6, "{}", out[jv]);
        // Previous actions at the last build: a_{t−1} = 28, …, a_{t−8} = 21.
        let pa = 54 + 522;
        for h in 0..ACT_PREV_ACTIONS {
            assert_eq!(
                out[pa + h * NUM_JOINTS],
                (28 - h) as f32,
                "previous action {h}"
            );
        }
        // Boot indicator off after 20 ticks; compliance passed through.
        assert_eq!(&out[808..812], &[0.0, 1.0, 0.5, 0.25]);
    }

    #[test]
    fn early_history_repeats_the_first_state_and_boot_is_on() {
        let default_q = [0.0f32; NUM_JOINTS];
        let mut b = ActObservation::new(default_q, ActObsScales::default());
        let mut out = [9.0f32; ACT_OBS_DIM];
        b.push_state(&state(3, false, &default_q));
        b.push_state(&state(4, false, &default_q));
        b.build([0.0; 3], &mut out);
        // Offsets 0 → state 4; 1, 2, … 20 → state 3 (the first one).
        assert_eq!(out[0], 4.0);
        for j in 1..9 {
            assert_eq!(out[3 * j], 3.0, "offset index {j}");
        }
        // No action yet: zeros. Boot on.
        assert!(out[576..808].iter().all(|&v| v == 0.0));
        assert_eq!(out[808], 1.0);
        b.reset();
        b.push_state(&state(7, false, &default_q));
        b.build([0.0; 3], &mut out);
        assert!(
            (0..9).all(|j| out[3 * j] == 7.0),
            "reset forgets the history"
        );
    }
}

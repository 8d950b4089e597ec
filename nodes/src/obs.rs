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

//! The last stage before the motors: every DAJI-Act target passes through here.
//!
//! - clamp to the URDF position limits, narrowed by a margin or widened by an overshoot (a PD
//!   target may have to pass a limit to hold a joint near it against gravity);
//! - rate limit: a target moves at most `max_step` rad per tick from the previous target
//!   (from the measured position for the first one), so neither a bad latent nor a jump
//!   between behaviours can slam a joint;
//! - anything non-finite is replaced by the previous target.
//!
//! Damping and e-stop commands are built here too, so the exact fallback commands exist once.

use daji_msgs::{CommandMode, JointCommand, Message, MotorCommand, RobotState, NUM_JOINTS};

#[derive(Debug, Clone)]
pub struct SafetyLayer {
    lower: [f32; NUM_JOINTS],
    upper: [f32; NUM_JOINTS],
    max_step: f32,
    last: Option<[f32; NUM_JOINTS]>,
    /// Ticks on which clamping or rate limiting changed a target (telemetry).
    pub interventions: u64,
}

impl SafetyLayer {
    /// `limits` from the URDF; `margin` rad kept inside them (negative: allowed past them);
    /// `max_step` rad per tick.
    pub fn new(limits: &[(f32, f32); NUM_JOINTS], margin: f32, max_step: f32) -> Self {
        Self {
            lower: std::array::from_fn(|i| limits[i].0 + margin),
            upper: std::array::from_fn(|i| limits[i].1 - margin),
            max_step,
            last: None,
            interventions: 0,
        }
    }

    /// Forget the previous target (after damping or a reset the robot is elsewhere).
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Continues from `targets` as the last command sent (replaying a recording that starts
    /// mid-run).
    pub fn resume_from(&mut self, targets: &[f32; NUM_JOINTS]) {
        self.last = Some(*targets);
    }

    pub fn limits(&self) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS]) {
        (self.lower, self.upper)
    }

    pub fn max_step(&self) -> f32 {
        self.max_step
    }

    /// The target that may be sent for `wanted`, given the measured positions.
    pub fn apply(
        &mut self,
        wanted: &[f32; NUM_JOINTS],
        measured: &[f32; NUM_JOINTS],
    ) -> [f32; NUM_JOINTS] {
        let mut changed = false;
        let prev: [f32; NUM_JOINTS] = self.last.unwrap_or(std::array::from_fn(|i| {
            let m = measured[i];
            if m.is_finite() {
                m.clamp(self.lower[i], self.upper[i])
            } else {
                0.5 * (self.lower[i] + self.upper[i])
            }
        }));
        let out: [f32; NUM_JOINTS] = std::array::from_fn(|i| {
            let mut q = wanted[i];
            if !q.is_finite() {
                changed = true;
                q = prev[i];
            }
            let lim = q.clamp(self.lower[i], self.upper[i]);
            let step = lim.clamp(prev[i] - self.max_step, prev[i] + self.max_step);
            if step != wanted[i] {
                changed = true;
            }
            step
        });
        if changed {
            self.interventions += 1;
        }
        self.last = Some(out);
        out
    }
}

/// Position command with the given gains for `state`'s tick.
pub fn position(
    state_tick: u64,
    q: &[f32; NUM_JOINTS],
    kp: &[f32; NUM_JOINTS],
    kd: &[f32; NUM_JOINTS],
) -> JointCommand {
    let mut c = JointCommand::zeroed();
    c.state_tick = state_tick;
    c.mode = CommandMode::Normal as u32;
    for i in 0..NUM_JOINTS {
        c.motors[i] = MotorCommand {
            q: q[i],
            dq: 0.0,
            kp: kp[i],
            kd: kd[i],
            tau: 0.0,
        };
    }
    c
}

/// Damping (kp = 0, only `kd`), the fallback for a stale or broken state.
pub fn damping(state_tick: u64, kd: f32) -> JointCommand {
    let mut c = JointCommand::zeroed();
    c.state_tick = state_tick;
    c.mode = CommandMode::Damping as u32;
    for m in &mut c.motors {
        m.kd = kd;
    }
    c
}

/// E-stop: the robot latches damping until restarted.
pub fn estop(state_tick: u64, kd: f32) -> JointCommand {
    let mut c = damping(state_tick, kd);
    c.mode = CommandMode::EStop as u32;
    c
}

/// A state the policy may use: everything it reads is finite.
pub fn state_is_finite(s: &RobotState) -> bool {
    s.joints.q.iter().chain(&s.joints.dq).all(|v| v.is_finite())
        && s.imu
            .quat_wxyz
            .iter()
            .chain(&s.imu.gyro)
            .all(|v| v.is_finite())
        && s.imu.quat_wxyz.iter().map(|v| v * v).sum::<f32>() > 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_are_clamped_then_rate_limited_and_nan_is_replaced() {
        let limits = [(-1.0f32, 1.0f32); NUM_JOINTS];
        let mut s = SafetyLayer::new(&limits, 0.1, 0.05);
        let measured = [0.0f32; NUM_JOINTS];
        let mut want = [0.0f32; NUM_JOINTS];
        want[0] = 5.0; // far outside: clamp to 0.9, then one step of 0.05 from 0
        want[1] = -0.02; // inside and within the step
        want[2] = f32::NAN;
        let out = s.apply(&want, &measured);
        assert_eq!(out[0], 0.05);
        assert_eq!(out[1], -0.02);
        assert_eq!(out[2], 0.0, "NaN → previous (measured) target");
        assert_eq!(s.interventions, 1);
        // Keeps stepping towards the clamped limit and stops there.
        let mut last = out;
        for _ in 0..40 {
            last = s.apply(&want, &measured);
        }
        assert!((last[0] - 0.9).abs() < 1e-6, "{}", last[0]);
        // A measured position outside the limits starts from the limit.
        let mut s = SafetyLayer::new(&limits, 0.0, 0.05);
        let mut m = [0.0f32; NUM_JOINTS];
        m[3] = 3.0;
        assert_eq!(s.apply(&[1.0; NUM_JOINTS], &m)[3], 1.0);
    }

    #[test]
    fn a_negative_margin_lets_targets_pass_the_limits_by_that_much() {
        let limits = [(-1.0f32, 1.0f32); NUM_JOINTS];
        let mut s = SafetyLayer::new(&limits, -0.3, 10.0);
        let mut want = [0.0f32; NUM_JOINTS];
        want[0] = 1.2; // within the overshoot: sent as asked
        want[1] = -1.5; // beyond it: to the widened band
        let out = s.apply(&want, &[0.0; NUM_JOINTS]);
        assert_eq!((out[0], out[1]), (1.2, -1.3));
        assert_eq!(s.limits().1[0], 1.3);
    }

    #[test]
    fn fallback_commands() {
        let d = damping(7, 2.0);
        assert_eq!(
            (d.state_tick, d.mode(), d.motors[5].kp, d.motors[5].kd),
            (7, Some(CommandMode::Damping), 0.0, 2.0)
        );
        assert_eq!(estop(7, 2.0).mode(), Some(CommandMode::EStop));
        let mut st = RobotState::zeroed();
        assert!(!state_is_finite(&st), "a zero quaternion is not a state");
        st.imu.quat_wxyz = [1.0, 0.0, 0.0, 0.0];
        assert!(state_is_finite(&st));
        st.joints.dq[4] = f32::NAN;
        assert!(!state_is_finite(&st));
    }
}

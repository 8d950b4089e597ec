//! Hardware mode: a real G1 on Unitree's DDS topics instead of the simulator.
//!
//! `/lowstate` (CRC checked) becomes `RobotState` on iceoryx2; `JointCommand`s become `/lowcmd`
//! with `mode_machine` echoed from the last LowState. The bridge owns the start-up and shutdown
//! sequence, so a policy never takes a robot that has not reached its default pose:
//! 1. wait for a LowState with a valid CRC (nothing is sent before);
//! 2. ramp from the measured pose to the default pose over `ramp_s` and hold it for `settle_s`
//!    (the posture law of the `posture` node), ignoring the policy;
//! 3. forward the policy's commands through the shared [`CommandLatch`] (damping when they stop);
//! 4. on shutdown, e-stop or a stale LowState: damping.

use daji_msgs::unitree::{lowcmd_from_targets, LowCmd, LowState};
use daji_msgs::{AppliedMode, CommandLatch, JointCommand, RobotState, NUM_JOINTS};
use serde::Deserialize;

use daji_control::posture::{posture_command, PostureParams};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HardwareParams {
    /// Seconds to ramp from the measured pose to `posture.target_q`.
    pub ramp_s: f64,
    /// Seconds to hold the default pose before the policy takes over.
    pub settle_s: f64,
    /// Default pose and its gains (motor order); defaults are the G1 standing pose.
    pub posture: PostureParams,
    /// A policy command older than this is replaced by damping.
    pub command_timeout_ms: f64,
    /// Damping gain for stop, timeout and exit.
    pub damping_kd: f64,
    /// Seconds of damping commands sent on shutdown.
    pub exit_damping_s: f64,
    /// Control rate of the bridge's own commands (ramp, damping), Hz.
    pub control_hz: f64,
}

impl Default for HardwareParams {
    fn default() -> Self {
        Self {
            ramp_s: 3.0,
            settle_s: 1.0,
            posture: PostureParams::default(),
            command_timeout_ms: 100.0,
            damping_kd: 2.0,
            exit_damping_s: 0.5,
            control_hz: 50.0,
        }
    }
}

impl HardwareParams {
    pub fn check(&self) -> Result<(), (String, String)> {
        for (k, v, lo) in [
            ("ramp_s", self.ramp_s, 0.0),
            ("settle_s", self.settle_s, 0.0),
            ("command_timeout_ms", self.command_timeout_ms, 1.0),
            ("damping_kd", self.damping_kd, 0.0),
            ("exit_damping_s", self.exit_damping_s, 0.0),
            ("control_hz", self.control_hz, 1.0),
        ] {
            if !(v.is_finite() && v >= lo) {
                return Err((k.into(), format!("expected a number ≥ {lo}, found {v}")));
            }
        }
        self.posture
            .check()
            .map_err(|(k, m)| (format!("posture.{k}"), m))
    }
}

/// Where the start-up sequence is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    WaitingForState,
    /// Ramping / settling since this robot time, from this pose.
    Ramp {
        start_ns: u64,
    },
    Policy,
}

/// The hardware side of the bridge (runs in the outbound thread).
pub struct Hardware {
    pub p: HardwareParams,
    pub phase: Phase,
    start_q: [f32; NUM_JOINTS],
    latch: CommandLatch,
    last_state: Option<RobotState>,
    last_own_cmd_ns: u64,
    pub mode_machine: u8,
    pub sent: u64,
}

impl Hardware {
    pub fn new(p: HardwareParams) -> Self {
        let latch = CommandLatch::new((p.command_timeout_ms * 1e6) as u64, p.damping_kd);
        Self {
            p,
            phase: Phase::WaitingForState,
            start_q: [0.0; NUM_JOINTS],
            latch,
            last_state: None,
            last_own_cmd_ns: 0,
            mode_machine: 0,
            sent: 0,
        }
    }

    fn lowcmd(&mut self, targets: &[daji_msgs::MotorTarget; NUM_JOINTS]) -> LowCmd {
        self.sent += 1;
        lowcmd_from_targets(targets, 0, self.mode_machine)
    }

    /// A robot state from LowState (robot clock = host clock since the first state). Returns
    /// the command the bridge itself must send now: ramp, or damping when the policy is silent.
    pub fn on_state(&mut self, st: &RobotState, now_ns: u64) -> Option<LowCmd> {
        self.last_state = Some(*st);
        let t = st.robot_time_ns;
        if self.phase == Phase::WaitingForState {
            self.start_q = st.joints.q;
            self.phase = Phase::Ramp { start_ns: t };
            log::info!(
                "hardware: first LowState; ramping to the default pose over {:.1} s",
                self.p.ramp_s
            );
        }
        let period = (1e9 / self.p.control_hz) as u64;
        if t.saturating_sub(self.last_own_cmd_ns) < period && self.last_own_cmd_ns != 0 {
            return None;
        }
        match self.phase {
            Phase::Ramp { start_ns } => {
                self.last_own_cmd_ns = t.max(1);
                if self.latch.estop_latched() {
                    return Some(self.damping());
                }
                if t.saturating_sub(start_ns) as f64 / 1e9 >= self.p.ramp_s + self.p.settle_s {
                    self.phase = Phase::Policy;
                    log::info!("hardware: default pose reached; the policy takes over");
                }
                let c = posture_command(&self.p.posture, &self.start_q, start_ns, st);
                let targets = c.motors.map(|m| {
                    (
                        m.q as f64,
                        m.dq as f64,
                        m.kp as f64,
                        m.kd as f64,
                        m.tau as f64,
                    )
                });
                Some(self.lowcmd(&targets))
            }
            Phase::Policy => {
                let (mode, targets) = self.latch.update(None, now_ns, || measured(st));
                if matches!(mode, AppliedMode::NoCommand | AppliedMode::EStop) {
                    self.last_own_cmd_ns = t.max(1);
                    Some(self.lowcmd(&targets))
                } else {
                    None
                }
            }
            Phase::WaitingForState => None,
        }
    }

    /// A policy command: forwarded (resolved) once the policy has the robot.
    pub fn on_command(&mut self, c: &JointCommand, now_ns: u64) -> Option<LowCmd> {
        if self.phase != Phase::Policy {
            return None;
        }
        let st = self.last_state?;
        let (_, targets) = self.latch.update(Some(c), now_ns, || measured(&st));
        Some(self.lowcmd(&targets))
    }

    pub fn engage_estop(&mut self) {
        self.latch.engage_estop();
    }

    /// Damping on every motor (stop, exit).
    pub fn damping(&mut self) -> LowCmd {
        let d = self.p.damping_kd;
        self.lowcmd(&[(0.0, 0.0, 0.0, d, 0.0); NUM_JOINTS])
    }
}

fn measured(st: &RobotState) -> [f64; NUM_JOINTS] {
    st.joints.q.map(|v| v as f64)
}

/// Unwraps LowState into robot states: CRC check, host clock since the first state.
pub struct StateIn {
    first_ns: Option<u64>,
    tick: u64,
    pub crc_errors: u64,
}

impl Default for StateIn {
    fn default() -> Self {
        Self::new()
    }
}

impl StateIn {
    pub fn new() -> Self {
        Self {
            first_ns: None,
            tick: 0,
            crc_errors: 0,
        }
    }

    /// `None` (counted) when the CRC is wrong or a value is not finite.
    pub fn convert(&mut self, ls: &LowState, now_ns: u64) -> Result<RobotState, String> {
        if !ls.crc_ok() {
            self.crc_errors += 1;
            return Err(format!(
                "LowState CRC mismatch (got {:#010x}, computed {:#010x})",
                ls.crc,
                ls.compute_crc()
            ));
        }
        let first = *self.first_ns.get_or_insert(now_ns);
        self.tick += 1;
        let st = ls.to_robot_state(now_ns - first, self.tick);
        if !st.is_finite() {
            return Err("LowState holds a non-finite value".into());
        }
        Ok(st)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use daji_msgs::Message;

    fn state(t_ns: u64, q: f32) -> RobotState {
        let mut s = RobotState::zeroed();
        s.robot_time_ns = t_ns;
        s.joints.q = [q; NUM_JOINTS];
        s
    }

    #[test]
    fn startup_ramps_then_hands_over_and_damps_when_the_policy_stops() {
        let p = HardwareParams {
            ramp_s: 1.0,
            settle_s: 0.5,
            ..Default::default()
        };
        let target = p.posture.target_q.clone();
        let mut hw = Hardware::new(p);
        let mut policy = JointCommand::zeroed();
        policy.motors[0].q = 0.3;
        policy.motors[0].kp = 40.0;
        assert!(
            hw.on_command(&policy, 0).is_none(),
            "no state yet: nothing is sent"
        );
        hw.mode_machine = 5;
        let c = hw.on_state(&state(1, 0.0), 1).unwrap();
        assert!(c.crc_ok());
        assert_eq!(c.mode_machine, 5);
        assert!(
            c.motor_cmd.0[3].q.abs() < 1e-6,
            "starts at the measured pose"
        );
        let mid = hw.on_state(&state(500_000_001, 0.0), 500_000_001).unwrap();
        assert!((mid.motor_cmd.0[3].q as f64 - 0.5 * target[3]).abs() < 1e-3);
        assert!(
            hw.on_command(&policy, 600_000_000).is_none(),
            "policy ignored while ramping"
        );
        let _ = hw.on_state(&state(1_600_000_000, 0.0), 1_600_000_000);
        assert_eq!(hw.phase, Phase::Policy);
        let fwd = hw.on_command(&policy, 1_610_000_000).unwrap();
        assert_eq!(fwd.motor_cmd.0[0].q, 0.3);
        assert_eq!(fwd.motor_cmd.0[0].kp, 40.0);
        assert!(hw
            .on_state(&state(1_630_000_000, 0.0), 1_630_000_000)
            .is_none());
        let stale = hw
            .on_state(&state(1_800_000_000, 0.0), 1_800_000_000)
            .unwrap();
        assert_eq!(
            stale.motor_cmd.0[0].kp, 0.0,
            "policy silent for 190 ms: damping"
        );
        assert_eq!(stale.motor_cmd.0[0].kd, 2.0);
    }

    #[test]
    fn lowstate_with_a_bad_crc_is_refused() {
        let mut ls = LowState::default();
        ls.imu_state.quaternion = [1.0, 0.0, 0.0, 0.0];
        ls.crc = ls.compute_crc();
        let mut sin = StateIn::new();
        let s = sin.convert(&ls, 1000).unwrap();
        assert_eq!(s.imu.quat_wxyz, [1.0, 0.0, 0.0, 0.0]);
        ls.motor_state.0[2].q = 1.0;
        assert!(sin.convert(&ls, 2000).unwrap_err().contains("CRC"));
        assert_eq!(sin.crc_errors, 1);
    }
}

//! `JointCommand`: targets for the 29 motors with Unitree `MotorCmd` semantics.
//!
//! The motor driver applies τ = kp·(q − q_meas) + kd·(dq − dq_meas) + tau at its own rate.

use crate::ros::{
    daji_header, std_header, EStopMsg, JointCommandMsg, JointState, RosConversionError, StdHeader,
    Time,
};
use crate::{impl_message, Header, ZeroCopySend, JOINT_NAMES, NUM_JOINTS};

/// What the motors do with a command.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandMode {
    /// Track the targets with the given gains.
    Normal = 0,
    /// Hold the position measured when hold began (the command's targets are ignored).
    Hold = 1,
    /// Zero stiffness, damping only: kp = 0, dq* = 0, tau = 0, kd from the command (or a default).
    Damping = 2,
    /// Emergency stop: damping, latched until the graph is restarted.
    EStop = 3,
}

impl CommandMode {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Normal),
            1 => Some(Self::Hold),
            2 => Some(Self::Damping),
            3 => Some(Self::EStop),
            _ => None,
        }
    }
}

/// One motor's command.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("daji/MotorCommand/v1")]
pub struct MotorCommand {
    /// Target position, rad.
    pub q: f32,
    /// Target velocity, rad/s.
    pub dq: f32,
    /// Position gain, N·m/rad.
    pub kp: f32,
    /// Velocity gain, N·m·s/rad.
    pub kd: f32,
    /// Feed-forward torque, N·m.
    pub tau: f32,
}

/// A command for all motors.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/JointCommand/v1")]
pub struct JointCommand {
    pub header: Header,
    /// Tick of the [`crate::RobotState`] this command was computed from (lockstep pairs them).
    pub state_tick: u64,
    /// A [`CommandMode`] value.
    pub mode: u32,
    pub motors: [MotorCommand; NUM_JOINTS],
}
impl_message!(
    JointCommand,
    "daji/JointCommand/v1",
    kind = 2,
    version = 1,
    queue = 4,
    history = 0
);

impl JointCommand {
    /// The mode, or `None` for a value no build defines (treated as e-stop by receivers).
    pub fn mode(&self) -> Option<CommandMode> {
        CommandMode::from_u32(self.mode)
    }

    /// True when every field is finite and every gain non-negative; anything else must not reach a
    /// motor.
    pub fn is_valid(&self) -> bool {
        self.mode().is_some()
            && self.motors.iter().all(|m| {
                [m.q, m.dq, m.kp, m.kd, m.tau].iter().all(|v| v.is_finite())
                    && m.kp >= 0.0
                    && m.kd >= 0.0
            })
    }

    /// Lossless ROS 2 mapping: `daji_msgs/JointCommand` (bags, replay).
    pub fn to_ros(&self) -> JointCommandMsg {
        JointCommandMsg {
            header: std_header(&self.header),
            format: self.header.format,
            seq: self.header.seq,
            state_tick: self.state_tick,
            mode: self.mode,
            q: self.motors.map(|m| m.q),
            dq: self.motors.map(|m| m.dq),
            kp: self.motors.map(|m| m.kp),
            kd: self.motors.map(|m| m.kd),
            tau: self.motors.map(|m| m.tau),
        }
    }

    /// Inverse of [`Self::to_ros`], bit for bit; refuses another layout version.
    pub fn from_ros(m: &JointCommandMsg) -> Result<Self, RosConversionError> {
        use crate::Message;
        let mut c = Self::zeroed();
        c.header = daji_header::<Self>(&m.header, m.format, m.seq)?;
        c.state_tick = m.state_tick;
        c.mode = m.mode;
        for (i, mc) in c.motors.iter_mut().enumerate() {
            *mc = MotorCommand {
                q: m.q[i],
                dq: m.dq[i],
                kp: m.kp[i],
                kd: m.kd[i],
                tau: m.tau[i],
            };
        }
        Ok(c)
    }

    /// ROS 2 mapping: `sensor_msgs/JointState` of the targets for `/daji/joint_command`
    /// (position = q*, velocity = dq*, effort = feed-forward τ). Gains and mode go to `/lowcmd`.
    pub fn to_joint_state(&self) -> JointState {
        JointState {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: String::new(),
            },
            name: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            position: self.motors.iter().map(|m| m.q as f64).collect(),
            velocity: self.motors.iter().map(|m| m.dq as f64).collect(),
            effort: self.motors.iter().map(|m| m.tau as f64).collect(),
        }
    }
}

/// Emergency stop. Engaged latches: DAJI-Act sends only e-stop commands (damping) until it
/// is restarted, and the robot latches damping too.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/EStop/v1")]
pub struct EStop {
    pub header: Header,
    /// 1 = engaged.
    pub engaged: u32,
    /// Who pulled it (0 = operator/CLI, 1 = ROS 2 `/daji/estop`, 2 = a node's watchdog).
    pub source: u32,
}
impl_message!(
    EStop,
    "daji/EStop/v1",
    kind = 8,
    version = 1,
    queue = 4,
    history = 1
);

impl EStop {
    pub fn to_ros(&self) -> EStopMsg {
        EStopMsg {
            header: std_header(&self.header),
            format: self.header.format,
            seq: self.header.seq,
            engaged: self.engaged,
            source: self.source,
        }
    }

    pub fn from_ros(m: &EStopMsg) -> Result<Self, RosConversionError> {
        use crate::Message;
        let mut e = Self::zeroed();
        e.header = daji_header::<Self>(&m.header, m.format, m.seq)?;
        e.engaged = m.engaged;
        e.source = m.source;
        Ok(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    #[test]
    fn validity_rejects_nan_negative_gain_and_unknown_mode() {
        let mut c = JointCommand::zeroed();
        assert!(c.is_valid());
        c.motors[3].q = f32::INFINITY;
        assert!(!c.is_valid());
        c.motors[3].q = 0.0;
        c.motors[0].kd = -1.0;
        assert!(!c.is_valid());
        c.motors[0].kd = 1.0;
        c.mode = 7;
        assert!(!c.is_valid());
        assert_eq!(c.mode(), None);
        c.mode = CommandMode::Damping as u32;
        assert_eq!(c.mode(), Some(CommandMode::Damping));
    }

    #[test]
    fn joint_state_mapping_carries_targets() {
        let mut c = JointCommand::zeroed();
        c.motors[12] = MotorCommand {
            q: 0.25,
            dq: 0.5,
            kp: 100.0,
            kd: 2.0,
            tau: 1.5,
        };
        let js = c.to_joint_state();
        assert_eq!(js.name[12], "waist_yaw_joint");
        assert_eq!(
            (js.position[12], js.velocity[12], js.effort[12]),
            (0.25, 0.5, 1.5)
        );
    }
}

/// What the motors do during a control tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AppliedMode {
    /// Tracked the command's targets.
    Normal,
    /// Held the pose measured when hold began.
    Hold,
    /// Damping as commanded.
    Damping,
    /// E-stop latched: damping until reset.
    EStop,
    /// No valid command yet, or none within the timeout: damping.
    NoCommand,
}

/// The motor driver's side of [`JointCommand`]: which command is in force, and the per-motor
/// targets (q*, dq*, kp, kd, τ_ff) it means. One implementation, used by the simulator at
/// every tick and by the ROS 2 hardware bridge to turn hold, damping and e-stop into the
/// explicit targets Unitree's `LowCmd` carries.
///
/// Rules: an invalid command is refused (counted) and the previous one stays in force; an
/// e-stop latches until [`Self::reset`]; hold captures the measured pose when it begins; no
/// command, or none within `timeout_ns`, means damping with `damping_kd`.
#[derive(Debug, Clone)]
pub struct CommandLatch {
    pub timeout_ns: u64,
    pub damping_kd: f64,
    cmd: Option<JointCommand>,
    last_cmd_ns: Option<u64>,
    estop: bool,
    hold_q: Option<[f64; NUM_JOINTS]>,
    rejected: u64,
}

/// One motor's resolved target: (q*, dq*, kp, kd, τ_ff).
pub type MotorTarget = (f64, f64, f64, f64, f64);

impl CommandLatch {
    pub fn new(timeout_ns: u64, damping_kd: f64) -> Self {
        Self {
            timeout_ns,
            damping_kd,
            cmd: None,
            last_cmd_ns: None,
            estop: false,
            hold_q: None,
            rejected: 0,
        }
    }

    /// Forgets commands and the e-stop (a simulator reset; never on hardware).
    pub fn reset(&mut self) {
        *self = Self::new(self.timeout_ns, self.damping_kd);
    }

    /// Commands refused: not finite, negative gains or an unknown mode.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    pub fn estop_latched(&self) -> bool {
        self.estop
    }

    /// Latches the e-stop without a command (a hardware e-stop input).
    pub fn engage_estop(&mut self) {
        self.estop = true;
    }

    /// Takes `cmd` (if any) received at `now_ns` and returns the mode in force and the targets.
    /// `measured_q` is called only when a hold begins.
    pub fn update(
        &mut self,
        cmd: Option<&JointCommand>,
        now_ns: u64,
        measured_q: impl FnOnce() -> [f64; NUM_JOINTS],
    ) -> (AppliedMode, [MotorTarget; NUM_JOINTS]) {
        if let Some(c) = cmd {
            if c.is_valid() {
                if c.mode() == Some(CommandMode::EStop) {
                    self.estop = true;
                }
                if c.mode() == Some(CommandMode::Hold) {
                    if self.hold_q.is_none() {
                        self.hold_q = Some(measured_q());
                    }
                } else {
                    self.hold_q = None;
                }
                self.cmd = Some(*c);
                self.last_cmd_ns = Some(now_ns);
            } else {
                self.rejected += 1;
            }
        }
        let fresh = self
            .last_cmd_ns
            .is_some_and(|t| now_ns.saturating_sub(t) <= self.timeout_ns);
        let mode = match (&self.cmd, fresh) {
            _ if self.estop => AppliedMode::EStop,
            (Some(c), true) => match c.mode() {
                Some(CommandMode::Normal) => AppliedMode::Normal,
                Some(CommandMode::Hold) => AppliedMode::Hold,
                Some(CommandMode::Damping) => AppliedMode::Damping,
                _ => AppliedMode::EStop,
            },
            _ => AppliedMode::NoCommand,
        };
        if mode != AppliedMode::Hold {
            self.hold_q = None;
        }
        let d = self.damping_kd;
        let targets = std::array::from_fn(|i| {
            let m = self.cmd.as_ref().map(|c| c.motors[i]);
            match (mode, m) {
                (AppliedMode::Normal, Some(m)) => (
                    m.q as f64,
                    m.dq as f64,
                    m.kp as f64,
                    m.kd as f64,
                    m.tau as f64,
                ),
                (AppliedMode::Hold, Some(m)) => (
                    self.hold_q.map_or(0.0, |h| h[i]),
                    0.0,
                    m.kp as f64,
                    m.kd as f64,
                    0.0,
                ),
                (AppliedMode::Damping, Some(m)) => {
                    (0.0, 0.0, 0.0, if m.kd > 0.0 { m.kd as f64 } else { d }, 0.0)
                }
                _ => (0.0, 0.0, 0.0, d, 0.0),
            }
        });
        (mode, targets)
    }
}

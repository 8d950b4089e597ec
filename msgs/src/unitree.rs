//! Unitree G1 driver messages (`unitree_hg/msg/LowCmd`) and the CRC the robot checks.
//!
//! The CRC is Unitree SDK's `crc32_core`: CRC-32, polynomial 0x04C11DB7, initial value
//! 0xFFFFFFFF, MSB first, no final XOR, over the first 250 little-endian u32 words of the C
//! struct `LowCmd` with natural alignment (mode_pr, mode_machine, 2 pad bytes, 35 × MotorCmd
//! {mode, 3 pad bytes, q, dq, tau, kp, kd, reserve}, reserve[4]); pad bytes are zero.

use serde::de::{SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::ros::RosMessage;
use crate::{CommandMode, JointCommand, NUM_JOINTS};

/// Motor slots in `LowCmd` (the G1 uses the first 29).
pub const LOWCMD_MOTORS: usize = 35;

/// `unitree_hg/msg/MotorCmd`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorCmd {
    /// 1 = enabled (servo), 0 = off.
    pub mode: u8,
    pub q: f32,
    pub dq: f32,
    pub tau: f32,
    pub kp: f32,
    pub kd: f32,
    pub reserve: u32,
}

/// The 35 motor commands: a fixed-size array (CDR: no length prefix).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorCmds(pub [MotorCmd; LOWCMD_MOTORS]);

impl Default for MotorCmds {
    fn default() -> Self {
        Self([MotorCmd::default(); LOWCMD_MOTORS])
    }
}

impl Serialize for MotorCmds {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(LOWCMD_MOTORS)?;
        for m in &self.0 {
            t.serialize_element(m)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for MotorCmds {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = MotorCmds;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "{LOWCMD_MOTORS} MotorCmd")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<MotorCmds, A::Error> {
                let mut out = MotorCmds::default();
                for (i, m) in out.0.iter_mut().enumerate() {
                    *m = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(LOWCMD_MOTORS, V)
    }
}

/// `unitree_hg/msg/LowCmd`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LowCmd {
    pub mode_pr: u8,
    pub mode_machine: u8,
    pub motor_cmd: MotorCmds,
    pub reserve: [u32; 4],
    pub crc: u32,
}

impl RosMessage for LowCmd {
    const ROS_TYPE: &'static str = "unitree_hg/msg/LowCmd";
}

/// Unitree SDK's `crc32_core` over `words`.
pub fn crc32_core(words: &[u32]) -> u32 {
    const POLY: u32 = 0x04C1_1DB7;
    let mut crc = 0xFFFF_FFFFu32;
    for &data in words {
        let mut bit = 1u32 << 31;
        for _ in 0..32 {
            crc = if crc & 0x8000_0000 != 0 {
                (crc << 1) ^ POLY
            } else {
                crc << 1
            };
            if data & bit != 0 {
                crc ^= POLY;
            }
            bit >>= 1;
        }
    }
    crc
}

impl LowCmd {
    /// The first 250 words of the C struct, as the CRC sees them.
    pub fn crc_words(&self) -> [u32; 250] {
        let mut w = [0u32; 250];
        w[0] = self.mode_pr as u32 | (self.mode_machine as u32) << 8;
        for (i, m) in self.motor_cmd.0.iter().enumerate() {
            let b = 1 + 7 * i;
            w[b] = m.mode as u32;
            w[b + 1] = m.q.to_bits();
            w[b + 2] = m.dq.to_bits();
            w[b + 3] = m.tau.to_bits();
            w[b + 4] = m.kp.to_bits();
            w[b + 5] = m.kd.to_bits();
            w[b + 6] = m.reserve;
        }
        w[246..250].copy_from_slice(&self.reserve);
        w
    }

    pub fn compute_crc(&self) -> u32 {
        crc32_core(&self.crc_words())
    }

    /// True when `crc` matches the content.
    pub fn crc_ok(&self) -> bool {
        self.crc == self.compute_crc()
    }
}

impl JointCommand {
    /// ROS 2 mapping: `unitree_hg/LowCmd` for `/lowcmd`, CRC set. Motors 0..28 carry the
    /// command (mode 1 = enabled), slots 29..34 are off. Only a `Normal` command maps 1:1:
    /// hold, damping and e-stop need the measured state and are resolved into explicit targets
    /// and gains by the hardware bridge before this call; anything else returns `None`.
    pub fn to_lowcmd(&self, mode_machine: u8) -> Option<LowCmd> {
        if self.mode() != Some(CommandMode::Normal) || !self.is_valid() {
            return None;
        }
        let mut c = LowCmd {
            mode_machine,
            ..LowCmd::default()
        };
        for (dst, m) in c.motor_cmd.0.iter_mut().zip(&self.motors).take(NUM_JOINTS) {
            *dst = MotorCmd {
                mode: 1,
                q: m.q,
                dq: m.dq,
                tau: m.tau,
                kp: m.kp,
                kd: m.kd,
                reserve: 0,
            };
        }
        c.crc = c.compute_crc();
        Some(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Message, MotorCommand};

    #[test]
    fn lowcmd_from_a_normal_command_carries_targets_and_a_valid_crc() {
        let mut j = JointCommand::zeroed();
        j.motors[3] = MotorCommand {
            q: 0.6,
            dq: 0.1,
            kp: 99.1,
            kd: 6.3,
            tau: 0.5,
        };
        let c = j.to_lowcmd(5).unwrap();
        assert_eq!(c.mode_machine, 5);
        assert_eq!(c.motor_cmd.0[3].q, 0.6);
        assert_eq!(c.motor_cmd.0[3].mode, 1);
        assert_eq!(c.motor_cmd.0[30].mode, 0);
        assert!(c.crc_ok());
        let mut tampered = c;
        tampered.motor_cmd.0[3].kp = 99.2;
        assert!(!tampered.crc_ok());
        j.mode = CommandMode::Damping as u32;
        assert!(
            j.to_lowcmd(5).is_none(),
            "damping is resolved by the bridge first"
        );
    }
}

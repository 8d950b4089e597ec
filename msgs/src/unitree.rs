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

/// A fixed-size IDL array (`T[N]`): CDR writes its elements with no length prefix. serde
/// itself stops at 32 elements, Unitree's messages need 35 and 40.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixedArray<T, const N: usize>(pub [T; N]);

impl<T: Default + Copy, const N: usize> Default for FixedArray<T, N> {
    fn default() -> Self {
        Self([T::default(); N])
    }
}

impl<T: Serialize, const N: usize> Serialize for FixedArray<T, N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(N)?;
        for m in &self.0 {
            t.serialize_element(m)?;
        }
        t.end()
    }
}

impl<'de, T: Deserialize<'de> + Default + Copy, const N: usize> Deserialize<'de>
    for FixedArray<T, N>
{
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T, const N: usize>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de> + Default + Copy, const N: usize> Visitor<'de> for V<T, N> {
            type Value = FixedArray<T, N>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "an array of {N} elements")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = FixedArray::<T, N>::default();
                for (i, m) in out.0.iter_mut().enumerate() {
                    *m = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(out)
            }
        }
        d.deserialize_tuple(N, V::<T, N>(std::marker::PhantomData))
    }
}

/// The 35 motor commands of `LowCmd`.
pub type MotorCmds = FixedArray<MotorCmd, LOWCMD_MOTORS>;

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
    const DEFINITION: &'static str = concat!(
        "uint8 mode_pr\nuint8 mode_machine\nunitree_hg/MotorCmd[35] motor_cmd\nuint32[4] reserve\nuint32 crc\n",
        crate::ros_dep!(
            "unitree_hg/MotorCmd",
            "uint8 mode\nfloat32 q\nfloat32 dq\nfloat32 tau\nfloat32 kp\nfloat32 kd\nuint32 reserve\n"
        )
    );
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

/// `unitree_hg/msg/MotorState`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MotorState {
    pub mode: u8,
    pub q: f32,
    pub dq: f32,
    pub ddq: f32,
    pub tau_est: f32,
    pub temperature: [i16; 2],
    pub vol: f32,
    pub sensor: [u32; 2],
    pub motorstate: u32,
    pub reserve: [u32; 4],
}

/// `unitree_hg/msg/IMUState`: quaternion (w, x, y, z), gyroscope rad/s, accelerometer m/s²,
/// rpy rad.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct HgImuState {
    pub quaternion: [f32; 4],
    pub gyroscope: [f32; 3],
    pub accelerometer: [f32; 3],
    pub rpy: [f32; 3],
    pub temperature: i16,
}

/// `unitree_hg/msg/LowState`: what the G1's motor board reports at 500 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LowState {
    pub version: [u32; 2],
    pub mode_pr: u8,
    pub mode_machine: u8,
    /// Milliseconds since the board started.
    pub tick: u32,
    pub imu_state: HgImuState,
    pub motor_state: FixedArray<MotorState, LOWCMD_MOTORS>,
    pub wireless_remote: FixedArray<u8, 40>,
    pub reserve: [u32; 4],
    pub crc: u32,
}

impl RosMessage for LowState {
    const ROS_TYPE: &'static str = "unitree_hg/msg/LowState";
    const DEFINITION: &'static str = concat!(
        "uint32[2] version\nuint8 mode_pr\nuint8 mode_machine\nuint32 tick\nunitree_hg/IMUState imu_state\nunitree_hg/MotorState[35] motor_state\nuint8[40] wireless_remote\nuint32[4] reserve\nuint32 crc\n",
        crate::ros_dep!(
            "unitree_hg/IMUState",
            "float32[4] quaternion\nfloat32[3] gyroscope\nfloat32[3] accelerometer\nfloat32[3] rpy\nint16 temperature\n"
        ),
        crate::ros_dep!(
            "unitree_hg/MotorState",
            "uint8 mode\nfloat32 q\nfloat32 dq\nfloat32 ddq\nfloat32 tau_est\nint16[2] temperature\nfloat32 vol\nuint32[2] sensor\nuint32 motorstate\nuint32[4] reserve\n"
        )
    );
}

/// Words of the C struct `LowState_` before `crc` (2092 bytes = 523 words, natural alignment):
/// version[2], mode_pr | mode_machine << 8 (2 pad bytes), tick, IMUState (13 floats +
/// temperature, 2 pad bytes: 14 words), 35 × MotorState (mode + 3 pad bytes, q, dq, ddq, tau_est,
/// temperature[0] | temperature[1] << 16, vol, sensor[2], motorstate, reserve[4]: 14 words),
/// wireless_remote (10 words), reserve[4].
pub const LOWSTATE_CRC_WORDS: usize = 522;

impl LowState {
    pub fn crc_words(&self) -> [u32; LOWSTATE_CRC_WORDS] {
        let mut w = [0u32; LOWSTATE_CRC_WORDS];
        w[0] = self.version[0];
        w[1] = self.version[1];
        w[2] = self.mode_pr as u32 | (self.mode_machine as u32) << 8;
        w[3] = self.tick;
        let imu = &self.imu_state;
        for (k, v) in imu
            .quaternion
            .iter()
            .chain(&imu.gyroscope)
            .chain(&imu.accelerometer)
            .chain(&imu.rpy)
            .enumerate()
        {
            w[4 + k] = v.to_bits();
        }
        w[17] = imu.temperature as u16 as u32;
        for (i, m) in self.motor_state.0.iter().enumerate() {
            let b = 18 + 14 * i;
            w[b] = m.mode as u32;
            w[b + 1] = m.q.to_bits();
            w[b + 2] = m.dq.to_bits();
            w[b + 3] = m.ddq.to_bits();
            w[b + 4] = m.tau_est.to_bits();
            w[b + 5] = m.temperature[0] as u16 as u32 | (m.temperature[1] as u16 as u32) << 16;
            w[b + 6] = m.vol.to_bits();
            w[b + 7] = m.sensor[0];
            w[b + 8] = m.sensor[1];
            w[b + 9] = m.motorstate;
            w[b + 10..b + 14].copy_from_slice(&m.reserve);
        }
        for (k, c) in self.wireless_remote.0.chunks(4).enumerate() {
            w[508 + k] = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        w[518..522].copy_from_slice(&self.reserve);
        w
    }

    pub fn compute_crc(&self) -> u32 {
        crc32_core(&self.crc_words())
    }

    pub fn crc_ok(&self) -> bool {
        self.crc == self.compute_crc()
    }

    /// The daji measurement (source: hardware; robot time = `tick` ms, unwrapped by the caller
    /// through `robot_time_ns`). The header is left for the publisher.
    pub fn to_robot_state(&self, robot_time_ns: u64, tick: u64) -> crate::RobotState {
        use crate::Message;
        let mut st = crate::RobotState::zeroed();
        st.robot_time_ns = robot_time_ns;
        st.tick = tick;
        st.source = crate::StateSource::Hardware as u32;
        for (i, m) in self.motor_state.0.iter().take(NUM_JOINTS).enumerate() {
            st.joints.q[i] = m.q;
            st.joints.dq[i] = m.dq;
            st.joints.tau[i] = m.tau_est;
        }
        st.imu.quat_wxyz = self.imu_state.quaternion;
        st.imu.gyro = self.imu_state.gyroscope;
        st.imu.acc = self.imu_state.accelerometer;
        st
    }
}

/// `LowCmd` from resolved motor targets (see [`crate::CommandLatch`]): motors 0..28 enabled with
/// those targets, 29..34 off, CRC set.
pub fn lowcmd_from_targets(
    targets: &[crate::MotorTarget; NUM_JOINTS],
    mode_pr: u8,
    mode_machine: u8,
) -> LowCmd {
    let mut c = LowCmd {
        mode_pr,
        mode_machine,
        ..LowCmd::default()
    };
    for (dst, &(q, dq, kp, kd, tau)) in c.motor_cmd.0.iter_mut().zip(targets) {
        *dst = MotorCmd {
            mode: 1,
            q: q as f32,
            dq: dq as f32,
            tau: tau as f32,
            kp: kp as f32,
            kd: kd as f32,
            reserve: 0,
        };
    }
    c.crc = c.compute_crc();
    c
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
        let targets = self.motors.map(|m| {
            (
                m.q as f64,
                m.dq as f64,
                m.kp as f64,
                m.kd as f64,
                m.tau as f64,
            )
        });
        Some(lowcmd_from_targets(&targets, 0, mode_machine))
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

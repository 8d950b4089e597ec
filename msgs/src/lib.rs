//! # daji-msgs: the types every daji process shares
//!
//! Each message is `#[repr(C)]`, fixed size and [`ZeroCopySend`], so it travels through iceoryx2
//! shared memory without serialisation. Every message starts with a [`Header`] whose `format`
//! field encodes the message kind and layout version; the iceoryx2 type name carries the same
//! version (`daji/RobotState/v1`), so a publisher and a subscriber built from different layouts
//! refuse to connect instead of misreading each other's bytes.
//!
//! The mapping of each type to its ROS 2 message lives next to the type (`to_ros` / `from_ros`);
//! the ROS 2 message structs themselves (field order = IDL order, for CDR) are in [`ros`].
//!
//! ```
//! use daji_msgs::{IntentChunk, Message};
//! let mut chunk = IntentChunk::zeroed();
//! chunk.chunk_index = 3;
//! chunk.latents[0][0] = 0.5;
//! assert!(chunk.header.check::<IntentChunk>().is_ok());
//! ```

pub mod assets;
pub mod command;
pub mod g1;
pub mod instruction;
pub mod instruction_status;
pub mod intent;
pub mod rng;
pub mod ros;
pub mod state;
pub mod status;
pub mod unitree;
pub mod velocity;

pub use command::{
    AppliedMode, CommandLatch, CommandMode, EStop, JointCommand, MotorCommand, MotorTarget,
};
pub use instruction::{Instruction, InstructionError, MAX_INSTRUCTION_BYTES};
pub use instruction_status::{InstructionState, InstructionStatus};
pub use intent::{ExecutedIntent, IntentChunk, CHUNK_LEN, LATENT_DIM};
pub use rng::Rng;
pub use state::{ImuState, JointStateArrays, Privileged, RobotState, StateSource};
pub use status::{Histogram, NodeHealth, NodeStatus, HIST_BUCKETS};
pub use velocity::VelocityCommand;

pub use iceoryx2::prelude::ZeroCopySend;

/// Number of actuated joints of the Unitree G1 (29-DoF variant).
pub const NUM_JOINTS: usize = 29;

/// Joint names in motor order (index 0..28), as in the G1 MJCF/URDF and Unitree's `LowCmd`.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
];

/// Magic in the upper 16 bits of [`Header::format`]: "DJ".
pub const FORMAT_MAGIC: u32 = 0x444A_0000;

/// Common first field of every message.
///
/// `format` = [`FORMAT_MAGIC`] | kind << 8 | version: it lets a receiver that gets bytes through a
/// path without type checks (ROS 2 bridge, MCAP replay) refuse a message of another layout.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("daji/Header/v1")]
pub struct Header {
    pub format: u32,
    /// Reserved, keeps the 64-bit fields aligned; always 0.
    pub reserved: u32,
    /// Per-publisher sequence number, starting at 0.
    pub seq: u64,
    /// Publication time, nanoseconds since the Unix epoch (CLOCK_REALTIME), as ROS 2 stamps.
    pub stamp_ns: u64,
}

/// A header whose `format` does not match the receiving build.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatMismatch {
    pub expected_type: &'static str,
    pub expected: u32,
    pub found: u32,
}

impl std::fmt::Display for FormatMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (kind, version) = ((self.found >> 8) & 0xff, self.found & 0xff);
        if self.found & 0xffff_0000 != FORMAT_MAGIC {
            write!(
                f,
                "expected a {} (format {:#010x}) but the bytes carry no daji header (format {:#010x})",
                self.expected_type, self.expected, self.found
            )
        } else {
            write!(
                f,
                "expected a {} (format {:#010x}) but got message kind {kind} version {version} (format {:#010x}); \
                 publisher and subscriber were built from different message layouts",
                self.expected_type, self.expected, self.found
            )
        }
    }
}

impl std::error::Error for FormatMismatch {}

impl Header {
    /// A header for message type `M` with the given sequence number and stamp.
    pub fn new<M: Message>(seq: u64, stamp_ns: u64) -> Self {
        Header {
            format: M::FORMAT,
            reserved: 0,
            seq,
            stamp_ns,
        }
    }

    /// Checks that this header belongs to message type `M` of this build's layout version.
    pub fn check<M: Message>(&self) -> Result<(), FormatMismatch> {
        if self.format == M::FORMAT {
            Ok(())
        } else {
            Err(FormatMismatch {
                expected_type: M::TYPE_NAME,
                expected: M::FORMAT,
                found: self.format,
            })
        }
    }
}

/// Builds a `format` value from a message kind and layout version.
pub const fn format(kind: u8, version: u8) -> u32 {
    FORMAT_MAGIC | ((kind as u32) << 8) | version as u32
}

/// Implemented by every daji message.
///
/// # Safety
/// `TYPE_NAME` must equal the `#[type_name]` given to `ZeroCopySend`, and the type must be plain
/// old data: every bit pattern of its fields is valid (enums are stored as integers).
pub unsafe trait Message: ZeroCopySend + Copy + std::fmt::Debug + Send + 'static {
    /// iceoryx2 type name, including the layout version.
    const TYPE_NAME: &'static str;
    /// Value of [`Header::format`] for this type.
    const FORMAT: u32;
    /// How many samples a subscriber queues before the oldest is overwritten.
    const QUEUE_DEPTH: usize;
    /// How many recent samples a late-joining subscriber receives.
    const HISTORY: usize;

    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;

    /// An all-zero message with a valid header (seq 0, stamp 0).
    fn zeroed() -> Self {
        // SAFETY: the trait's contract says every bit pattern, including all zeros, is valid.
        let mut m: Self = unsafe { std::mem::zeroed() };
        *m.header_mut() = Header::new::<Self>(0, 0);
        m
    }
}

/// Implements [`Message`] for a type whose first field is `header: Header`.
macro_rules! impl_message {
    ($ty:ty, $name:literal, kind = $kind:literal, version = $ver:literal, queue = $q:literal, history = $h:literal) => {
        // SAFETY: all fields are plain numbers or arrays of them; the type name matches.
        unsafe impl $crate::Message for $ty {
            const TYPE_NAME: &'static str = $name;
            const FORMAT: u32 = $crate::format($kind, $ver);
            const QUEUE_DEPTH: usize = $q;
            const HISTORY: usize = $h;
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
        }
    };
}
pub(crate) use impl_message;

/// Nanoseconds since the Unix epoch, now.
pub fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// Copies `s` into a fixed zero-padded byte field, cutting at a char boundary.
pub fn write_fixed_str(dst: &mut [u8], s: &str) {
    dst.fill(0);
    let mut n = s.len().min(dst.len());
    while !s.is_char_boundary(n) {
        n -= 1;
    }
    dst[..n].copy_from_slice(&s.as_bytes()[..n]);
}

/// Reads a zero-padded byte field written by [`write_fixed_str`] (invalid UTF-8 is replaced).
pub fn read_fixed_str(src: &[u8]) -> String {
    let n = src.iter().position(|&b| b == 0).unwrap_or(src.len());
    String::from_utf8_lossy(&src[..n]).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_are_distinct_per_type() {
        let all = [
            RobotState::FORMAT,
            JointCommand::FORMAT,
            IntentChunk::FORMAT,
            ExecutedIntent::FORMAT,
            Instruction::FORMAT,
            NodeStatus::FORMAT,
            VelocityCommand::FORMAT,
            EStop::FORMAT,
        ];
        for (i, a) in all.iter().enumerate() {
            for b in &all[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn type_names_match_zero_copy_send() {
        unsafe {
            assert_eq!(
                <RobotState as ZeroCopySend>::type_name(),
                RobotState::TYPE_NAME
            );
            assert_eq!(
                <JointCommand as ZeroCopySend>::type_name(),
                JointCommand::TYPE_NAME
            );
            assert_eq!(
                <IntentChunk as ZeroCopySend>::type_name(),
                IntentChunk::TYPE_NAME
            );
            assert_eq!(
                <ExecutedIntent as ZeroCopySend>::type_name(),
                ExecutedIntent::TYPE_NAME
            );
            assert_eq!(
                <Instruction as ZeroCopySend>::type_name(),
                Instruction::TYPE_NAME
            );
            assert_eq!(
                <NodeStatus as ZeroCopySend>::type_name(),
                NodeStatus::TYPE_NAME
            );
            assert_eq!(<EStop as ZeroCopySend>::type_name(), EStop::TYPE_NAME);
        }
    }

    #[test]
    fn header_check_rejects_other_kind_and_version() {
        let h = Header::new::<RobotState>(1, 2);
        assert!(h.check::<RobotState>().is_ok());
        let e = h.check::<JointCommand>().unwrap_err();
        assert!(e.to_string().contains("different message layouts"), "{e}");
        let mut h2 = h;
        h2.format = format(1, 99);
        assert!(h2.check::<RobotState>().is_err());
        h2.format = 0;
        assert!(h2
            .check::<RobotState>()
            .unwrap_err()
            .to_string()
            .contains("no daji header"));
    }

    #[test]
    fn fixed_strings_cut_at_char_boundary() {
        let mut buf = [0u8; 5];
        write_fixed_str(&mut buf, "abcdé");
        assert_eq!(read_fixed_str(&buf), "abcd");
        write_fixed_str(&mut buf, "xy");
        assert_eq!(read_fixed_str(&buf), "xy");
    }

    #[test]
    fn sizes_are_fixed() {
        // IntentChunk carries 15 x 64 f32 = 3840 bytes of latents.
        assert!(std::mem::size_of::<IntentChunk>() >= 3840);
        assert!(std::mem::size_of::<IntentChunk>() < 3840 + 128);
        assert_eq!(std::mem::size_of::<Header>(), 24);
    }
}

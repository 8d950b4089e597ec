//! ROS 2 message structs used by daji's mappings.
//!
//! Field order follows each message's IDL, so any CDR serializer driven by serde (RustDDS, which
//! `ros2-client` uses) produces the bytes a ROS 2 peer expects. Fixed-size arrays serialize
//! without a length prefix, sequences (`Vec`) with one, as CDR requires.

use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its full name and its `.msg` definition (for bags and docs).
pub trait RosMessage: Serialize + for<'de> Deserialize<'de> {
    /// e.g. `sensor_msgs/msg/JointState`.
    const ROS_TYPE: &'static str;
}

macro_rules! ros_type {
    ($t:ty, $name:literal) => {
        impl RosMessage for $t {
            const ROS_TYPE: &'static str = $name;
        }
    };
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Time {
            sec: (ns / 1_000_000_000) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    /// Nanoseconds since the epoch; negative times clamp to 0.
    pub fn to_ns(self) -> u64 {
        if self.sec < 0 {
            0
        } else {
            self.sec as u64 * 1_000_000_000 + self.nanosec as u64
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StdHeader {
    pub stamp: Time,
    pub frame_id: String,
}

/// `std_msgs/msg/String`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}
ros_type!(StringMsg, "std_msgs/msg/String");

/// `std_msgs/msg/Bool`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BoolMsg {
    pub data: bool,
}
ros_type!(BoolMsg, "std_msgs/msg/Bool");

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}
ros_type!(Twist, "geometry_msgs/msg/Twist");

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    pub header: StdHeader,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}
ros_type!(JointState, "sensor_msgs/msg/JointState");

/// `sensor_msgs/msg/Imu`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Imu {
    pub header: StdHeader,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}
ros_type!(Imu, "sensor_msgs/msg/Imu");

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// OK = 0, WARN = 1, ERROR = 2, STALE = 3.
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: StdHeader,
    pub status: Vec<DiagnosticStatus>,
}
ros_type!(DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray");

/// `daji_msgs/msg/IntentChunk`: one chunk of intent latents, for Flow and Act on two hosts.
///
/// ```text
/// # daji_msgs/msg/IntentChunk
/// std_msgs/Header header      # stamp = publication time
/// uint32 format               # daji layout tag (kind << 8 | version, magic "DJ" above)
/// uint64 seq                  # publisher sequence number
/// uint64 chunk_index          # 0, 1, 2 ... within the current instruction stream
/// builtin_interfaces/Time first_frame_time   # robot time at which latent 0 is due
/// uint64 instruction_id       # Instruction this chunk was generated for
/// uint32 chunk_len            # latents per chunk (15)
/// uint32 latent_dim           # size of each latent (64)
/// float32[] latents           # chunk_len * latent_dim values, row-major
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct IntentChunkMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub chunk_index: u64,
    pub first_frame_time: Time,
    pub instruction_id: u64,
    pub chunk_len: u32,
    pub latent_dim: u32,
    pub latents: Vec<f32>,
}
ros_type!(IntentChunkMsg, "daji_msgs/msg/IntentChunk");

/// `daji_msgs/msg/ExecutedIntent`: the latent DAJI-Act applied at one control tick.
///
/// ```text
/// # daji_msgs/msg/ExecutedIntent
/// std_msgs/Header header      # stamp = time of the control tick
/// uint32 format
/// uint64 seq
/// uint64 tick                 # tick of the robot state it answered
/// builtin_interfaces/Time robot_time  # that state's robot time (the intent clock)
/// uint64 chunk_index          # chunk the latent came from
/// uint32 frame                # index of the latent inside that chunk (0..14)
/// uint8 source                # 0 = chunk, 1 = held last latent, 2 = none, 3 = waiting
/// uint64 instruction_id
/// float32[] latent            # latent_dim values
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ExecutedIntentMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub tick: u64,
    pub robot_time: Time,
    pub chunk_index: u64,
    pub frame: u32,
    pub source: u8,
    pub instruction_id: u64,
    pub latent: Vec<f32>,
}
ros_type!(ExecutedIntentMsg, "daji_msgs/msg/ExecutedIntent");

/// Why a ROS 2 message could not become a daji message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosConversionError(pub String);

impl std::fmt::Display for RosConversionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for RosConversionError {}

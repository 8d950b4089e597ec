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
    /// The `ros2msg` schema as rosbag2 writes it into MCAP: the type's own fields, then each
    /// message type it uses after a `====…` line and `MSG: pkg/Type`.
    const DEFINITION: &'static str;
}

/// The separator rosbag2 puts before each dependent definition.
#[macro_export]
#[doc(hidden)]
macro_rules! ros_dep {
    ($name:literal, $body:expr) => {
        concat!(
            "================================================================================\nMSG: ",
            $name,
            "\n",
            $body
        )
    };
}

/// Definitions of the standard types daji's messages use.
#[doc(hidden)]
#[macro_export]
macro_rules! ros_defs {
    (time) => {
        $crate::ros_dep!("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n")
    };
    (header) => {
        concat!(
            $crate::ros_dep!(
                "std_msgs/Header",
                "builtin_interfaces/Time stamp\nstring frame_id\n"
            ),
            $crate::ros_defs!(time)
        )
    };
    (vector3) => {
        $crate::ros_dep!("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n")
    };
    (quaternion) => {
        $crate::ros_dep!(
            "geometry_msgs/Quaternion",
            "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
        )
    };
}

macro_rules! ros_type {
    ($t:ty, $name:literal, $def:expr) => {
        impl RosMessage for $t {
            const ROS_TYPE: &'static str = $name;
            const DEFINITION: &'static str = $def;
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

/// `std_msgs/msg/String`. Decoded strictly ([`strict_cdr_string`]): text from the wire is
/// taken whole or refused, never repaired.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StringMsg {
    #[serde(deserialize_with = "strict_cdr_string")]
    pub data: String,
}

/// A CDR string read strictly. On the wire it is a length that counts a terminating NUL, then
/// the bytes and the NUL, the same bytes as a `sequence<octet>`; it is read as those octets so
/// that a string missing its NUL, with a NUL inside it, or with invalid UTF-8 is refused with the
/// reason, where a lenient reader would cut off its last byte ("walk forwar").
pub fn strict_cdr_string<'de, D: serde::Deserializer<'de>>(d: D) -> Result<String, D::Error> {
    use serde::de::Error;
    let bytes = <Vec<u8>>::deserialize(d)?;
    match bytes.split_last() {
        Some((0, text)) if !text.contains(&0) => String::from_utf8(text.to_vec())
            .map_err(|e| D::Error::custom(format!("string is not valid UTF-8: {e}"))),
        Some((0, _)) => Err(D::Error::custom("string holds a NUL before its end")),
        _ => Err(D::Error::custom(
            "string is not NUL-terminated (its CDR length must count the NUL)",
        )),
    }
}
ros_type!(StringMsg, "std_msgs/msg/String", "string data\n");

/// `std_msgs/msg/Bool`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BoolMsg {
    pub data: bool,
}
ros_type!(BoolMsg, "std_msgs/msg/Bool", "bool data\n");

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
ros_type!(
    Twist,
    "geometry_msgs/msg/Twist",
    concat!(
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
        crate::ros_defs!(vector3)
    )
);

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointState {
    pub header: StdHeader,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}
ros_type!(
    JointState,
    "sensor_msgs/msg/JointState",
    concat!(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        crate::ros_defs!(header)
    )
);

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
ros_type!(
    Imu,
    "sensor_msgs/msg/Imu",
    concat!(
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
        crate::ros_defs!(header),
        crate::ros_defs!(quaternion),
        crate::ros_defs!(vector3)
    )
);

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
ros_type!(
    DiagnosticArray,
    "diagnostic_msgs/msg/DiagnosticArray",
    concat!(
        "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n",
        crate::ros_defs!(header),
        crate::ros_dep!(
            "diagnostic_msgs/DiagnosticStatus",
            "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n"
        ),
        crate::ros_dep!("diagnostic_msgs/KeyValue", "string key\nstring value\n")
    )
);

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
ros_type!(
    IntentChunkMsg,
    "daji_msgs/msg/IntentChunk",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nuint64 chunk_index\nbuiltin_interfaces/Time first_frame_time\nuint64 instruction_id\nuint32 chunk_len\nuint32 latent_dim\nfloat32[] latents\n",
        crate::ros_defs!(header)
    )
);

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
ros_type!(
    ExecutedIntentMsg,
    "daji_msgs/msg/ExecutedIntent",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nuint64 tick\nbuiltin_interfaces/Time robot_time\nuint64 chunk_index\nuint32 frame\nuint8 source\nuint64 instruction_id\nfloat32[] latent\n",
        crate::ros_defs!(header)
    )
);

/// `daji_msgs/msg/RobotState`: every field of [`crate::RobotState`], for bags and replay
/// (`/joint_states` and `/imu` are the ROS-convention views of the same state).
///
/// ```text
/// # daji_msgs/msg/RobotState
/// std_msgs/Header header      # stamp = publication time
/// uint32 format
/// uint64 seq
/// uint64 robot_time_ns        # sim or hardware clock at the measurement
/// uint64 tick
/// uint32 source               # 0 = simulation, 1 = hardware, 2 = replay
/// float32[29] q               # motor order
/// float32[29] dq
/// float32[29] tau
/// float32[4] imu_quat_wxyz
/// float32[3] imu_gyro
/// float32[3] imu_acc
/// uint32 privileged_valid     # 1 when the base_* fields hold ground truth (simulation)
/// float32[3] base_pos
/// float32[4] base_quat_wxyz
/// float32[3] base_lin_vel
/// float32[3] base_ang_vel
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RobotStateMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub robot_time_ns: u64,
    pub tick: u64,
    pub source: u32,
    pub q: [f32; 29],
    pub dq: [f32; 29],
    pub tau: [f32; 29],
    pub imu_quat_wxyz: [f32; 4],
    pub imu_gyro: [f32; 3],
    pub imu_acc: [f32; 3],
    pub privileged_valid: u32,
    pub base_pos: [f32; 3],
    pub base_quat_wxyz: [f32; 4],
    pub base_lin_vel: [f32; 3],
    pub base_ang_vel: [f32; 3],
}
ros_type!(
    RobotStateMsg,
    "daji_msgs/msg/RobotState",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nuint64 robot_time_ns\nuint64 tick\nuint32 source\nfloat32[29] q\nfloat32[29] dq\nfloat32[29] tau\nfloat32[4] imu_quat_wxyz\nfloat32[3] imu_gyro\nfloat32[3] imu_acc\nuint32 privileged_valid\nfloat32[3] base_pos\nfloat32[4] base_quat_wxyz\nfloat32[3] base_lin_vel\nfloat32[3] base_ang_vel\n",
        crate::ros_defs!(header)
    )
);

/// `daji_msgs/msg/JointCommand`: every field of [`crate::JointCommand`].
///
/// ```text
/// # daji_msgs/msg/JointCommand
/// std_msgs/Header header
/// uint32 format
/// uint64 seq
/// uint64 state_tick           # tick of the RobotState it answers
/// uint32 mode                 # 0 normal, 1 hold, 2 damping, 3 e-stop
/// float32[29] q               # motor order; Unitree MotorCmd semantics
/// float32[29] dq
/// float32[29] kp
/// float32[29] kd
/// float32[29] tau
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JointCommandMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub state_tick: u64,
    pub mode: u32,
    pub q: [f32; 29],
    pub dq: [f32; 29],
    pub kp: [f32; 29],
    pub kd: [f32; 29],
    pub tau: [f32; 29],
}
ros_type!(
    JointCommandMsg,
    "daji_msgs/msg/JointCommand",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nuint64 state_tick\nuint32 mode\nfloat32[29] q\nfloat32[29] dq\nfloat32[29] kp\nfloat32[29] kd\nfloat32[29] tau\n",
        crate::ros_defs!(header)
    )
);

/// `daji_msgs/msg/Instruction`: an instruction with its id.
///
/// ```text
/// # daji_msgs/msg/Instruction
/// std_msgs/Header header
/// uint32 format
/// uint64 seq
/// uint64 id
/// string text
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct InstructionMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub id: u64,
    pub text: String,
}
ros_type!(
    InstructionMsg,
    "daji_msgs/msg/Instruction",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nuint64 id\nstring text\n",
        crate::ros_defs!(header)
    )
);

/// `daji_msgs/msg/EStop`.
///
/// ```text
/// # daji_msgs/msg/EStop
/// std_msgs/Header header
/// uint32 format
/// uint64 seq
/// uint32 engaged              # 1 = engaged
/// uint32 source               # 0 operator/CLI, 1 ROS 2 /daji/estop, 2 a node's watchdog
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct EStopMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub engaged: u32,
    pub source: u32,
}
ros_type!(
    EStopMsg,
    "daji_msgs/msg/EStop",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nuint32 engaged\nuint32 source\n",
        crate::ros_defs!(header)
    )
);

/// `daji_msgs/msg/VelocityCommand`.
///
/// ```text
/// # daji_msgs/msg/VelocityCommand
/// std_msgs/Header header
/// uint32 format
/// uint64 seq
/// float32 vx                  # m/s, forward
/// float32 vy                  # m/s, leftward
/// float32 yaw_rate            # rad/s
/// ```
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct VelocityCommandMsg {
    pub header: StdHeader,
    pub format: u32,
    pub seq: u64,
    pub vx: f32,
    pub vy: f32,
    pub yaw_rate: f32,
}
ros_type!(
    VelocityCommandMsg,
    "daji_msgs/msg/VelocityCommand",
    concat!(
        "std_msgs/Header header\nuint32 format\nuint64 seq\nfloat32 vx\nfloat32 vy\nfloat32 yaw_rate\n",
        crate::ros_defs!(header)
    )
);

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: StdHeader,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}
ros_type!(
    TfMessage,
    "tf2_msgs/msg/TFMessage",
    concat!(
        "geometry_msgs/TransformStamped[] transforms\n",
        crate::ros_dep!(
            "geometry_msgs/TransformStamped",
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"
        ),
        crate::ros_defs!(header),
        crate::ros_dep!(
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
        ),
        crate::ros_defs!(vector3),
        crate::ros_defs!(quaternion)
    )
);

/// A daji header as carried by the `daji_msgs` types (format, seq, stamp).
pub fn std_header(h: &crate::Header) -> StdHeader {
    StdHeader {
        stamp: Time::from_ns(h.stamp_ns),
        frame_id: String::new(),
    }
}

/// The daji header back from a `daji_msgs` message, checked against `M`'s layout.
pub fn daji_header<M: crate::Message>(
    h: &StdHeader,
    format: u32,
    seq: u64,
) -> Result<crate::Header, RosConversionError> {
    let header = crate::Header {
        format,
        reserved: 0,
        seq,
        stamp_ns: h.stamp.to_ns(),
    };
    header
        .check::<M>()
        .map_err(|e| RosConversionError(format!("{}: {e}", M::TYPE_NAME)))?;
    Ok(header)
}

/// Why a ROS 2 message could not become a daji message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosConversionError(pub String);

impl std::fmt::Display for RosConversionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for RosConversionError {}

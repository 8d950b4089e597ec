//! # daji-ros2: the ROS 2 bridge between a daji graph (iceoryx2) and ROS 2 / DDS (ros2-client on
//! RustDDS: no ROS 2 installation needed).
//!
//! | direction | ROS 2 topic (default) | type | daji topic |
//! |---|---|---|---|
//! | in | `/daji/instruction` | `std_msgs/msg/String` | `instruction` |
//! | in | `/daji/estop` | `std_msgs/msg/Bool` (true engages) | `estop` |
//! | in | `/cmd_vel` | `geometry_msgs/msg/Twist` | `velocity_command` |
//! | out | `/joint_states`, `/imu` | `sensor_msgs/msg/JointState`, `sensor_msgs/msg/Imu` | `robot_state` |
//! | out | `/daji/joint_command` | `sensor_msgs/msg/JointState` (targets) | `joint_command` |
//! | out | `/lowcmd` | `unitree_hg/msg/LowCmd` (CRC set) | `joint_command` |
//! | out | `/diagnostics` | `diagnostic_msgs/msg/DiagnosticArray` | `diagnostics` |
//! | out | `/robot_description` (transient local), `/tf_static` (transient local), `/tf` | `std_msgs/msg/String` (URDF, meshes as `file://`), `tf2_msgs/msg/TFMessage` | `robot_state` |
//! | `intent = "send"` | out `/daji/intent`, in `/daji/executed_intent` | `daji_msgs/msg/IntentChunk`, `daji_msgs/msg/ExecutedIntent` | `intent_chunk`, `executed_intent` |
//! | `intent = "receive"` | in `/daji/intent`, out `/daji/executed_intent` | same | same |
//! | hardware | in `/lowstate` | `unitree_hg/msg/LowState` (CRC checked) | `robot_state` |
//!
//! Two threads, because iceoryx2 ports are not `Send`: the outbound one sleeps in an iceoryx2
//! WaitSet and publishes to DDS; the inbound one runs a tokio current-thread runtime over the
//! DDS subscriptions and publishes to iceoryx2 through its own ports. A message that does not
//! decode (wrong type on the topic, invalid UTF-8) or breaks daji's rules (a 1 MB instruction,
//! NaN latents, bad CRC) is dropped with a log line and counted; nothing else happens.
//!
//! DDS stays on loopback unless `params.interface` names an interface (or "all").
//!
//! May depend on: `daji-msgs`, `daji-runtime`, `daji-control` (the hardware mode's posture
//! hold), ros2-client.
mod counters;
pub mod dds;
pub mod hardware;
mod inbound;
mod node;
pub mod params;
pub mod tf;
pub mod types;

pub use node::ROS2;
pub use params::{IntentBridge, Ros2Params, Ros2Topics};

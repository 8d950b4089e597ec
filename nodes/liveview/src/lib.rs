//! # daji-liveview: watch a graph live in Foxglove
//!
//! The `liveview` node ([`LIVEVIEW`]) runs a Foxglove WebSocket server (the Foxglove SDK,
//! protocol `foxglove.sdk.v1`) on 127.0.0.1:8765 by default and shows:
//!
//! | channel | schema | from |
//! |---|---|---|
//! | `/robot_description` | `std_msgs/msg/String` (JSON): the URDF, meshes as `package://daji_robot/…` served over the socket | the `urdf` param, on each subscribe |
//! | `/tf` | `foxglove.FrameTransforms`: world → pelvis, every URDF joint | `robot_state` |
//! | `/joint_states` | `foxglove.JointStates`: q, dq, τ | `robot_state` |
//! | `/daji/joint_command` | `foxglove.JointStates`: q*, dq*, τ_ff | `joint_command` |
//! | `/daji/base` | JSON: position, velocity, forward/lateral m/s, yaw rate | `robot_state` (simulator ground truth) |
//! | `/daji/instruction` | JSON: id, text | `instruction` |
//! | `/daji/instruction_status` | JSON: accepted / rejected / in effect, behaviour, confidence | `instruction_status` |
//! | `/daji/intent` | JSON: chunk, frame, source, the first `latent_dims` latent values | `executed_intent` |
//! | `/daji/act_timing` | JSON: compute p50/p99/max, period error p99, misses | Act's `NodeStatus` |
//! | `/daji/nodes` | JSON: every node's health and message, 1 Hz | `diagnostics` |
//! | `/log` | `foxglove.Log`: instructions and their status, health changes | `instruction`, `instruction_status`, `diagnostics` |
//!
//! It never slows the control path: it runs as an observer at background priority, builds
//! nothing for a channel no client subscribed to, and a slow client loses its oldest
//! messages instead of holding anything up.
//!
//! May depend on: `daji-msgs`, `daji-runtime`, `daji-control` (kinematics), `foxglove`.

mod assets;
mod channels;
mod node;
pub mod params;

pub use node::LIVEVIEW;
pub use params::LiveViewParams;

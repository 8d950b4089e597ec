//! # daji-nodes: every node kind, one module each
//!
//! A node kind is a name, a parameter check (run by `daji launch` before anything starts, so a
//! bad `params` table never half-starts a graph) and a `run` function that gets a
//! [`NodeContext`] and loops until shutdown. `daji node KIND --graph FILE --name NAME` runs one.
//!
//! | kind | reads | writes | rate |
//! |---|---|---|---|
//! | `demo-talker` | – | `IntentChunk` on `params.topic` | `params.rate_hz` |
//! | `demo-listener` | `IntentChunk` on `params.topic` | (log, telemetry) | event driven |
//! | `sim` | `JointCommand` | `RobotState` | control rate (realtime) or per command (lockstep) |
//! | `posture` | `RobotState` | `JointCommand` | per state |
//! | `onnx-policy` | `RobotState`, `VelocityCommand` | `JointCommand` | per state |
//! | `act` | `RobotState`, `IntentChunk`, `EStop` | `JointCommand`, `ExecutedIntent` | 50 Hz (periodic) or per state |
//! | `flow` | `Instruction`, `ExecutedIntent` | `IntentChunk` | one chunk ahead of the robot clock |
//! | `intent-script` | `ExecutedIntent` | `IntentChunk` (scripted latents) | one chunk ahead of the robot clock |
//! | `renderer` | `RobotState` | PNG frames, GIF | `params.fps` of robot time |
//! | `recorder` | every iceoryx2 topic (configurable) | an MCAP bag folder | per message, chunk flushed every 0.5 s |
//! | `ros2` | ROS 2 topics; `RobotState`, `JointCommand`, `NodeStatus`, intents | iceoryx2 topics; ROS 2 topics (see [`ros2`]) | per message |

use std::path::Path;

use daji_runtime::config::{ConfigError, NodeConfig};
use daji_runtime::node::NodeContext;

pub mod act;
pub mod bag;
pub mod controller;
pub mod ddim;
pub mod demo;
pub mod eval;
pub mod flow;
pub mod intent;
pub mod intent_script;
pub mod kinematics;
pub mod model_file;
pub mod nn;
pub mod obs;
pub mod phrases;
pub mod policy;
pub mod posture;
pub mod recorder;
pub mod reference;
pub mod renderer;
pub mod ros2;
pub mod sim;
pub mod teacher;
pub mod train;

/// One kind of node.
pub struct NodeKind {
    pub name: &'static str,
    pub about: &'static str,
    /// Validates the node's `params` (key paths `node[i].params.…`).
    pub check: fn(&Path, usize, &toml::Table) -> Result<(), ConfigError>,
    /// Runs the node until shutdown is requested.
    pub run: fn(NodeContext) -> anyhow::Result<()>,
}

/// Every node kind this build knows.
pub const KINDS: &[NodeKind] = &[
    demo::TALKER,
    demo::LISTENER,
    sim::SIM,
    posture::POSTURE,
    renderer::RENDERER,
    policy::POLICY,
    act::ACT,
    intent_script::INTENT_SCRIPT,
    flow::FLOW,
    ros2::ROS2,
    recorder::RECORDER,
];

/// The folder a graph file's relative paths (`params.model`, `params.urdf`, …) start from.
pub fn graph_dir(graph_file: &Path) -> &Path {
    graph_file.parent().unwrap_or(Path::new("."))
}

pub fn find(kind: &str) -> Option<&'static NodeKind> {
    KINDS.iter().find(|k| k.name == kind)
}

/// The graph loader's node check: the kind exists and its params parse.
pub fn check_node(file: &Path, index: usize, node: &NodeConfig) -> Result<(), ConfigError> {
    match find(&node.kind) {
        Some(k) => (k.check)(file, index, &node.params),
        None => Err(ConfigError {
            file: file.to_path_buf(),
            key: format!("node[{index}].kind"),
            position: None,
            message: format!(
                "unknown node kind {:?}; expected one of: {}",
                node.kind,
                KINDS.iter().map(|k| k.name).collect::<Vec<_>>().join(", ")
            ),
        }),
    }
}

/// Checks `params` against a parameter struct.
pub fn check_params<T: serde::de::DeserializeOwned>(
    file: &Path,
    index: usize,
    params: &toml::Table,
) -> Result<(), ConfigError> {
    daji_runtime::config::parse_params::<T>(file, index, params).map(|_| ())
}

//! What the live view publishes: one Foxglove channel per view of the graph, and how each is
//! built from daji's messages. Nothing is built for a channel no client subscribes to.

use std::collections::BTreeMap;
use std::sync::Arc;

use daji_control::kinematics::JointFrames;
use daji_msgs::{
    ExecutedIntent, Instruction, InstructionState, InstructionStatus, JointCommand, NodeHealth,
    NodeStatus, RobotState, JOINT_NAMES,
};
use foxglove::messages::{
    FrameTransform, FrameTransforms, JointState, JointStates, Log, Quaternion, Timestamp, Vector3,
};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema};
use serde_json::json;

/// A JSON channel with a JSON Schema (what Foxglove's plot and raw-message panels read).
fn json_channel(
    ctx: &Arc<Context>,
    topic: &str,
    schema_name: &str,
    schema: serde_json::Value,
) -> anyhow::Result<Arc<RawChannel>> {
    ChannelBuilder::new(topic)
        .context(ctx)
        .message_encoding("json")
        .schema(Schema::new(
            schema_name,
            "jsonschema",
            serde_json::to_vec(&schema)?,
        ))
        .build_raw()
        .map_err(|e| anyhow::anyhow!("live view channel {topic}: {e}"))
}

fn stamp(ns: u64) -> Timestamp {
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// Logs `v` on `c` (callers check `has_sinks` first where building `v` costs something).
fn log_json(c: &RawChannel, v: &serde_json::Value, ns: u64) {
    if let Ok(b) = serde_json::to_vec(v) {
        c.log_with_meta(&b, foxglove::PartialMetadata { log_time: Some(ns) });
    }
}

/// Foxglove's levels for a node's health.
fn level(h: Option<NodeHealth>) -> i32 {
    use foxglove::messages::log::Level;
    let l = match h {
        Some(NodeHealth::Ok) => Level::Info,
        Some(NodeHealth::Warn) | Some(NodeHealth::Starting) | Some(NodeHealth::Stopping) => {
            Level::Warning
        }
        Some(NodeHealth::Error) => Level::Error,
        None => Level::Unknown,
    };
    l as i32
}

/// Every channel of the live view.
pub struct LiveChannels {
    pub description: Arc<RawChannel>,
    tf: Channel<FrameTransforms>,
    joint_states: Channel<JointStates>,
    joint_command: Channel<JointStates>,
    base: Arc<RawChannel>,
    instruction: Arc<RawChannel>,
    status: Arc<RawChannel>,
    intent: Arc<RawChannel>,
    act: Arc<RawChannel>,
    nodes: Arc<RawChannel>,
    log: Channel<Log>,
    frames: JointFrames,
    /// The URDF, meshes as `package://daji_robot/…`.
    urdf: String,
    latent_dims: usize,
    /// Each node's last health, to log changes.
    health: BTreeMap<String, u32>,
    /// The latest status of each node, for `/daji/nodes`.
    statuses: BTreeMap<String, NodeStatus>,
}

impl LiveChannels {
    pub fn new(
        ctx: &Arc<Context>,
        urdf: String,
        frames: JointFrames,
        latent_dims: usize,
    ) -> anyhow::Result<Self> {
        let num = json!({"type": "number"});
        let vec3 = json!({"type": "array", "items": {"type": "number"}});
        Ok(Self {
            // As ROS 2 names it, so Foxglove's 3D panel finds the robot model by itself.
            description: json_channel(
                ctx,
                "/robot_description",
                "std_msgs/msg/String",
                json!({"type": "object", "properties": {"data": {"type": "string"}}}),
            )?,
            tf: ChannelBuilder::new("/tf").context(ctx).build(),
            joint_states: ChannelBuilder::new("/joint_states").context(ctx).build(),
            joint_command: ChannelBuilder::new("/daji/joint_command")
                .context(ctx)
                .build(),
            base: json_channel(
                ctx,
                "/daji/base",
                "daji.Base",
                json!({"type": "object", "properties": {
                    "position": vec3, "velocity": vec3, "forward_mps": num, "lateral_mps": num,
                    "yaw_rate_rps": num, "height_m": num}}),
            )?,
            instruction: json_channel(
                ctx,
                "/daji/instruction",
                "daji.Instruction",
                json!({"type": "object", "properties": {"id": num, "text": {"type": "string"}}}),
            )?,
            status: json_channel(
                ctx,
                "/daji/instruction_status",
                "daji.InstructionStatus",
                json!({"type": "object", "properties": {
                    "id": num, "text": {"type": "string"}, "status": {"type": "string"},
                    "behaviour": {"type": "string"}, "confidence": num, "threshold": num,
                    "reason": {"type": "string"}, "after_ms": num, "robot_time_s": num}}),
            )?,
            intent: json_channel(
                ctx,
                "/daji/intent",
                "daji.ExecutedIntent",
                json!({"type": "object", "properties": {
                    "tick": num, "chunk": num, "frame": num, "instruction_id": num,
                    "source": {"type": "string"}, "latent": vec3}}),
            )?,
            act: json_channel(
                ctx,
                "/daji/act_timing",
                "daji.ActTiming",
                json!({"type": "object", "properties": {
                    "node": {"type": "string"}, "compute_p50_us": num, "compute_p99_us": num,
                    "compute_max_us": num, "period_error_p99_us": num, "deadline_misses": num,
                    "skipped_periods": num}}),
            )?,
            nodes: json_channel(
                ctx,
                "/daji/nodes",
                "daji.Nodes",
                json!({"type": "object", "properties": {"nodes": {"type": "array"}}}),
            )?,
            log: ChannelBuilder::new("/log").context(ctx).build(),
            frames,
            urdf,
            latent_dims,
            health: BTreeMap::new(),
            statuses: BTreeMap::new(),
        })
    }

    /// Sends the robot model (to every client subscribed to it; called again when one joins).
    pub fn send_description(&self) {
        log_json(
            &self.description,
            &json!({"data": self.urdf}),
            daji_msgs::now_ns(),
        );
    }

    /// The robot posed (world → pelvis and every URDF joint), its joints and its base.
    pub fn state(&self, s: &RobotState) {
        let ns = s.header.stamp_ns;
        if self.tf.has_sinks() {
            let mut transforms = Vec::with_capacity(40);
            let p = &s.privileged;
            if p.valid != 0 {
                let [w, x, y, z] = p.base_quat_wxyz.map(f64::from);
                let [px, py, pz] = p.base_pos.map(f64::from);
                transforms.push(FrameTransform {
                    timestamp: Some(stamp(ns)),
                    parent_frame_id: "world".into(),
                    child_frame_id: self.frames.root.clone(),
                    translation: Some(Vector3 {
                        x: px,
                        y: py,
                        z: pz,
                    }),
                    rotation: Some(Quaternion { x, y, z, w }),
                });
            }
            transforms.extend(self.frames.transforms(&s.joints.q).map(|l| {
                let [x, y, z] = l.translation;
                let [qx, qy, qz, qw] = l.rotation_xyzw;
                FrameTransform {
                    timestamp: Some(stamp(ns)),
                    parent_frame_id: l.parent.into(),
                    child_frame_id: l.child.into(),
                    translation: Some(Vector3 { x, y, z }),
                    rotation: Some(Quaternion {
                        x: qx,
                        y: qy,
                        z: qz,
                        w: qw,
                    }),
                }
            }));
            self.tf.log_with_time(&FrameTransforms { transforms }, ns);
        }
        if self.joint_states.has_sinks() {
            let j = &s.joints;
            let joints = JOINT_NAMES
                .iter()
                .enumerate()
                .map(|(i, n)| JointState {
                    name: (*n).into(),
                    position: Some(j.q[i].into()),
                    velocity: Some(j.dq[i].into()),
                    acceleration: None,
                    effort: Some(j.tau[i].into()),
                })
                .collect();
            self.joint_states.log_with_time(
                &JointStates {
                    timestamp: Some(stamp(ns)),
                    joints,
                },
                ns,
            );
        }
        if self.base.has_sinks() && s.privileged.valid != 0 {
            let p = &s.privileged;
            let [w, x, y, z] = p.base_quat_wxyz.map(f64::from);
            let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
            let [vx, vy, _] = p.base_lin_vel.map(f64::from);
            let (c, sn) = (yaw.cos(), yaw.sin());
            log_json(
                &self.base,
                &json!({
                    "position": p.base_pos, "velocity": p.base_lin_vel,
                    "forward_mps": c * vx + sn * vy, "lateral_mps": -sn * vx + c * vy,
                    "yaw_rate_rps": p.base_ang_vel[2], "height_m": p.base_pos[2],
                }),
                ns,
            );
        }
    }

    /// The command Act sent: targets and target velocities, beside the measured joints.
    pub fn command(&self, c: &JointCommand) {
        if !self.joint_command.has_sinks() {
            return;
        }
        let joints = JOINT_NAMES
            .iter()
            .zip(&c.motors)
            .map(|(n, m)| JointState {
                name: (*n).into(),
                position: Some(m.q.into()),
                velocity: Some(m.dq.into()),
                acceleration: None,
                effort: Some(m.tau.into()),
            })
            .collect();
        let ns = c.header.stamp_ns;
        self.joint_command.log_with_time(
            &JointStates {
                timestamp: Some(stamp(ns)),
                joints,
            },
            ns,
        );
    }

    /// The latent Act executed this tick and where it came from.
    pub fn executed(&self, e: &ExecutedIntent) {
        if !self.intent.has_sinks() {
            return;
        }
        let source = match e.source {
            0 => "chunk",
            1 => "held",
            2 => "none",
            3 => "waiting",
            4 => "stop latent",
            _ => "unknown",
        };
        log_json(
            &self.intent,
            &json!({
                "tick": e.tick, "chunk": e.chunk_index, "frame": e.frame,
                "instruction_id": e.instruction_id, "source": source,
                "latent": &e.latent[..self.latent_dims],
            }),
            e.header.stamp_ns,
        );
    }

    pub fn instruction(&self, i: &Instruction) {
        if !(self.instruction.has_sinks() || self.log.has_sinks()) {
            return;
        }
        let text = i.text().unwrap_or("(not UTF-8)");
        log_json(
            &self.instruction,
            &json!({"id": i.id, "text": text}),
            i.header.stamp_ns,
        );
        if self.log.has_sinks() {
            self.log.log_with_time(
                &Log {
                    timestamp: Some(stamp(i.header.stamp_ns)),
                    level: foxglove::messages::log::Level::Info as i32,
                    message: format!("instruction {}: {text:?}", i.id),
                    name: "instruction".into(),
                    file: String::new(),
                    line: 0,
                },
                i.header.stamp_ns,
            );
        }
    }

    /// What Flow made of an instruction: on its channel, and in the log.
    pub fn instruction_status(&self, st: &InstructionStatus) {
        let ns = st.header.stamp_ns;
        if self.status.has_sinks() {
            log_json(&self.status, &st.to_json(), ns);
        }
        if self.log.has_sinks() {
            use foxglove::messages::log::Level;
            let level = match st.state() {
                Some(InstructionState::Rejected) => Level::Warning,
                _ => Level::Info,
            };
            self.log.log_with_time(
                &Log {
                    timestamp: Some(stamp(ns)),
                    level: level as i32,
                    message: format!("{:?}: {}", st.text(), st.describe()),
                    name: "instruction_status".into(),
                    file: String::new(),
                    line: 0,
                },
                ns,
            );
        }
    }

    /// A node's status: Act's timing when it is an Act, a log line when its health changed.
    pub fn status(&mut self, s: &NodeStatus) {
        let name = s.name();
        let ns = s.header.stamp_ns;
        if s.kind() == "act" && self.act.has_sinks() {
            let us = |v: u64| v as f64 / 1e3;
            log_json(
                &self.act,
                &json!({
                    "node": name, "compute_p50_us": us(s.compute.p50_ns),
                    "compute_p99_us": us(s.compute.p99_ns), "compute_max_us": us(s.compute.max_ns),
                    "period_error_p99_us": us(s.period_error.p99_ns),
                    "deadline_misses": s.deadline_misses, "skipped_periods": s.skipped_periods,
                }),
                ns,
            );
        }
        if self.health.insert(name.clone(), s.health) != Some(s.health) && self.log.has_sinks() {
            self.log.log_with_time(
                &Log {
                    timestamp: Some(stamp(ns)),
                    level: level(s.health()),
                    message: format!(
                        "{}: {}",
                        s.health().map_or("unknown", |h| h.as_str()),
                        s.message()
                    ),
                    name: name.clone(),
                    file: String::new(),
                    line: 0,
                },
                ns,
            );
        }
        // The recorder's per-topic counters are not nodes.
        if s.kind() != "recorder-topic" {
            self.statuses.insert(name, *s);
        }
    }

    /// Every node's latest status, at most once a second.
    pub fn send_nodes(&self) {
        if !self.nodes.has_sinks() || self.statuses.is_empty() {
            return;
        }
        let nodes: Vec<_> = self
            .statuses
            .values()
            .map(|s| {
                json!({
                    "name": s.name(), "kind": s.kind(),
                    "health": s.health().map_or("unknown", |h| h.as_str()),
                    "message": s.message(), "cycles": s.cycles,
                    "compute_p99_us": s.compute.p99_ns as f64 / 1e3,
                    "deadline_misses": s.deadline_misses,
                })
            })
            .collect();
        log_json(&self.nodes, &json!({"nodes": nodes}), daji_msgs::now_ns());
    }
}

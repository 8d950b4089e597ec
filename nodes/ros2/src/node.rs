//! The `ros2` node: opens the iceoryx2 ports and the DDS publishers, runs the inbound thread
//! and forwards every outbound message, counting what it drops.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::Duration;

use daji_control::kinematics::JointFrames;
use daji_msgs::ros::{
    BoolMsg, DiagnosticArray, ExecutedIntentMsg, IntentChunkMsg, StdHeader, StringMsg, TfMessage,
    Time, Twist,
};
use daji_msgs::unitree::{lowcmd_from_targets, LowState};
use daji_msgs::{
    CommandLatch, EStop, ExecutedIntent, Instruction, InstructionStatus, IntentChunk, JointCommand,
    NodeHealth, NodeStatus, RobotState, VelocityCommand,
};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Subscriber};

use crate::counters::{wall_ns, Counters};
use crate::dds::{self, Network};
use crate::hardware::Hardware;
use crate::inbound::{run_inbound, Inbound, InboundTopics};
use crate::params::{IntentBridge, Ros2Params};
use crate::tf::{tf_message, tf_static_message, Joints};
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::wiring::{Direction, Port};

pub const ROS2: NodeKind = node_kind::<Ros2Node>(
    "ros2",
    "ROS 2 bridge: instructions/e-stop/cmd_vel in; joint states, IMU, commands, /lowcmd, diagnostics out; intents across hosts; hardware mode (/lowstate)",
);

/// The URDF for `/robot_description` (mesh paths made absolute) and its joints for `/tf`;
/// `None` when `params.urdf` is "".
fn robot_model(p: &Ros2Params, base: &Path) -> anyhow::Result<Option<(String, JointFrames)>> {
    if p.urdf.is_empty() {
        return Ok(None);
    }
    let path = base.join(&p.urdf);
    let text = std::fs::read_to_string(&path)
        .map_err(|e| anyhow::anyhow!("urdf {}: {e}", path.display()))?;
    let frames = JointFrames::from_urdf(&text)
        .map_err(|e| anyhow::anyhow!("urdf {}: {e}", path.display()))?;
    let urdf = daji_msgs::assets::urdf_with_mesh_base(
        &text,
        &daji_msgs::assets::file_uri_of_folder(&path),
    );
    Ok(Some((urdf, frames)))
}

/// Counts a publish on DDS: done, or failed (logged, the first ten and then every hundredth).
fn count(out: &Counters, r: Result<(), String>) {
    match r {
        Ok(()) => {
            out.published.fetch_add(1, Ordering::Relaxed);
        }
        Err(e) => {
            let n = out.publish_failed.fetch_add(1, Ordering::Relaxed) + 1;
            if n <= 10 || n.is_multiple_of(100) {
                log::warn!("publish failed (#{n}): {e}");
            }
        }
    }
}

fn ros<M>(p: &ros2_client::Publisher<M>, m: M) -> Result<(), String>
where
    M: serde::Serialize + std::fmt::Debug,
{
    p.publish(m).map_err(|e| format!("{e}"))
}

type DdsOut<M> = Option<ros2_client::Publisher<M>>;

/// The bridge's iceoryx2 inputs and its DDS outputs.
pub struct Ros2Ports {
    states: Subscriber<RobotState>,
    commands: Subscriber<JointCommand>,
    diags: Subscriber<NodeStatus>,
    estops: Subscriber<EStop>,
    chunks: Subscriber<IntentChunk>,
    executed: Subscriber<ExecutedIntent>,
    statuses: Subscriber<InstructionStatus>,
    pub_joint_states: DdsOut<daji_msgs::ros::JointState>,
    pub_imu: DdsOut<daji_msgs::ros::Imu>,
    pub_command: DdsOut<daji_msgs::ros::JointState>,
    pub_lowcmd: DdsOut<daji_msgs::unitree::LowCmd>,
    pub_diag: DdsOut<DiagnosticArray>,
    pub_intent: DdsOut<IntentChunkMsg>,
    pub_executed: DdsOut<ExecutedIntentMsg>,
    pub_tf: DdsOut<TfMessage>,
    pub_status: DdsOut<StringMsg>,
    /// Transient-local writers that sent their one message at start-up, kept open: they serve
    /// late joiners for as long as they live.
    _latched_description: DdsOut<StringMsg>,
    _latched_tf_static: DdsOut<TfMessage>,
}

pub struct Ros2Node {
    /// The DDS node (dropped before the inbound thread is joined).
    dds: Option<ros2_client::Node>,
    inbound: Option<std::thread::JoinHandle<()>>,
    stats: Arc<BTreeMap<&'static str, Counters>>,
    mode_machine: Arc<AtomicU8>,
    mode_machine_default: u8,
    hw: Option<Hardware>,
    /// Simulation: /lowcmd says what the simulated motors do, resolved by the same latch.
    latch: CommandLatch,
    last_state: Option<RobotState>,
    state_period: u64,
    last_state_out: Option<u64>,
    diag_period: u64,
    last_diag: u64,
    statuses: BTreeMap<String, NodeStatus>,
    shutdown_damping: bool,
    /// The URDF's joints, for `/tf`.
    frames: Option<JointFrames>,
}

impl Node for Ros2Node {
    type Params = Ros2Params;
    type Ports = Ros2Ports;

    /// What the bridge forwards to ROS 2 may come from anywhere (diagnostics from every node,
    /// intents only across hosts): those inputs are external. Its outputs are what arrives
    /// from ROS 2: instructions, e-stop, velocity commands, intents or executed intents across
    /// hosts, and in hardware mode the robot state.
    fn ports(p: &Ros2Params) -> Vec<Port> {
        let t = &p.topics;
        let mut ports = vec![
            Port::input::<RobotState>("state", topics::ROBOT_STATE).external(),
            Port::input::<JointCommand>("command", topics::JOINT_COMMAND).external(),
            Port::input::<NodeStatus>("diagnostics", topics::DIAGNOSTICS).external(),
            Port::input::<EStop>("estop", topics::ESTOP).external(),
            Port::input::<IntentChunk>("chunks", topics::INTENT_CHUNK).external(),
            Port::input::<ExecutedIntent>("executed", topics::EXECUTED_INTENT).external(),
            Port::input::<InstructionStatus>("instruction_status", topics::INSTRUCTION_STATUS)
                .external(),
        ];
        let on = |s: &str| !s.is_empty();
        if on(&t.instruction) {
            ports.push(Port::output::<Instruction>(
                "instruction",
                topics::INSTRUCTION,
            ));
        }
        if on(&t.estop) {
            ports.push(Port::output::<EStop>("estop", topics::ESTOP));
        }
        if on(&t.cmd_vel) {
            ports.push(Port::output::<VelocityCommand>(
                "velocity",
                topics::VELOCITY_COMMAND,
            ));
        }
        if p.intent == IntentBridge::Receive && on(&t.intent) {
            ports.push(Port::output::<IntentChunk>("chunks", topics::INTENT_CHUNK));
        }
        if p.intent == IntentBridge::Send && on(&t.executed_intent) {
            ports.push(Port::output::<ExecutedIntent>(
                "executed",
                topics::EXECUTED_INTENT,
            ));
        }
        if p.hardware.is_some() {
            ports.push(Port::output::<RobotState>("state", topics::ROBOT_STATE));
        }
        ports
    }

    fn check(p: &Ros2Params, base: &Path) -> Result<(), ParamError> {
        crate::tf::check_urdf(&p.urdf, base)?;
        p.check().map_err(ParamError::from)
    }

    fn setup(p: Ros2Params, ctx: &mut NodeContext) -> anyhow::Result<(Self, Ros2Ports)> {
        let net = Network::resolve(&p.interface).map_err(|m| anyhow::anyhow!("interface: {m}"))?;
        let domain = p.domain();
        let ros_ctx = dds::context(domain, &net)?;
        let mut node = dds::node(&ros_ctx, &ctx.name().replace(['-', '.'], "_"))?;
        let sensor = dds::qos(p.sensor_reliable, p.depth);
        let command = dds::qos(p.command_reliable, p.depth);
        let t = &p.topics;
        let on = |s: &str| !s.is_empty();
        let hw_mode = p.hardware.is_some();

        // DDS endpoints (created here: the Node is needed mutably; subscriptions move to the
        // inbound thread).
        let pub_joint_states = on(&t.joint_states)
            .then(|| {
                dds::publisher::<daji_msgs::ros::JointState>(&mut node, &t.joint_states, &sensor)
            })
            .transpose()?;
        let pub_imu = on(&t.imu)
            .then(|| dds::publisher::<daji_msgs::ros::Imu>(&mut node, &t.imu, &sensor))
            .transpose()?;
        let pub_command = on(&t.joint_command)
            .then(|| {
                dds::publisher::<daji_msgs::ros::JointState>(&mut node, &t.joint_command, &command)
            })
            .transpose()?;
        let pub_lowcmd = on(&t.lowcmd)
            .then(|| dds::publisher::<daji_msgs::unitree::LowCmd>(&mut node, &t.lowcmd, &command))
            .transpose()?;
        let pub_diag = on(&t.diagnostics)
            .then(|| dds::publisher::<DiagnosticArray>(&mut node, &t.diagnostics, &command))
            .transpose()?;
        let pub_intent = (p.intent == IntentBridge::Send && on(&t.intent))
            .then(|| dds::publisher::<IntentChunkMsg>(&mut node, &t.intent, &command))
            .transpose()?;
        let pub_executed = (p.intent == IntentBridge::Receive && on(&t.executed_intent))
            .then(|| dds::publisher::<ExecutedIntentMsg>(&mut node, &t.executed_intent, &command))
            .transpose()?;
        // The robot model, as robot_state_publisher gives it: the URDF (meshes as file:// URIs
        // on this machine) and the fixed joints, both latched for late joiners; `/tf` per state.
        let base = daji_runtime::kind::graph_dir(&ctx.graph.file);
        let model = robot_model(&p, base)?;
        let latched_qos = dds::latched_qos();
        let (mut latched_description, mut latched_tf_static) = (None, None);
        if let Some((urdf, frames)) = &model {
            if on(&t.robot_description) {
                let pd =
                    dds::publisher::<StringMsg>(&mut node, &t.robot_description, &latched_qos)?;
                ros(&pd, StringMsg { data: urdf.clone() })
                    .map_err(|e| anyhow::anyhow!("{}: {e}", t.robot_description))?;
                latched_description = Some(pd);
            }
            if on(&t.tf_static) {
                let ps = dds::publisher::<TfMessage>(&mut node, &t.tf_static, &latched_qos)?;
                ros(&ps, tf_static_message(frames, wall_ns()))
                    .map_err(|e| anyhow::anyhow!("{}: {e}", t.tf_static))?;
                latched_tf_static = Some(ps);
            }
        }
        let pub_status = on(&t.instruction_status)
            .then(|| dds::publisher::<StringMsg>(&mut node, &t.instruction_status, &command))
            .transpose()?;
        let pub_tf = (model.is_some() && on(&t.tf))
            .then(|| dds::publisher::<TfMessage>(&mut node, &t.tf, &sensor))
            .transpose()?;
        let subs = Inbound {
            instruction: on(&t.instruction)
                .then(|| dds::subscription::<StringMsg>(&mut node, &t.instruction, &command))
                .transpose()?,
            estop: on(&t.estop)
                .then(|| dds::subscription::<BoolMsg>(&mut node, &t.estop, &command))
                .transpose()?,
            cmd_vel: on(&t.cmd_vel)
                .then(|| dds::subscription::<Twist>(&mut node, &t.cmd_vel, &command))
                .transpose()?,
            intent: (p.intent == IntentBridge::Receive && on(&t.intent))
                .then(|| dds::subscription::<IntentChunkMsg>(&mut node, &t.intent, &command))
                .transpose()?,
            executed: (p.intent == IntentBridge::Send && on(&t.executed_intent))
                .then(|| {
                    dds::subscription::<ExecutedIntentMsg>(&mut node, &t.executed_intent, &command)
                })
                .transpose()?,
            lowstate: hw_mode
                .then(|| dds::subscription::<LowState>(&mut node, &t.lowstate, &sensor))
                .transpose()?,
            topics: t.clone(),
        };
        let spinner = node
            .spinner()
            .map_err(|e| anyhow::anyhow!("ROS 2 spinner: {e:?}"))?;

        let stats: Arc<BTreeMap<&'static str, Counters>> = Arc::new(
            [
                "instruction",
                "estop",
                "cmd_vel",
                "intent",
                "executed_intent",
                "lowstate",
                "out",
            ]
            .into_iter()
            .map(|k| (k, Counters::default()))
            .collect(),
        );
        let mode_machine = Arc::new(AtomicU8::new(p.mode_machine));
        let graph = ctx.graph.name().to_string();
        let in_name = format!("{}-in", ctx.name());
        // The inbound thread's outputs, on the topics the graph gives them.
        let out_topic = |name: &str, default: &str| {
            ctx.port(name, Direction::Out)
                .map_or(default.to_string(), |p| p.topic.clone())
        };
        let out_topics = InboundTopics {
            instruction: out_topic("instruction", topics::INSTRUCTION),
            estop: out_topic("estop", topics::ESTOP),
            velocity: out_topic("velocity", topics::VELOCITY_COMMAND),
            chunks: out_topic("chunks", topics::INTENT_CHUNK),
            executed: out_topic("executed", topics::EXECUTED_INTENT),
            state: out_topic("state", topics::ROBOT_STATE),
        };
        let inbound = {
            let stats = stats.clone();
            let mm = mode_machine.clone();
            let (tx, rx) = std::sync::mpsc::channel::<anyhow::Result<()>>();
            let h = std::thread::Builder::new()
                .name("ros2-in".into())
                .spawn(move || {
                    run_inbound(&graph, &in_name, &out_topics, subs, spinner, stats, mm, tx)
                })?;
            // The inbound thread reports once its iceoryx2 ports are open.
            rx.recv_timeout(Duration::from_secs(10))
                .map_err(|_| anyhow::anyhow!("ROS 2 inbound thread did not start"))??;
            h
        };

        let ports = Ros2Ports {
            states: ctx.input("state")?,
            commands: ctx.input("command")?,
            diags: ctx.input("diagnostics")?,
            estops: ctx.input("estop")?,
            chunks: ctx.input("chunks")?,
            executed: ctx.input("executed")?,
            statuses: ctx.input("instruction_status")?,
            pub_joint_states,
            pub_imu,
            pub_command,
            pub_lowcmd,
            pub_diag,
            pub_intent,
            pub_executed,
            pub_tf,
            pub_status,
            _latched_description: latched_description,
            _latched_tf_static: latched_tf_static,
        };
        log::info!(
            "ROS 2 bridge on domain {domain}, network {net:?}, intent {:?}{}",
            p.intent,
            if hw_mode { ", HARDWARE mode" } else { "" }
        );
        let bridge = Ros2Node {
            dds: Some(node),
            inbound: Some(inbound),
            stats,
            mode_machine,
            mode_machine_default: p.mode_machine,
            hw: p.hardware.clone().map(Hardware::new),
            latch: CommandLatch::new(100_000_000, 2.0),
            last_state: None,
            state_period: if p.state_rate_hz > 0.0 {
                (1e9 / p.state_rate_hz) as u64
            } else {
                0
            },
            last_state_out: None,
            diag_period: if p.diagnostics_rate_hz > 0.0 {
                (1e9 / p.diagnostics_rate_hz) as u64
            } else {
                u64::MAX
            },
            last_diag: 0,
            statuses: BTreeMap::new(),
            shutdown_damping: false,
            frames: model.map(|m| m.1),
        };
        Ok((bridge, ports))
    }

    fn trigger<'p>(&self, ports: &'p Ros2Ports) -> Trigger<'p> {
        Trigger::Ports {
            inputs: vec![
                &ports.states,
                &ports.commands,
                &ports.diags,
                &ports.estops,
                &ports.chunks,
                &ports.executed,
                &ports.statuses,
            ],
            idle: Duration::from_millis(20),
            stale_after: None,
        }
    }

    fn step(&mut self, ports: &Ros2Ports, step: &mut Step) -> anyhow::Result<()> {
        let now = monotonic_ns();
        let out = &self.stats["out"];
        if let Some(h) = self.hw.as_mut() {
            h.mode_machine = self.mode_machine.load(Ordering::Relaxed);
        }
        while let Ok(Some(e)) = ports.estops.receive() {
            if e.engaged != 0 {
                if let Some(h) = self.hw.as_mut() {
                    log::error!("E-STOP: hardware latched to damping");
                    h.engage_estop();
                }
            }
        }
        while let Ok(Some(s)) = ports.states.receive() {
            let s = *s;
            self.last_state = Some(s);
            let due = self
                .last_state_out
                .is_none_or(|t| s.robot_time_ns.saturating_sub(t) >= self.state_period)
                || s.robot_time_ns < self.last_state_out.unwrap_or(0);
            if due {
                self.last_state_out = Some(s.robot_time_ns);
                if let Some(pj) = &ports.pub_joint_states {
                    count(out, ros(pj, s.to_joint_state()));
                }
                if let Some(pi) = &ports.pub_imu {
                    count(out, ros(pi, s.to_imu()));
                }
                if let Some(pt) = &ports.pub_tf {
                    let tf = tf_message(&s, self.frames.as_ref(), Joints::Moving);
                    count(out, ros(pt, tf));
                }
            }
            if let (Some(h), Some(pl)) = (self.hw.as_mut(), &ports.pub_lowcmd) {
                if let Some(c) = h.on_state(&s, now) {
                    count(out, ros(pl, c));
                }
            }
        }
        while let Ok(Some(c)) = ports.commands.receive() {
            let c = *c;
            if let Some(pc) = &ports.pub_command {
                count(out, ros(pc, c.to_joint_state()));
            }
            let Some(pl) = &ports.pub_lowcmd else {
                continue;
            };
            let low = match self.hw.as_mut() {
                Some(h) => h.on_command(&c, now),
                None => {
                    let st = self.last_state;
                    let (_, targets) = self.latch.update(Some(&c), now, || {
                        st.map_or([0.0; daji_msgs::NUM_JOINTS], |s| {
                            s.joints.q.map(|v| v as f64)
                        })
                    });
                    Some(lowcmd_from_targets(&targets, 0, self.mode_machine_default))
                }
            };
            if let Some(l) = low {
                count(out, ros(pl, l));
            }
        }
        while let Ok(Some(c)) = ports.chunks.receive() {
            if let Some(pi) = &ports.pub_intent {
                count(out, ros(pi, c.to_ros()));
            }
        }
        while let Ok(Some(e)) = ports.executed.receive() {
            if let Some(pe) = &ports.pub_executed {
                count(out, ros(pe, e.to_ros()));
            }
        }
        while let Ok(Some(st)) = ports.statuses.receive() {
            if let Some(ps) = &ports.pub_status {
                count(out, ros(ps, st.to_ros()));
            }
        }
        while let Ok(Some(s)) = ports.diags.receive() {
            self.statuses.insert(s.name(), *s);
        }
        if let Some(pd) = &ports.pub_diag {
            if now.saturating_sub(self.last_diag) >= self.diag_period && !self.statuses.is_empty() {
                self.last_diag = now;
                let arr = DiagnosticArray {
                    header: StdHeader {
                        stamp: Time::from_ns(wall_ns()),
                        frame_id: String::new(),
                    },
                    status: self.statuses.values().map(|s| s.to_ros()).collect(),
                };
                count(out, ros(pd, arr));
            }
        }
        let dropped: u64 = self
            .stats
            .values()
            .map(|c| c.dropped.load(Ordering::Relaxed))
            .sum();
        let recv: u64 = self
            .stats
            .values()
            .map(|c| c.received.load(Ordering::Relaxed))
            .sum();
        let crc = self.stats["lowstate"].dropped.load(Ordering::Relaxed);
        let health = if dropped > 0 || crc > 0 {
            NodeHealth::Warn
        } else {
            NodeHealth::Ok
        };
        step.telemetry.set_health(
            health,
            &format!(
                "in {recv} dropped {dropped} out {} failed {}",
                out.published.load(Ordering::Relaxed),
                out.publish_failed.load(Ordering::Relaxed)
            ),
        );
        if daji_runtime::signal::requested().is_some() {
            self.shutdown_damping = self.hw.is_some();
        }
        Ok(())
    }

    /// Hardware: damping commands for `exit_damping_s`; then the DDS node goes and the inbound
    /// thread ends.
    fn stop(&mut self, ports: &Ros2Ports, _: &mut NodeContext) -> anyhow::Result<()> {
        if self.shutdown_damping {
            if let (Some(h), Some(pl)) = (self.hw.as_mut(), &ports.pub_lowcmd) {
                let n = (h.p.exit_damping_s * h.p.control_hz).ceil() as u64;
                log::info!("hardware: shutdown, sending {n} damping commands");
                for _ in 0..n {
                    let _ = pl.publish(h.damping());
                    std::thread::sleep(Duration::from_secs_f64(1.0 / h.p.control_hz));
                }
            }
        }
        drop(self.dds.take());
        if let Some(h) = self.inbound.take() {
            let _ = h.join();
        }
        Ok(())
    }
}

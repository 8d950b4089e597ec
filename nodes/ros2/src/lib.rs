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

pub mod dds;
pub mod hardware;
pub mod types;

use std::collections::BTreeMap;
use std::path::Path;
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::Duration;

use daji_msgs::ros::{
    BoolMsg, DiagnosticArray, ExecutedIntentMsg, IntentChunkMsg, StdHeader, StringMsg, Time, Twist,
};
use daji_msgs::unitree::{lowcmd_from_targets, LowState};
use daji_msgs::{
    CommandLatch, EStop, ExecutedIntent, Instruction, IntentChunk, JointCommand, NodeHealth,
    NodeStatus, RobotState, VelocityCommand,
};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics, Transport};
use futures::StreamExt;
use serde::Deserialize;

use daji_runtime::kind::NodeKind;
use dds::Network;
use hardware::{Hardware, HardwareParams, StateIn};

/// Which way intent chunks cross ROS 2 (Flow and Act on two hosts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntentBridge {
    /// Intents stay on iceoryx2 (Flow and Act on this host).
    Off,
    /// This host runs Flow: chunks out, executed intents in.
    Send,
    /// This host runs Act: chunks in, executed intents out.
    Receive,
}

/// ROS 2 topic names; an empty name switches that topic off.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Topics {
    pub instruction: String,
    pub estop: String,
    pub cmd_vel: String,
    pub joint_states: String,
    pub imu: String,
    pub joint_command: String,
    pub lowcmd: String,
    pub diagnostics: String,
    pub intent: String,
    pub executed_intent: String,
    pub lowstate: String,
}

impl Default for Ros2Topics {
    fn default() -> Self {
        Self {
            instruction: "/daji/instruction".into(),
            estop: "/daji/estop".into(),
            cmd_vel: "/cmd_vel".into(),
            joint_states: "/joint_states".into(),
            imu: "/imu".into(),
            joint_command: "/daji/joint_command".into(),
            lowcmd: "/lowcmd".into(),
            diagnostics: "/diagnostics".into(),
            intent: "/daji/intent".into(),
            executed_intent: "/daji/executed_intent".into(),
            lowstate: "/lowstate".into(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Params {
    /// DDS domain; unset: `$ROS_DOMAIN_ID`, else 0.
    pub domain_id: Option<u16>,
    /// "lo" (default: nothing leaves the machine), an interface name, an IP address, or "all".
    pub interface: String,
    pub topics: Ros2Topics,
    /// Most `/joint_states` + `/imu` per second of robot time; 0 = every state.
    pub state_rate_hz: f64,
    /// `/diagnostics` per second.
    pub diagnostics_rate_hz: f64,
    /// Reliability of `/joint_states`, `/imu`: sensor data is best-effort by ROS convention.
    pub sensor_reliable: bool,
    /// Reliability of commands, instructions and intents.
    pub command_reliable: bool,
    /// Keep-last depth of every topic.
    pub depth: usize,
    pub intent: IntentBridge,
    /// `LowCmd.mode_machine` in simulation (hardware mode echoes the robot's).
    pub mode_machine: u8,
    /// Hardware mode: `/lowstate` replaces the simulator as the source of `RobotState`.
    pub hardware: Option<HardwareParams>,
}

impl Default for Ros2Params {
    fn default() -> Self {
        Self {
            domain_id: None,
            interface: "lo".into(),
            topics: Ros2Topics::default(),
            state_rate_hz: 50.0,
            diagnostics_rate_hz: 1.0,
            sensor_reliable: false,
            command_reliable: true,
            depth: 10,
            intent: IntentBridge::Off,
            mode_machine: 0,
            hardware: None,
        }
    }
}

impl Ros2Params {
    pub fn check(&self) -> Result<(), (String, String)> {
        if let Some(d) = self.domain_id {
            if d > 232 {
                return Err(("domain_id".into(), format!("expected 0..=232, found {d}")));
            }
        } else {
            dds::env_domain_id().map_err(|m| ("domain_id".into(), m))?;
        }
        Network::resolve(&self.interface).map_err(|m| ("interface".into(), m))?;
        for (k, v) in [
            ("state_rate_hz", self.state_rate_hz),
            ("diagnostics_rate_hz", self.diagnostics_rate_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((k.into(), format!("expected Hz ≥ 0, found {v}")));
            }
        }
        if !(1..=1000).contains(&self.depth) {
            return Err((
                "depth".into(),
                format!("expected 1..=1000, found {}", self.depth),
            ));
        }
        if let Some(h) = &self.hardware {
            h.check().map_err(|(k, m)| (format!("hardware.{k}"), m))?;
            if self.topics.lowstate.is_empty() || self.topics.lowcmd.is_empty() {
                return Err((
                    "topics".into(),
                    "hardware mode needs topics.lowstate and topics.lowcmd".into(),
                ));
            }
        }
        Ok(())
    }

    pub fn domain(&self) -> u16 {
        self.domain_id
            .unwrap_or_else(|| dds::env_domain_id().unwrap_or(0))
    }
}

pub const ROS2: NodeKind = NodeKind {
    name: "ros2",
    about: "ROS 2 bridge: instructions/e-stop/cmd_vel in; joint states, IMU, commands, /lowcmd, diagnostics out; intents across hosts; hardware mode (/lowstate)",
    check,
    run,
};

fn check(file: &Path, index: usize, params: &toml::Table) -> Result<(), ConfigError> {
    let p: Ros2Params = parse_params(file, index, params)?;
    p.check().map_err(|(k, m)| ConfigError {
        file: file.to_path_buf(),
        key: format!("node[{index}].params.{k}"),
        position: None,
        message: m,
    })
}

/// Per-topic counters shared by both threads (telemetry and logs).
#[derive(Default)]
struct Counters {
    received: AtomicU64,
    dropped: AtomicU64,
    published: AtomicU64,
    publish_failed: AtomicU64,
}

impl Counters {
    /// Counts a dropped message; logs the first ten, then every hundredth.
    fn drop_msg(&self, topic: &str, why: &dyn std::fmt::Display) {
        let n = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
        if n <= 10 || n.is_multiple_of(100) {
            log::warn!("{topic}: dropped message #{n}: {why}");
        }
    }
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: Ros2Params = ctx.params()?;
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
        .then(|| dds::publisher::<daji_msgs::ros::JointState>(&mut node, &t.joint_states, &sensor))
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
    let inbound = {
        let stats = stats.clone();
        let mm = mode_machine.clone();
        let (tx, rx) = std::sync::mpsc::channel::<anyhow::Result<()>>();
        let h = std::thread::Builder::new()
            .name("ros2-in".into())
            .spawn(move || run_inbound(&graph, &in_name, subs, spinner, stats, mm, tx))?;
        // The inbound thread reports once its iceoryx2 ports are open.
        rx.recv_timeout(Duration::from_secs(10))
            .map_err(|_| anyhow::anyhow!("ROS 2 inbound thread did not start"))??;
        h
    };

    let states = ctx
        .transport
        .subscriber::<RobotState>(topics::ROBOT_STATE)?;
    let commands = ctx
        .transport
        .subscriber::<JointCommand>(topics::JOINT_COMMAND)?;
    let diags = ctx
        .transport
        .subscriber::<NodeStatus>(topics::DIAGNOSTICS)?;
    let estops = ctx.transport.subscriber::<EStop>(topics::ESTOP)?;
    let chunks = ctx
        .transport
        .subscriber::<IntentChunk>(topics::INTENT_CHUNK)?;
    let executed = ctx
        .transport
        .subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)?;
    log::info!(
        "ROS 2 bridge on domain {domain}, network {net:?}, intent {:?}{}",
        p.intent,
        if hw_mode { ", HARDWARE mode" } else { "" }
    );
    ctx.ready();

    let out = &stats["out"];
    let publish = |r: Result<(), String>| match r {
        Ok(()) => {
            out.published.fetch_add(1, Ordering::Relaxed);
        }
        Err(e) => {
            let n = out.publish_failed.fetch_add(1, Ordering::Relaxed) + 1;
            if n <= 10 || n.is_multiple_of(100) {
                log::warn!("publish failed (#{n}): {e}");
            }
        }
    };
    fn ros<M>(p: &ros2_client::Publisher<M>, m: M) -> Result<(), String>
    where
        M: serde::Serialize + std::fmt::Debug,
    {
        p.publish(m).map_err(|e| format!("{e}"))
    }

    let mut hw = p.hardware.clone().map(Hardware::new);
    // Simulation: /lowcmd says what the simulated motors do, resolved by the same latch.
    let mut latch = CommandLatch::new(100_000_000, 2.0);
    let mut last_state: Option<RobotState> = None;
    let state_period = if p.state_rate_hz > 0.0 {
        (1e9 / p.state_rate_hz) as u64
    } else {
        0
    };
    let mut last_state_out: Option<u64> = None;
    let diag_period = if p.diagnostics_rate_hz > 0.0 {
        (1e9 / p.diagnostics_rate_hz) as u64
    } else {
        u64::MAX
    };
    let mut last_diag = 0u64;
    let mut statuses: BTreeMap<String, NodeStatus> = BTreeMap::new();
    let mut shutdown_damping = false;

    event_loop(
        &[
            states.listener(),
            commands.listener(),
            diags.listener(),
            estops.listener(),
            chunks.listener(),
            executed.listener(),
        ],
        Duration::from_millis(20),
        |_| {
            let now = monotonic_ns();
            if let Some(h) = hw.as_mut() {
                h.mode_machine = mode_machine.load(Ordering::Relaxed);
            }
            while let Ok(Some(e)) = estops.receive() {
                if e.engaged != 0 {
                    if let Some(h) = hw.as_mut() {
                        log::error!("E-STOP: hardware latched to damping");
                        h.engage_estop();
                    }
                }
            }
            while let Ok(Some(s)) = states.receive() {
                let s = *s;
                last_state = Some(s);
                let due = last_state_out
                    .is_none_or(|t| s.robot_time_ns.saturating_sub(t) >= state_period)
                    || s.robot_time_ns < last_state_out.unwrap_or(0);
                if due {
                    last_state_out = Some(s.robot_time_ns);
                    if let Some(pj) = &pub_joint_states {
                        publish(ros(pj, s.to_joint_state()));
                    }
                    if let Some(pi) = &pub_imu {
                        publish(ros(pi, s.to_imu()));
                    }
                }
                if let (Some(h), Some(pl)) = (hw.as_mut(), &pub_lowcmd) {
                    if let Some(c) = h.on_state(&s, now) {
                        publish(ros(pl, c));
                    }
                }
            }
            while let Ok(Some(c)) = commands.receive() {
                let c = *c;
                if let Some(pc) = &pub_command {
                    publish(ros(pc, c.to_joint_state()));
                }
                let Some(pl) = &pub_lowcmd else { continue };
                let low = match hw.as_mut() {
                    Some(h) => h.on_command(&c, now),
                    None => {
                        let st = last_state;
                        let (_, targets) = latch.update(Some(&c), now, || {
                            st.map_or([0.0; daji_msgs::NUM_JOINTS], |s| {
                                s.joints.q.map(|v| v as f64)
                            })
                        });
                        Some(lowcmd_from_targets(&targets, 0, p.mode_machine))
                    }
                };
                if let Some(l) = low {
                    publish(ros(pl, l));
                }
            }
            while let Ok(Some(c)) = chunks.receive() {
                if let Some(pi) = &pub_intent {
                    publish(ros(pi, c.to_ros()));
                }
            }
            while let Ok(Some(e)) = executed.receive() {
                if let Some(pe) = &pub_executed {
                    publish(ros(pe, e.to_ros()));
                }
            }
            while let Ok(Some(s)) = diags.receive() {
                statuses.insert(s.name(), *s);
            }
            if let Some(pd) = &pub_diag {
                if now.saturating_sub(last_diag) >= diag_period && !statuses.is_empty() {
                    last_diag = now;
                    let arr = DiagnosticArray {
                        header: StdHeader {
                            stamp: Time::from_ns(wall_ns()),
                            frame_id: String::new(),
                        },
                        status: statuses.values().map(|s| s.to_ros()).collect(),
                    };
                    publish(ros(pd, arr));
                }
            }
            let dropped: u64 = stats
                .values()
                .map(|c| c.dropped.load(Ordering::Relaxed))
                .sum();
            let recv: u64 = stats
                .values()
                .map(|c| c.received.load(Ordering::Relaxed))
                .sum();
            let crc = stats["lowstate"].dropped.load(Ordering::Relaxed);
            let health = if dropped > 0 || crc > 0 {
                NodeHealth::Warn
            } else {
                NodeHealth::Ok
            };
            ctx.telemetry.set_health(
                health,
                &format!(
                    "in {recv} dropped {dropped} out {} failed {}",
                    out.published.load(Ordering::Relaxed),
                    out.publish_failed.load(Ordering::Relaxed)
                ),
            );
            if daji_runtime::signal::requested().is_some() {
                shutdown_damping = hw.is_some();
            }
            ctx.keep_running()
        },
    )?;

    if shutdown_damping {
        if let (Some(h), Some(pl)) = (hw.as_mut(), &pub_lowcmd) {
            let n = (h.p.exit_damping_s * h.p.control_hz).ceil() as u64;
            log::info!("hardware: shutdown, sending {n} damping commands");
            for _ in 0..n {
                let _ = pl.publish(h.damping());
                std::thread::sleep(Duration::from_secs_f64(1.0 / h.p.control_hz));
            }
        }
    }
    drop(node);
    let _ = inbound.join();
    Ok(())
}

/// The DDS subscriptions the inbound thread serves.
struct Inbound {
    instruction: Option<ros2_client::Subscription<StringMsg>>,
    estop: Option<ros2_client::Subscription<BoolMsg>>,
    cmd_vel: Option<ros2_client::Subscription<Twist>>,
    intent: Option<ros2_client::Subscription<IntentChunkMsg>>,
    executed: Option<ros2_client::Subscription<ExecutedIntentMsg>>,
    lowstate: Option<ros2_client::Subscription<LowState>>,
    topics: Ros2Topics,
}

/// Serves one subscription: each decoded message goes to `handle`, which returns why it was
/// refused; decode errors and refusals are counted and logged, and the loop goes on.
async fn serve<M: 'static + serde::de::DeserializeOwned>(
    sub: Option<ros2_client::Subscription<M>>,
    topic: String,
    counters: &Counters,
    mut handle: impl FnMut(M) -> Result<(), String>,
) {
    let Some(sub) = sub else {
        return std::future::pending().await;
    };
    let stream = sub.async_stream();
    futures::pin_mut!(stream);
    while let Some(r) = stream.next().await {
        counters.received.fetch_add(1, Ordering::Relaxed);
        match r {
            Ok((m, _info)) => {
                if let Err(why) = handle(m) {
                    counters.drop_msg(&topic, &why);
                }
            }
            Err(e) => counters.drop_msg(&topic, &format!("does not decode: {e:?}")),
        }
    }
}

fn run_inbound(
    graph: &str,
    name: &str,
    subs: Inbound,
    spinner: ros2_client::Spinner,
    stats: Arc<BTreeMap<&'static str, Counters>>,
    mode_machine: Arc<AtomicU8>,
    started: std::sync::mpsc::Sender<anyhow::Result<()>>,
) {
    let setup = || -> anyhow::Result<_> {
        let t = Transport::new(graph, name)?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()?;
        Ok((t, rt))
    };
    let (t, rt) = match setup() {
        Ok(x) => x,
        Err(e) => {
            let _ = started.send(Err(e));
            return;
        }
    };
    let ports = (|| -> anyhow::Result<_> {
        Ok((
            t.publisher::<Instruction>(topics::INSTRUCTION)?,
            t.publisher::<EStop>(topics::ESTOP)?,
            t.publisher::<VelocityCommand>(topics::VELOCITY_COMMAND)?,
            t.publisher::<IntentChunk>(topics::INTENT_CHUNK)?,
            t.publisher::<ExecutedIntent>(topics::EXECUTED_INTENT)?,
            subs.lowstate
                .is_some()
                .then(|| t.publisher::<RobotState>(topics::ROBOT_STATE))
                .transpose()?,
        ))
    })();
    let (p_instr, p_estop, p_vel, p_chunk, p_exec, p_state) = match ports {
        Ok(x) => x,
        Err(e) => {
            let _ = started.send(Err(e));
            return;
        }
    };
    let _ = started.send(Ok(()));
    let Inbound {
        instruction,
        estop,
        cmd_vel,
        intent,
        executed,
        lowstate,
        topics: tn,
    } = subs;
    let seq = Rc::new(std::cell::Cell::new(0u64));
    let next = {
        let seq = seq.clone();
        move || {
            seq.set(seq.get() + 1);
            seq.get()
        }
    };
    let iox = |r: Result<u64, daji_runtime::transport::TransportError>| {
        r.map(|_| ()).map_err(|e| format!("iceoryx2: {e}"))
    };
    let mut state_in = StateIn::new();
    let local = tokio::task::LocalSet::new();
    local.block_on(&rt, async {
        let mut instr_log = daji_runtime::logging::RateLimited::new(Duration::from_secs(1));
        let instr = serve(
            instruction,
            tn.instruction.clone(),
            &stats["instruction"],
            |m| {
                // Each message is a new instruction (id = arrival time); Flow applies its rule.
                let now = wall_ns();
                let i = Instruction::from_ros(&m, now, next(), now).map_err(|e| {
                    let shown: String = m.data.chars().take(40).collect();
                    format!("instruction refused ({e}): {shown:?}…")
                })?;
                // At most one line a second: a sender in a loop must not flood the log.
                if let Some(held) = instr_log.allow(monotonic_ns()) {
                    match held {
                        0 => log::info!("instruction {:?}", i.text().unwrap_or_default()),
                        n => log::info!(
                            "instruction {:?} ({n} more since the last line)",
                            i.text().unwrap_or_default()
                        ),
                    }
                }
                iox(p_instr.publish(&i))
            },
        );
        let stop = serve(estop, tn.estop.clone(), &stats["estop"], |m| {
            if !m.data {
                return Err("false: the e-stop stays latched until the graph restarts".into());
            }
            log::error!("E-STOP from ROS 2");
            iox(p_estop.publish_with(|e| {
                e.header = daji_msgs::Header::new::<EStop>(next(), monotonic_ns());
                e.engaged = 1;
            }))
        });
        let vel = serve(cmd_vel, tn.cmd_vel.clone(), &stats["cmd_vel"], |m| {
            let mut v = VelocityCommand::from_ros(&m);
            if !v.is_finite() {
                return Err("non-finite velocity".into());
            }
            v.header = daji_msgs::Header::new::<VelocityCommand>(next(), monotonic_ns());
            iox(p_vel.publish(&v))
        });
        let chunk = serve(intent, tn.intent.clone(), &stats["intent"], |m| {
            let c = IntentChunk::from_ros(&m).map_err(|e| e.to_string())?;
            if !c.is_finite() {
                return Err(format!("chunk {} holds a non-finite latent", c.chunk_index));
            }
            iox(p_chunk.publish(&c))
        });
        let exec = serve(
            executed,
            tn.executed_intent.clone(),
            &stats["executed_intent"],
            |m| {
                let e = ExecutedIntent::from_ros(&m).map_err(|e| e.to_string())?;
                iox(p_exec.publish(&e))
            },
        );
        let low = serve(lowstate, tn.lowstate.clone(), &stats["lowstate"], |m| {
            let now = monotonic_ns();
            let mut st = state_in.convert(&m, now)?;
            mode_machine.store(m.mode_machine, Ordering::Relaxed);
            st.header = daji_msgs::Header::new::<RobotState>(st.tick, now);
            match &p_state {
                Some(p) => iox(p.publish(&st)),
                None => Ok(()),
            }
        });
        // The spinner ends when the outbound thread drops the ROS 2 node (at shutdown).
        tokio::select! {
            _ = spinner.spin() => {}
            _ = instr => {}
            _ = stop => {}
            _ = vel => {}
            _ = chunk => {}
            _ = exec => {}
            _ = low => {}
        }
    });
}

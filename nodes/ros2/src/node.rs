//! The `ros2` node: opens the iceoryx2 ports and the DDS publishers, runs the inbound thread
//! and forwards every outbound message, counting what it drops.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::Duration;

use daji_msgs::ros::{
    BoolMsg, DiagnosticArray, ExecutedIntentMsg, IntentChunkMsg, StdHeader, StringMsg, Time, Twist,
};
use daji_msgs::unitree::{lowcmd_from_targets, LowState};
use daji_msgs::{
    CommandLatch, EStop, ExecutedIntent, IntentChunk, JointCommand, NodeHealth, NodeStatus,
    RobotState,
};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};

use crate::counters::{wall_ns, Counters};
use crate::dds::{self, Network};
use crate::hardware::Hardware;
use crate::inbound::{run_inbound, Inbound};
use crate::params::{IntentBridge, Ros2Params};
use daji_runtime::kind::NodeKind;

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

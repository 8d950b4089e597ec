//! `sim`: the MuJoCo G1 as a node — reads `JointCommand`, writes `RobotState`.
//!
//! - realtime: a periodic task at the control rate; each tick applies the newest command
//!   (none for `command_timeout_s` → damping), advances `decimation` physics steps and publishes
//!   the state. With `wait_for_first_command` (default) physics starts with the first valid
//!   command, as a robot on a gantry waits for its controller.
//! - lockstep: publishes state tick k, waits for the command computed from it
//!   (`state_tick == k`), then advances exactly one tick. While waiting it republishes state k
//!   every 100 ms, so a controller that starts later still gets it.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Duration;

use crate::{AppliedMode, G1Model, G1Sim, SimConfig, SimMode};
use daji_msgs::{JointCommand, NodeHealth, RobotState};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::{self, run_periodic, PeriodicOptions};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics, Publisher};

use daji_runtime::kind::NodeKind;

pub const SIM: NodeKind = NodeKind {
    name: "sim",
    about: "MuJoCo Unitree G1: JointCommand in, RobotState out (realtime or lockstep)",
    check,
    run,
};

/// The parameters of a graph's `sim` node (the first, or the one named `name`) with the
/// model path made absolute, for tools that run the sim in-process (eval, render, benches).
pub fn graph_sim_config(
    graph: &daji_runtime::config::Graph,
    name: Option<&str>,
) -> anyhow::Result<SimConfig> {
    let (index, node) = graph
        .config
        .nodes
        .iter()
        .enumerate()
        .find(|(_, n)| name.map_or(n.kind == "sim", |x| n.name == x))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no sim node{}",
                graph.file.display(),
                name.map_or(String::new(), |x| format!(" named {x:?}"))
            )
        })?;
    let mut cfg: SimConfig = parse_params(&graph.file, index, &node.params)?;
    cfg.model = daji_runtime::kind::graph_dir(&graph.file).join(&cfg.model);
    Ok(cfg)
}

/// Parses the params and loads the model, so a bad model path or joint fails `daji launch`
/// before anything starts.
fn check(file: &Path, index: usize, params: &toml::Table) -> Result<(), ConfigError> {
    let cfg: SimConfig = parse_params(file, index, params)?;
    let err = |key: String, message: String| ConfigError {
        file: file.to_path_buf(),
        key,
        position: None,
        message,
    };
    cfg.check()
        .map_err(|(k, m)| err(format!("node[{index}].params.{k}"), m))?;
    G1Model::load(&cfg, daji_runtime::kind::graph_dir(file))
        .map_err(|e| err(format!("node[{index}].params.model"), e.to_string()))?;
    Ok(())
}

fn describe(mode: AppliedMode) -> (NodeHealth, &'static str) {
    match mode {
        AppliedMode::Normal => (NodeHealth::Ok, "tracking commands"),
        AppliedMode::Hold => (NodeHealth::Ok, "holding"),
        AppliedMode::Damping => (NodeHealth::Ok, "damping (commanded)"),
        AppliedMode::EStop => (NodeHealth::Error, "E-STOP latched: damping"),
        AppliedMode::NoCommand => (
            NodeHealth::Warn,
            "no command within command_timeout_s: damping",
        ),
    }
}

/// Below this the pelvis is on the ground: the robot fell (standing ≈ 0.75 m).
const DOWN_Z: f64 = 0.35;

fn publish_state(sim: &G1Sim, publisher: &Publisher<RobotState>) -> anyhow::Result<()> {
    let state = sim.state();
    publisher.publish_with(|s| {
        let header = s.header;
        *s = state;
        s.header = header;
    })?;
    Ok(())
}

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let cfg: SimConfig = ctx.params()?;
    let mut sim = G1Sim::new(&cfg, daji_runtime::kind::graph_dir(&ctx.graph.file))?;
    let state_pub = ctx.transport.publisher::<RobotState>(topics::ROBOT_STATE)?;
    let cmd_sub = ctx
        .transport
        .subscriber::<JointCommand>(topics::JOINT_COMMAND)?;
    log::info!(
        "{} loaded, {} mode, {} Hz control, physics dt {} s × {}",
        sim.config().model.display(),
        if cfg.mode == SimMode::Lockstep {
            "lockstep"
        } else {
            "realtime"
        },
        1e9 / cfg.control_period_ns() as f64,
        cfg.physics_dt,
        cfg.decimation
    );
    publish_state(&sim, &state_pub)?;
    ctx.ready();
    let mut last_mode = None;
    // A fallen robot is an error whatever the commands do (the simulator knows the pelvis).
    let mut report =
        |mode: AppliedMode, tel: &mut daji_runtime::telemetry::Telemetry, sim: &G1Sim| {
            let down = sim.pelvis_height() < DOWN_Z;
            if last_mode != Some((mode, down)) {
                let (h, m) = describe(mode);
                if down {
                    let m = format!("robot down (pelvis {:.2} m), {m}", sim.pelvis_height());
                    tel.set_health(NodeHealth::Error, &m);
                    log::error!("tick {}: {m}", sim.tick_count());
                } else {
                    tel.set_health(h, m);
                    if last_mode.is_some() || mode != AppliedMode::NoCommand {
                        log::info!("tick {}: {m}", sim.tick_count());
                    }
                }
                last_mode = Some((mode, down));
            }
        };
    let mut failure = None;
    match cfg.mode {
        SimMode::Realtime => {
            let mut started = false;
            let opts = PeriodicOptions {
                period_ns: cfg.control_period_ns(),
                spin_max_ns: ctx.config.rt.spin_max_us as u64 * 1000,
            };
            run_periodic(opts, &mut ctx.telemetry, |tick, tel| {
                let cmd = match cmd_sub.latest() {
                    Ok(c) => c,
                    Err(e) => {
                        log::warn!("{e}");
                        None
                    }
                };
                if cfg.wait_for_first_command && !started {
                    match &cmd {
                        Some(c) if c.is_valid() => started = true,
                        _ => {
                            let _ = publish_state(&sim, &state_pub);
                            return ControlFlow::Continue(());
                        }
                    }
                }
                let mode = sim.tick(cmd.as_ref(), tick.wake_ns);
                report(mode, tel, &sim);
                if let Err(e) = publish_state(&sim, &state_pub) {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
                ControlFlow::Continue(())
            });
        }
        SimMode::Lockstep => {
            let mut last_publish = executor::monotonic_ns();
            let mut stale = 0u64;
            event_loop(&[cmd_sub.listener()], Duration::from_millis(100), |_| {
                loop {
                    let cmd = match cmd_sub.receive() {
                        Ok(Some(c)) => *c,
                        Ok(None) => break,
                        Err(e) => {
                            log::warn!("{e}");
                            continue;
                        }
                    };
                    if cmd.state_tick != sim.tick_count() {
                        stale += 1;
                        continue;
                    }
                    let t0 = executor::monotonic_ns();
                    let sim_ns = (sim.sim_time() * 1e9).round() as u64;
                    let mode = sim.tick(Some(&cmd), sim_ns);
                    report(mode, &mut ctx.telemetry, &sim);
                    if let Err(e) = publish_state(&sim, &state_pub) {
                        failure = Some(e);
                        return ControlFlow::Break(());
                    }
                    last_publish = executor::monotonic_ns();
                    ctx.telemetry.record_compute(last_publish - t0);
                }
                let now = executor::monotonic_ns();
                if now - last_publish >= 100_000_000 {
                    // Nobody answered: offer the same state again.
                    if let Err(e) = publish_state(&sim, &state_pub) {
                        failure = Some(e);
                        return ControlFlow::Break(());
                    }
                    last_publish = now;
                }
                ctx.telemetry.status.skipped_periods = stale;
                ctx.keep_running()
            })?;
        }
    }
    log::info!(
        "stopped at tick {} (t = {:.2} s, pelvis z {:.3} m, {} commands refused)",
        sim.tick_count(),
        sim.sim_time(),
        sim.pelvis_height(),
        sim.rejected_commands()
    );
    ctx.telemetry.set_health(NodeHealth::Stopping, "stopped");
    ctx.telemetry.maybe_publish(true);
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

//! The `act` node: subscribes to states, chunks and e-stop, answers each state (periodic or
//! on arrival), reports the executed intent and runs the hot-standby protocol.

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Duration;

use daji_msgs::{EStop, ExecutedIntent, IntentChunk, JointCommand, NodeHealth, RobotState};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::{self, run_periodic, PeriodicOptions};
use daji_runtime::kind::NodeKind;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};

use super::controller::ActController;
use super::hot_standby;
use super::inputs::{drain_inputs, log_stop, tick_health};
use super::params::{ActParams, Trigger};
use super::ActModel;
use crate::intent::IntentSource;

pub const ACT: NodeKind = NodeKind {
    name: "act",
    about: "DAJI-Act: IntentChunk + RobotState → JointCommand at 50 Hz, with the safety layer",
    check,
    run,
};

/// Parses the params, loads the model (shape checks) and the URDF limits, so a bad model
/// fails `daji launch` before anything starts.
fn check(file: &Path, index: usize, params: &toml::Table) -> Result<(), ConfigError> {
    let p: ActParams = parse_params(file, index, params)?;
    let err = |key: &str, message: String| ConfigError {
        file: file.to_path_buf(),
        key: format!("node[{index}].params.{key}"),
        position: None,
        message,
    };
    p.check().map_err(|(k, m)| err(&k, m))?;
    let base = daji_runtime::kind::graph_dir(file);
    ActModel::load(&base.join(&p.model)).map_err(|e| err("model", e.to_string()))?;
    let urdf_path = base.join(&p.urdf);
    let urdf = std::fs::read_to_string(&urdf_path)
        .map_err(|e| err("urdf", format!("{}: {e}", urdf_path.display())))?;
    crate::kinematics::joint_limits(&urdf)
        .map_err(|e| err("urdf", format!("{}: {e}", urdf_path.display())))?;
    Ok(())
}

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let params: ActParams = ctx.params()?;
    let mut ctl = ActController::load(
        params.clone(),
        daji_runtime::kind::graph_dir(&ctx.graph.file),
    )?;
    if ctl.model.manifest.trained {
        log::info!("model {}", ctl.model.describe());
    } else {
        log::warn!("model {} — it has not been trained", ctl.model.describe());
    }
    log::info!(
        "{} trigger, {} Hz, kernels {}, {} weights, rate limit {:.3} rad/tick",
        match params.trigger {
            Trigger::Periodic => "periodic",
            Trigger::State => "per-state",
        },
        ctl.model.manifest.robot.control_hz,
        crate::nn::kernel_name(),
        if ctl.model.net.is_f16() { "f16" } else { "f32" },
        ctl.safety.max_step()
    );
    let states = ctx
        .transport
        .subscriber::<RobotState>(topics::ROBOT_STATE)?;
    let chunks = ctx
        .transport
        .subscriber::<IntentChunk>(topics::INTENT_CHUNK)?;
    let estop = ctx.transport.subscriber::<EStop>(topics::ESTOP)?;
    let commands = ctx
        .transport
        .publisher::<JointCommand>(topics::JOINT_COMMAND)?;
    let executed = ctx
        .transport
        .publisher::<ExecutedIntent>(topics::EXECUTED_INTENT)?;
    if params.hot_standby {
        let peers = ctx
            .transport
            .subscriber::<JointCommand>(topics::JOINT_COMMAND)?;
        ctx.ready();
        let ports = hot_standby::Ports {
            states,
            chunks,
            estop,
            commands,
            executed,
            peers,
        };
        return hot_standby::run(&mut ctx, &mut ctl, &ports);
    }
    ctx.ready();

    let state_timeout = params.state_timeout_ms * 1_000_000;
    let mut last_state: Option<(RobotState, u64)> = None;
    let mut last_fallback = 0u64;
    let mut pending: Option<(RobotState, u64)> = None;
    let mut failure: Option<anyhow::Error> = None;
    let health = std::cell::Cell::new(NodeHealth::Ok);

    let drain_inputs = |ctl: &mut ActController| drain_inputs(ctl, &estop, &chunks);

    let answer = |ctl: &mut ActController,
                  state: &RobotState,
                  tel: &mut daji_runtime::telemetry::Telemetry|
     -> anyhow::Result<()> {
        let t0 = executor::monotonic_ns();
        let tick = ctl.tick(state);
        let cmd = tick.command;
        commands.publish(&cmd)?;
        let e = tick.executed(state);
        executed.publish(&e)?;
        tel.record_compute(executor::monotonic_ns() - t0);
        let h = tick_health(ctl, tick.source);
        if h.0 != health.get() {
            health.set(h.0);
            tel.set_health(h.0, h.1);
            log::info!("tick {}: {}", state.tick, h.1);
        }
        Ok(())
    };

    let send_fallback = |ctl: &mut ActController, tick: u64| -> anyhow::Result<()> {
        let cmd = ctl.fallback(tick).command;
        commands.publish(&cmd)?;
        Ok(())
    };

    match params.trigger {
        Trigger::State => {
            let wait_ns = params.wait_for_intent_ms * 1_000_000;
            let mut last_waiting = 0u64;
            let mut answered: Option<(u64, u64)> = None;
            let publish_waiting = |s: &RobotState| -> anyhow::Result<()> {
                let mut e: ExecutedIntent = daji_msgs::Message::zeroed();
                e.tick = s.tick;
                e.robot_time_ns = s.robot_time_ns;
                e.source = IntentSource::Waiting as u32;
                executed.publish(&e)?;
                Ok(())
            };
            event_loop(
                &[states.listener(), chunks.listener(), estop.listener()],
                Duration::from_millis(5),
                |_| {
                    let now = executor::monotonic_ns();
                    if drain_inputs(&mut ctl) {
                        let tick = last_state.map_or(0, |s| s.0.tick);
                        if let Err(e) = send_fallback(&mut ctl, tick) {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                    }
                    if let Some((s, since)) = pending {
                        // Keep telling the generator what we wait for (one that starts
                        // later learns the clock from this).
                        if now - last_waiting >= 100_000_000 {
                            last_waiting = now;
                            if let Err(e) = publish_waiting(&s) {
                                failure = Some(e);
                                return ControlFlow::Break(());
                            }
                        }
                        if ctl.has_latent(s.robot_time_ns)
                            || now - since >= wait_ns
                            || ctl.estopped()
                        {
                            pending = None;
                            if let Err(e) = answer(&mut ctl, &s, &mut ctx.telemetry) {
                                failure = Some(e);
                                return ControlFlow::Break(());
                            }
                        }
                    }
                    while pending.is_none() {
                        let s = match states.receive() {
                            Ok(Some(s)) => *s,
                            Ok(None) => break,
                            Err(e) => {
                                log::warn!("robot state: {e}");
                                continue;
                            }
                        };
                        last_state = Some((s, now));
                        // A lockstep sim re-offers the state it waits on: answer each once.
                        if answered == Some((s.tick, s.robot_time_ns)) {
                            continue;
                        }
                        answered = Some((s.tick, s.robot_time_ns));
                        if wait_ns > 0 && !ctl.estopped() && !ctl.has_latent(s.robot_time_ns) {
                            if let Err(e) = publish_waiting(&s) {
                                failure = Some(e);
                                return ControlFlow::Break(());
                            }
                            last_waiting = now;
                            pending = Some((s, now));
                            break;
                        }
                        if let Err(e) = answer(&mut ctl, &s, &mut ctx.telemetry) {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                    }
                    if let Some((s, at)) = last_state {
                        let quiet = now.saturating_sub(at);
                        if pending.is_none()
                            && quiet > state_timeout
                            && now - last_fallback >= ctl.dt_ns()
                        {
                            if last_fallback < at {
                                log::warn!("no robot state for {} ms: damping", quiet / 1_000_000);
                                ctx.telemetry
                                    .set_health(NodeHealth::Warn, "state stale: damping");
                                health.set(NodeHealth::Warn);
                            }
                            last_fallback = now;
                            if let Err(e) = send_fallback(&mut ctl, s.tick) {
                                failure = Some(e);
                                return ControlFlow::Break(());
                            }
                        }
                    }
                    ctx.keep_running()
                },
            )?;
        }
        Trigger::Periodic => {
            let opts = PeriodicOptions {
                period_ns: ctl.dt_ns(),
                spin_max_ns: ctx.config.rt.spin_max_us as u64 * 1000,
            };
            let mut answered: Option<u64> = None;
            // A state stream at our own rate on another clock (a simulator, a 50 Hz bridge)
            // drifts across our release times; waiting up to half a period for the state we
            // have not answered yet keeps us from skipping one whenever two land in a period.
            let fresh_wait_ns = ctl.dt_ns() / 2;
            run_periodic(opts, &mut ctx.telemetry, |tick, tel| {
                drain_inputs(&mut ctl);
                states.clear_wakeups();
                let mut now = executor::monotonic_ns();
                loop {
                    match states.latest() {
                        Ok(Some(s)) => last_state = Some((s, now)),
                        Ok(None) => {}
                        Err(e) => log::warn!("robot state: {e}"),
                    }
                    let answered_it = last_state.is_some_and(|(s, _)| answered == Some(s.tick));
                    let left = (tick.wake_ns + fresh_wait_ns).saturating_sub(now);
                    if !answered_it || ctl.estopped() || left == 0 {
                        break;
                    }
                    states.wait(Duration::from_nanos(left));
                    let woke = executor::monotonic_ns();
                    tel.record_wait(woke - now);
                    now = woke;
                }
                drain_inputs(&mut ctl);
                let Some((s, at)) = last_state else {
                    return ControlFlow::Continue(());
                };
                let stale = now - at > state_timeout;
                if !stale && !ctl.estopped() && answered == Some(s.tick) {
                    // No new state this period: the robot keeps the last command, and the
                    // history gets no duplicate frame.
                    return ControlFlow::Continue(());
                }
                answered = Some(s.tick);
                let r = if stale || ctl.estopped() {
                    if last_fallback < at && !ctl.estopped() {
                        log::warn!("no robot state for {} ms: damping", (now - at) / 1_000_000);
                        tel.set_health(NodeHealth::Warn, "state stale: damping");
                        health.set(NodeHealth::Warn);
                    }
                    last_fallback = now;
                    send_fallback(&mut ctl, s.tick)
                } else {
                    answer(&mut ctl, &s, tel)
                };
                if let Err(e) = r {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
                ControlFlow::Continue(())
            });
        }
    }
    log_stop(&ctl);
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

//! A controller that answers each state with one command, and the node loop that runs one
//! (the posture and onnx-policy nodes). The evaluation drives the same controllers in-process through
//! `daji_offline::evaluated::Evaluated`, which extends this trait.

use std::ops::ControlFlow;
use std::time::Duration;

use daji_msgs::{JointCommand, NodeHealth, RobotState, VelocityCommand};
use daji_runtime::executor;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};

pub trait Controller {
    fn name(&self) -> String;
    /// A new episode starts (the robot was reset).
    fn reset(&mut self);
    /// Velocity command (vx, vy, yaw rate); controllers that cannot follow one ignore it.
    fn set_command(&mut self, _cmd: [f64; 3]) -> Result<(), String> {
        Ok(())
    }
    /// The command answering `state`.
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String>;
}

/// Runs `ctl` as a node: every `RobotState` is answered with one `JointCommand` carrying its
/// tick (so the same node drives a realtime robot and a lockstep sim), `VelocityCommand`s are
/// passed on, and a state older than the previous one (a reset robot) starts a new episode.
/// A step that fails sends nothing: the robot's command timeout takes over.
pub fn run_controller_node(mut ctx: NodeContext, ctl: &mut dyn Controller) -> anyhow::Result<()> {
    let states = ctx
        .transport
        .subscriber::<RobotState>(topics::ROBOT_STATE)?;
    let velocity = ctx
        .transport
        .subscriber::<VelocityCommand>(topics::VELOCITY_COMMAND)?;
    let out = ctx
        .transport
        .publisher::<JointCommand>(topics::JOINT_COMMAND)?;
    log::info!("{} ready", ctl.name());
    ctx.ready();
    let mut last_time: Option<u64> = None;
    let mut last_velocity = None;
    let mut failure = None;
    event_loop(
        &[states.listener(), velocity.listener()],
        Duration::from_millis(100),
        |_| {
            while let Ok(Some(v)) = velocity.receive() {
                let cmd = [v.vx as f64, v.vy as f64, v.yaw_rate as f64];
                match ctl.set_command(cmd) {
                    Ok(()) if last_velocity != Some(cmd) => log::info!("velocity command {cmd:?}"),
                    Ok(()) => {}
                    Err(e) => log::warn!("{e}; keeping the previous command"),
                }
                last_velocity = Some(cmd);
            }
            loop {
                let state = match states.receive() {
                    Ok(Some(s)) => *s,
                    Ok(None) => break,
                    Err(e) => {
                        log::warn!("{e}");
                        continue;
                    }
                };
                let t0 = executor::monotonic_ns();
                if last_time.is_some_and(|t| state.robot_time_ns < t) {
                    ctl.reset();
                }
                last_time = Some(state.robot_time_ns);
                match ctl.step(&state) {
                    Ok(cmd) => {
                        if let Err(e) = out.publish_with(|c| {
                            let h = c.header;
                            *c = cmd;
                            c.header = h;
                        }) {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                        ctx.telemetry.record_compute(executor::monotonic_ns() - t0);
                    }
                    Err(e) => {
                        ctx.telemetry.set_health(NodeHealth::Warn, &e);
                        log::warn!("tick {}: {e}", state.tick);
                    }
                }
            }
            ctx.keep_running()
        },
    )?;
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}

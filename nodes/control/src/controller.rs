//! A controller that answers each state with one command, and the node loop that runs one
//! (the posture and onnx-policy nodes). The evaluation drives the same controllers in-process through
//! `daji_offline::evaluated::Evaluated`, which extends this trait.

use std::time::Duration;

use daji_msgs::{JointCommand, NodeHealth, RobotState, VelocityCommand};
use daji_runtime::node::NodeContext;
use daji_runtime::runner::{Step, Trigger};
use daji_runtime::transport::{topics, Publisher, Subscriber};
use daji_runtime::wiring::Port;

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

/// A [`Controller`] as a node: every `RobotState` is answered with one `JointCommand` carrying
/// its tick (so the same node drives a realtime robot and a lockstep sim), `VelocityCommand`s
/// are passed on, and a state older than the previous one (a reset robot) starts a new
/// episode. A step that fails sends nothing: the robot's command timeout takes over. The
/// posture and onnx-policy kinds implement [`daji_runtime::runner::Node`] on it.
pub struct ControllerNode<C> {
    pub ctl: C,
    last_time: Option<u64>,
    last_velocity: Option<[f64; 3]>,
}

/// The ports of a state → command node.
pub struct StatePorts {
    states: Subscriber<RobotState>,
    velocity: Subscriber<VelocityCommand>,
    out: Publisher<JointCommand>,
}

impl StatePorts {
    /// States and velocity commands (from outside the graph, `daji send velocity` or ROS 2
    /// `/cmd_vel`) in, joint commands out.
    pub fn declared() -> Vec<Port> {
        vec![
            Port::input::<RobotState>("state", topics::ROBOT_STATE),
            Port::input::<VelocityCommand>("velocity", topics::VELOCITY_COMMAND).external(),
            Port::output::<JointCommand>("command", topics::JOINT_COMMAND),
        ]
    }

    pub fn open(ctx: &mut NodeContext) -> anyhow::Result<Self> {
        Ok(Self {
            states: ctx.input("state")?,
            velocity: ctx.input("velocity")?,
            out: ctx.output("command")?,
        })
    }

    /// Wakes on states and velocity commands; `Warn` health while no state comes for 1 s.
    pub fn trigger(&self) -> Trigger<'_> {
        Trigger::Ports {
            inputs: vec![&self.states, &self.velocity],
            idle: Duration::from_millis(100),
            stale_after: Some(Duration::from_secs(1)),
        }
    }
}

impl<C: Controller> ControllerNode<C> {
    pub fn new(ctl: C) -> Self {
        log::info!("{} ready", ctl.name());
        Self {
            ctl,
            last_time: None,
            last_velocity: None,
        }
    }

    /// Takes the velocity commands, then answers every queued state.
    pub fn answer(&mut self, ports: &StatePorts, step: &mut Step) -> anyhow::Result<()> {
        while let Ok(Some(v)) = ports.velocity.receive() {
            let cmd = [v.vx as f64, v.vy as f64, v.yaw_rate as f64];
            match self.ctl.set_command(cmd) {
                Ok(()) if self.last_velocity != Some(cmd) => {
                    log::info!("velocity command {cmd:?}")
                }
                Ok(()) => {}
                Err(e) => log::warn!("{e}; keeping the previous command"),
            }
            self.last_velocity = Some(cmd);
        }
        loop {
            let state = match ports.states.receive() {
                Ok(Some(s)) => *s,
                Ok(None) => return Ok(()),
                Err(e) => {
                    log::warn!("{e}");
                    continue;
                }
            };
            if self.last_time.is_some_and(|t| state.robot_time_ns < t) {
                self.ctl.reset();
            }
            self.last_time = Some(state.robot_time_ns);
            match self.ctl.step(&state) {
                Ok(cmd) => {
                    ports.out.publish_with(|c| {
                        let h = c.header;
                        *c = cmd;
                        c.header = h;
                    })?;
                }
                Err(e) => {
                    step.telemetry.set_health(NodeHealth::Warn, &e);
                    log::warn!("tick {}: {e}", state.tick);
                }
            }
        }
    }
}

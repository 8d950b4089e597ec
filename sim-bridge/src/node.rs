//! `sim`: the MuJoCo G1 as a node — reads `JointCommand`, writes `RobotState`.
//!
//! - realtime: a periodic task at the control rate; each tick applies the newest command
//!   (none for `command_timeout_s` → damping), advances `decimation` physics steps and publishes
//!   the state. With `wait_for_first_command` (default) physics starts with the first valid
//!   command, as a robot on a gantry waits for its controller.
//! - lockstep: publishes state tick k, waits for the command computed from it
//!   (`state_tick == k`), then advances exactly one tick. While waiting it republishes state k
//!   every 100 ms, so a controller that starts later still gets it.

use std::path::Path;

use crate::{AppliedMode, G1Model, G1Sim, SimConfig, SimMode};
use daji_msgs::{JointCommand, NodeHealth, RobotState};
use daji_runtime::config::parse_params;
use daji_runtime::executor::{self};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Publisher, Subscriber};

use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::telemetry::Telemetry;
use daji_runtime::wiring::Port;

pub const SIM: NodeKind = node_kind::<SimNode>(
    "sim",
    "MuJoCo Unitree G1: JointCommand in, RobotState out (realtime or lockstep)",
);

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

pub struct SimNode {
    sim: G1Sim,
    cfg: SimConfig,
    /// The applied mode and whether the robot was down, as last reported.
    last_mode: Option<(AppliedMode, bool)>,
    /// Realtime: physics has started (the first valid command came).
    started: bool,
    /// Lockstep: when the state was last offered, and commands for another tick.
    last_publish: u64,
    stale: u64,
}

pub struct SimPorts {
    states: Publisher<RobotState>,
    commands: Subscriber<JointCommand>,
}

impl SimNode {
    /// Health and a log line when the applied mode changes. A fallen robot is an error
    /// whatever the commands do (the simulator knows the pelvis).
    fn report(&mut self, mode: AppliedMode, tel: &mut Telemetry) {
        let sim = &self.sim;
        let down = sim.pelvis_height() < DOWN_Z;
        if self.last_mode != Some((mode, down)) {
            let (h, m) = describe(mode);
            if down {
                let m = format!("robot down (pelvis {:.2} m), {m}", sim.pelvis_height());
                tel.set_health(NodeHealth::Error, &m);
                log::error!("tick {}: {m}", sim.tick_count());
            } else {
                tel.set_health(h, m);
                if self.last_mode.is_some() || mode != AppliedMode::NoCommand {
                    log::info!("tick {}: {m}", sim.tick_count());
                }
            }
            self.last_mode = Some((mode, down));
        }
    }

    /// Realtime: one control period with the newest command.
    fn step_realtime(&mut self, ports: &SimPorts, step: &mut Step) -> anyhow::Result<()> {
        let cmd = ports.commands.latest().unwrap_or_else(|e| {
            log::warn!("{e}");
            None
        });
        if self.cfg.wait_for_first_command && !self.started {
            match &cmd {
                Some(c) if c.is_valid() => self.started = true,
                _ => return publish_state(&self.sim, &ports.states),
            }
        }
        let wake_ns = step.tick.map_or_else(executor::monotonic_ns, |t| t.wake_ns);
        let mode = self.sim.tick(cmd.as_ref(), wake_ns);
        self.report(mode, step.telemetry);
        publish_state(&self.sim, &ports.states)
    }

    /// Lockstep: one tick per command computed from the current state; the state is offered
    /// again every 100 ms while nobody answers.
    fn step_lockstep(&mut self, ports: &SimPorts, step: &mut Step) -> anyhow::Result<()> {
        loop {
            let cmd = match ports.commands.receive() {
                Ok(Some(c)) => *c,
                Ok(None) => break,
                Err(e) => {
                    log::warn!("{e}");
                    continue;
                }
            };
            if cmd.state_tick != self.sim.tick_count() {
                self.stale += 1;
                continue;
            }
            let sim_ns = (self.sim.sim_time() * 1e9).round() as u64;
            let mode = self.sim.tick(Some(&cmd), sim_ns);
            self.report(mode, step.telemetry);
            publish_state(&self.sim, &ports.states)?;
            self.last_publish = executor::monotonic_ns();
        }
        let now = executor::monotonic_ns();
        if now - self.last_publish >= 100_000_000 {
            publish_state(&self.sim, &ports.states)?;
            self.last_publish = now;
        }
        step.telemetry.status.skipped_periods = self.stale;
        Ok(())
    }
}

impl Node for SimNode {
    type Params = SimConfig;
    type Ports = SimPorts;

    fn ports(_: &SimConfig) -> Vec<Port> {
        vec![
            Port::input::<JointCommand>("command", topics::JOINT_COMMAND),
            Port::output::<RobotState>("state", topics::ROBOT_STATE),
        ]
    }

    /// Loads the model, so a bad model path or joint fails `daji launch` before anything
    /// starts.
    fn check(cfg: &SimConfig, graph_dir: &Path) -> Result<(), ParamError> {
        cfg.check().map_err(ParamError::from)?;
        G1Model::load(cfg, graph_dir).map_err(|e| ParamError::new("model", e.to_string()))?;
        Ok(())
    }

    fn setup(cfg: SimConfig, ctx: &mut NodeContext) -> anyhow::Result<(Self, SimPorts)> {
        let sim = G1Sim::new(&cfg, daji_runtime::kind::graph_dir(&ctx.graph.file))?;
        let ports = SimPorts {
            states: ctx.output("state")?,
            commands: ctx.input("command")?,
        };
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
        publish_state(&sim, &ports.states)?;
        let node = SimNode {
            sim,
            cfg,
            last_mode: None,
            started: false,
            last_publish: executor::monotonic_ns(),
            stale: 0,
        };
        Ok((node, ports))
    }

    fn trigger<'p>(&self, ports: &'p SimPorts) -> Trigger<'p> {
        match self.cfg.mode {
            SimMode::Realtime => Trigger::Periodic {
                period_ns: self.cfg.control_period_ns(),
            },
            SimMode::Lockstep => Trigger::on(vec![&ports.commands]),
        }
    }

    fn step(&mut self, ports: &SimPorts, step: &mut Step) -> anyhow::Result<()> {
        match self.cfg.mode {
            SimMode::Realtime => self.step_realtime(ports, step),
            SimMode::Lockstep => self.step_lockstep(ports, step),
        }
    }

    fn stop(&mut self, _: &SimPorts, _: &mut NodeContext) -> anyhow::Result<()> {
        log::info!(
            "stopped at tick {} (t = {:.2} s, pelvis z {:.3} m, {} commands refused)",
            self.sim.tick_count(),
            self.sim.sim_time(),
            self.sim.pelvis_height(),
            self.sim.rejected_commands()
        );
        Ok(())
    }
}

//! The `act` node: subscribes to states, chunks and e-stop, answers each state (periodic or
//! on arrival), reports the executed intent, or runs as one member of a hot-standby pair.

use std::path::Path;
use std::time::Duration;

use daji_msgs::{ExecutedIntent, NodeHealth, RobotState};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::node::NodeContext;
use daji_runtime::runner::{self, node_kind, Node, Step};
use daji_runtime::telemetry::Telemetry;
use daji_runtime::transport::Inbox;

use super::controller::ActController;
use super::hot_standby::Pair;
use super::inputs::{drain_inputs, log_stop, tick_health, ActPorts};
use super::params::{ActParams, Trigger};
use super::ActModel;
use crate::intent::IntentSource;

pub const ACT: NodeKind = node_kind::<ActNode>(
    "act",
    "DAJI-Act: IntentChunk + RobotState → JointCommand at 50 Hz, with the safety layer",
);

pub struct ActNode {
    ctl: ActController,
    mode: Mode,
    state_timeout: u64,
    last_state: Option<(RobotState, u64)>,
    last_fallback: u64,
    health: NodeHealth,
    /// Per-state trigger: the state waiting for its chunk, and since when.
    pending: Option<(RobotState, u64)>,
}

enum Mode {
    /// On the periodic executor: the newest state each period.
    Periodic {
        answered: Option<u64>,
        /// A state stream at our own rate on another clock (a simulator, a 50 Hz bridge)
        /// drifts across our release times; waiting up to half a period for the state we have
        /// not answered yet keeps us from skipping one whenever two land in a period.
        fresh_wait_ns: u64,
    },
    /// Every state as it arrives; with `wait_ns` > 0 a state with no latent due waits for its
    /// chunk.
    PerState {
        wait_ns: u64,
        last_waiting: u64,
        answered: Option<(u64, u64)>,
    },
    HotStandby(Box<Pair>),
}

impl Node for ActNode {
    type Params = ActParams;
    type Ports = ActPorts;
    /// Compute is one tick's (or, in a pair, one state's) work.
    const TIMES_ITSELF: bool = true;

    fn ports(p: &ActParams) -> Vec<daji_runtime::wiring::Port> {
        ActPorts::declared(p.hot_standby)
    }

    /// Loads the model (shape checks) and the URDF limits, so a bad model fails `daji launch`
    /// before anything starts.
    fn check(p: &ActParams, base: &Path) -> Result<(), ParamError> {
        p.check().map_err(ParamError::from)?;
        ActModel::load(&base.join(&p.model))
            .map_err(|e| ParamError::new("model", e.to_string()))?;
        let urdf_path = base.join(&p.urdf);
        let bad_urdf = |e: &dyn std::fmt::Display| {
            ParamError::new("urdf", format!("{}: {e}", urdf_path.display()))
        };
        let urdf = std::fs::read_to_string(&urdf_path).map_err(|e| bad_urdf(&e))?;
        crate::kinematics::joint_limits(&urdf).map_err(|e| bad_urdf(&e))?;
        Ok(())
    }

    fn setup(params: ActParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, ActPorts)> {
        let ctl = ActController::load(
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
        let ports = ActPorts::open(ctx, params.hot_standby)?;
        let mode = if params.hot_standby {
            Mode::HotStandby(Box::new(Pair::new(&ctl, &ports, &mut ctx.telemetry)))
        } else {
            match params.trigger {
                Trigger::Periodic => Mode::Periodic {
                    answered: None,
                    fresh_wait_ns: ctl.dt_ns() / 2,
                },
                Trigger::State => Mode::PerState {
                    wait_ns: params.wait_for_intent_ms * 1_000_000,
                    last_waiting: 0,
                    answered: None,
                },
            }
        };
        let node = ActNode {
            ctl,
            mode,
            state_timeout: params.state_timeout_ms * 1_000_000,
            last_state: None,
            last_fallback: 0,
            health: NodeHealth::Ok,
            pending: None,
        };
        Ok((node, ports))
    }

    fn trigger<'p>(&self, p: &'p ActPorts) -> runner::Trigger<'p> {
        let mut inputs: Vec<&dyn Inbox> = vec![&p.states, &p.chunks, &p.estop];
        match &self.mode {
            Mode::Periodic { .. } => runner::Trigger::Periodic {
                period_ns: self.ctl.dt_ns(),
            },
            Mode::PerState { .. } => runner::Trigger::Ports {
                inputs,
                idle: Duration::from_millis(5),
                stale_after: None,
            },
            Mode::HotStandby(_) => {
                let peers = p
                    .peers
                    .as_ref()
                    .expect("a pair member subscribes to its peer");
                inputs.push(peers);
                runner::Trigger::Ports {
                    inputs,
                    idle: Duration::from_millis(20),
                    stale_after: None,
                }
            }
        }
    }

    fn step(&mut self, p: &ActPorts, step: &mut Step) -> anyhow::Result<()> {
        match &mut self.mode {
            Mode::HotStandby(pair) => {
                let wait = pair.wake(&mut self.ctl, p, step.telemetry)?;
                step.wake_within(wait);
                Ok(())
            }
            Mode::Periodic { .. } => self.step_periodic(p, step),
            Mode::PerState { .. } => self.step_per_state(p, step.telemetry),
        }
    }

    fn stop(&mut self, _: &ActPorts, _: &mut NodeContext) -> anyhow::Result<()> {
        if let Mode::HotStandby(pair) = &self.mode {
            pair.log_stop();
        }
        log_stop(&self.ctl);
        Ok(())
    }
}

impl ActNode {
    /// Ticks on `state` and publishes the command and the executed intent.
    fn answer(
        &mut self,
        p: &ActPorts,
        state: &RobotState,
        tel: &mut Telemetry,
    ) -> anyhow::Result<()> {
        let t0 = monotonic_ns();
        let tick = self.ctl.tick(state);
        p.commands.publish(&tick.command)?;
        p.executed.publish(&tick.executed(state))?;
        tel.record_compute(monotonic_ns() - t0);
        let h = tick_health(&self.ctl, tick.source);
        if h.0 != self.health {
            self.health = h.0;
            tel.set_health(h.0, h.1);
            log::info!("tick {}: {}", state.tick, h.1);
        }
        Ok(())
    }

    fn send_fallback(&mut self, p: &ActPorts, tick: u64) -> anyhow::Result<()> {
        p.commands.publish(&self.ctl.fallback(tick).command)?;
        Ok(())
    }

    fn stale_warning(&mut self, quiet_ns: u64, tel: &mut Telemetry) {
        log::warn!("no robot state for {} ms: damping", quiet_ns / 1_000_000);
        tel.set_health(NodeHealth::Warn, "state stale: damping");
        self.health = NodeHealth::Warn;
    }

    fn step_periodic(&mut self, p: &ActPorts, step: &mut Step) -> anyhow::Result<()> {
        let Mode::Periodic {
            answered,
            fresh_wait_ns,
        } = self.mode
        else {
            unreachable!("periodic mode")
        };
        let wake_ns = step.tick.map_or_else(monotonic_ns, |t| t.wake_ns);
        drain_inputs(&mut self.ctl, &p.estop, &p.chunks);
        p.states.clear_wakeups();
        let mut now = monotonic_ns();
        loop {
            match p.states.latest() {
                Ok(Some(s)) => self.last_state = Some((s, now)),
                Ok(None) => {}
                Err(e) => log::warn!("robot state: {e}"),
            }
            let answered_it = self
                .last_state
                .is_some_and(|(s, _)| answered == Some(s.tick));
            let left = (wake_ns + fresh_wait_ns).saturating_sub(now);
            if !answered_it || self.ctl.estopped() || left == 0 {
                break;
            }
            p.states.wait(Duration::from_nanos(left));
            let woke = monotonic_ns();
            step.telemetry.record_wait(woke - now);
            now = woke;
        }
        drain_inputs(&mut self.ctl, &p.estop, &p.chunks);
        let Some((s, at)) = self.last_state else {
            return Ok(());
        };
        let stale = now - at > self.state_timeout;
        if !stale && !self.ctl.estopped() && answered == Some(s.tick) {
            // No new state this period: the robot keeps the last command, and the history
            // gets no duplicate frame.
            return Ok(());
        }
        if let Mode::Periodic { answered, .. } = &mut self.mode {
            *answered = Some(s.tick);
        }
        if stale || self.ctl.estopped() {
            if self.last_fallback < at && !self.ctl.estopped() {
                self.stale_warning(now - at, step.telemetry);
            }
            self.last_fallback = now;
            self.send_fallback(p, s.tick)
        } else {
            self.answer(p, &s, step.telemetry)
        }
    }

    fn step_per_state(&mut self, p: &ActPorts, tel: &mut Telemetry) -> anyhow::Result<()> {
        let Mode::PerState {
            wait_ns,
            mut last_waiting,
            mut answered,
        } = self.mode
        else {
            unreachable!("per-state mode")
        };
        let mut pending = self.pending.take();
        let now = monotonic_ns();
        if drain_inputs(&mut self.ctl, &p.estop, &p.chunks) {
            let tick = self.last_state.map_or(0, |s| s.0.tick);
            self.send_fallback(p, tick)?;
        }
        let r = (|| -> anyhow::Result<()> {
            if let Some((s, since)) = pending {
                // Keep telling the generator what we wait for (one that starts later learns
                // the clock from this).
                if now - last_waiting >= 100_000_000 {
                    last_waiting = now;
                    publish_waiting(p, &s)?;
                }
                if self.ctl.has_latent(s.robot_time_ns)
                    || now - since >= wait_ns
                    || self.ctl.estopped()
                {
                    pending = None;
                    self.answer(p, &s, tel)?;
                }
            }
            while pending.is_none() {
                let s = match p.states.receive() {
                    Ok(Some(s)) => *s,
                    Ok(None) => break,
                    Err(e) => {
                        log::warn!("robot state: {e}");
                        continue;
                    }
                };
                self.last_state = Some((s, now));
                // A lockstep sim re-offers the state it waits on: answer each once.
                if answered == Some((s.tick, s.robot_time_ns)) {
                    continue;
                }
                answered = Some((s.tick, s.robot_time_ns));
                if wait_ns > 0 && !self.ctl.estopped() && !self.ctl.has_latent(s.robot_time_ns) {
                    publish_waiting(p, &s)?;
                    last_waiting = now;
                    pending = Some((s, now));
                    break;
                }
                self.answer(p, &s, tel)?;
            }
            if let Some((s, at)) = self.last_state {
                let quiet = now.saturating_sub(at);
                if pending.is_none()
                    && quiet > self.state_timeout
                    && now - self.last_fallback >= self.ctl.dt_ns()
                {
                    if self.last_fallback < at {
                        self.stale_warning(quiet, tel);
                    }
                    self.last_fallback = now;
                    self.send_fallback(p, s.tick)?;
                }
            }
            Ok(())
        })();
        self.mode = Mode::PerState {
            wait_ns,
            last_waiting,
            answered,
        };
        self.pending = pending;
        r
    }
}

/// Tells the generator which state waits for a chunk (its robot clock).
fn publish_waiting(p: &ActPorts, s: &RobotState) -> anyhow::Result<()> {
    let mut e: ExecutedIntent = daji_msgs::Message::zeroed();
    e.tick = s.tick;
    e.robot_time_ns = s.robot_time_ns;
    e.source = IntentSource::Waiting as u32;
    p.executed.publish(&e)?;
    Ok(())
}

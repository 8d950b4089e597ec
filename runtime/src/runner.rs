//! The node contract and its runner.
//!
//! A node declares its parameters ([`Node::Params`], checked by `daji launch` before anything
//! starts), opens its ports in [`Node::setup`], says when it runs ([`Node::trigger`]: at a rate,
//! or when a port fires) and implements the critical [`Node::step`]. The runner owns the rest:
//! readiness, the loop and its deadlines, telemetry (compute time per step, period error),
//! stale inputs, an error → `Error` health and exit, and shutdown. Ports live apart from the
//! node's state, so the runner can wait on them while `step` changes the state.
//!
//! ```ignore
//! struct Counter { seen: u64 }
//! impl Node for Counter {
//!     type Params = CounterParams;
//!     type Ports = Subscriber<IntentChunk>;
//!     fn setup(p: CounterParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, Self::Ports)> {
//!         Ok((Counter { seen: 0 }, ctx.transport.subscriber(&p.topic)?))
//!     }
//!     fn trigger<'p>(&self, sub: &'p Self::Ports) -> Trigger<'p> {
//!         Trigger::on(vec![sub])
//!     }
//!     fn step(&mut self, sub: &Self::Ports, _: &mut Step) -> anyhow::Result<()> {
//!         while let Some(_) = sub.receive()? { self.seen += 1; }
//!         Ok(())
//!     }
//! }
//! pub const COUNTER: NodeKind = node_kind::<Counter>("counter", "counts chunks");
//! ```

use std::ops::ControlFlow;
use std::path::Path;
use std::time::Duration;

use daji_msgs::NodeHealth;
use serde::de::DeserializeOwned;

use crate::arrival::ArrivalSpin;
use crate::config::{parse_params, ConfigError};
use crate::executor::{monotonic_ns, run_periodic, PeriodicOptions, Tick};
use crate::kind::{graph_dir, NodeKind, ParamError};
use crate::node::NodeContext;
use crate::telemetry::Telemetry;
use crate::transport::{event_loop_spinning, Inbox};
use crate::wiring::{resolve, Port};

/// What every node kind implements; [`run`] drives it.
pub trait Node: Sized {
    /// The node's `params` table in the graph file.
    type Params: DeserializeOwned;
    /// What the node reads and writes (subscribers, publishers).
    type Ports;
    /// The node records its compute time itself, per unit of work (a chunk generated), instead
    /// of the runner per wake-up.
    const TIMES_ITSELF: bool = false;

    /// Checks what the parameter types cannot (ranges, files that must exist); relative paths
    /// start at `graph_dir`. Runs before the graph starts.
    fn check(_params: &Self::Params, _graph_dir: &Path) -> Result<(), ParamError> {
        Ok(())
    }

    /// What the node reads and writes, with default topics (a graph file may rename them).
    /// `setup` opens them with [`NodeContext::input`] and [`NodeContext::output`].
    fn ports(params: &Self::Params) -> Vec<Port>;

    /// Loads what the node needs and opens its ports; the node reports ready after it.
    fn setup(params: Self::Params, ctx: &mut NodeContext) -> anyhow::Result<(Self, Self::Ports)>;

    /// When [`Node::step`] runs.
    fn trigger<'p>(&self, ports: &'p Self::Ports) -> Trigger<'p>;

    /// The critical path: take inputs, compute, publish. It neither allocates nor logs in
    /// steady state. An error ends the node with `Error` health (the supervisor decides what
    /// happens next).
    fn step(&mut self, ports: &Self::Ports, step: &mut Step) -> anyhow::Result<()>;

    /// After the loop (also when a step failed), before the process exits: finish files, hand
    /// over.
    fn stop(&mut self, _ports: &Self::Ports, _ctx: &mut NodeContext) -> anyhow::Result<()> {
        Ok(())
    }
}

/// When a node steps.
pub enum Trigger<'p> {
    /// Every `period_ns` on the runtime's periodic executor (absolute deadlines, misses
    /// counted).
    Periodic { period_ns: u64 },
    /// When any input is notified; also after `idle` without one (so the node can do
    /// housekeeping). With `stale_after`, health turns `Warn` while no input comes for that
    /// long, and back when one does.
    Ports {
        inputs: Vec<&'p dyn Inbox>,
        idle: Duration,
        stale_after: Option<Duration>,
    },
}

impl<'p> Trigger<'p> {
    /// Periodic at `rate_hz`.
    pub fn at_rate(rate_hz: f64) -> Self {
        Trigger::Periodic {
            period_ns: (1e9 / rate_hz) as u64,
        }
    }

    /// On these inputs, with a 100 ms idle wake-up and no staleness check.
    pub fn on(inputs: Vec<&'p dyn Inbox>) -> Self {
        Trigger::Ports {
            inputs,
            idle: Duration::from_millis(100),
            stale_after: None,
        }
    }
}

/// What one step knows about its wake-up, and the node's telemetry.
pub struct Step<'a> {
    /// The periodic cycle (periodic nodes).
    pub tick: Option<&'a Tick>,
    pub telemetry: &'a mut Telemetry,
    stop: bool,
    next_idle: Option<Duration>,
}

impl Step<'_> {
    /// Ends the loop after this step (the node has finished its job).
    pub fn finish(&mut self) {
        self.stop = true;
    }

    /// Port-triggered nodes: wake after at most `d` this time (a deadline of the node's own)
    /// instead of the trigger's `idle`.
    pub fn wake_within(&mut self, d: Duration) {
        self.next_idle = Some(d);
    }
}

/// The [`NodeKind`] of a node type: its check and its run function, generated.
pub const fn node_kind<N: Node>(name: &'static str, about: &'static str) -> NodeKind {
    NodeKind {
        name,
        about,
        check: check::<N>,
        ports: ports::<N>,
        run: run::<N>,
    }
}

fn ports<N: Node>(
    file: &Path,
    index: usize,
    params: &toml::Table,
) -> Result<Vec<Port>, ConfigError> {
    let p: N::Params = parse_params(file, index, params)?;
    Ok(N::ports(&p))
}

fn check<N: Node>(file: &Path, index: usize, params: &toml::Table) -> Result<(), ConfigError> {
    let p: N::Params = parse_params(file, index, params)?;
    N::check(&p, graph_dir(file)).map_err(|e| e.in_node(file, index))
}

/// Runs node `N` until shutdown, its step fails or it finishes.
pub fn run<N: Node>(mut ctx: NodeContext) -> anyhow::Result<()> {
    let params: N::Params = ctx.params()?;
    ctx.ports = resolve(&ctx.graph.file, ctx.index, &ctx.config, N::ports(&params))?;
    let (mut node, ports) = N::setup(params, &mut ctx)?;
    ctx.ready();
    let result = match node.trigger(&ports) {
        Trigger::Periodic { period_ns } => {
            let mut failure = None;
            let opts = PeriodicOptions {
                period_ns,
                spin_max_ns: ctx.config.rt.spin_max_us as u64 * 1000,
            };
            run_periodic(opts, &mut ctx.telemetry, |tick, telemetry| {
                let mut s = Step {
                    tick: Some(tick),
                    telemetry,
                    stop: false,
                    next_idle: None,
                };
                match node.step(&ports, &mut s) {
                    Ok(()) if s.stop => ControlFlow::Break(()),
                    Ok(()) => ControlFlow::Continue(()),
                    Err(e) => {
                        failure = Some(e);
                        ControlFlow::Break(())
                    }
                }
            });
            failure.map_or(Ok(()), Err)
        }
        Trigger::Ports {
            inputs,
            idle,
            stale_after,
        } => {
            let mut failure = None;
            let mut last_input = monotonic_ns();
            let mut stale = false;
            let mut spin =
                ArrivalSpin::new(inputs.len(), ctx.config.rt.arrival_spin_us as u64 * 1000);
            if spin.enabled() {
                // The sleep until a window opens must not end 50 µs late (Linux's default slack).
                crate::executor::set_min_timer_slack();
            }
            let r = event_loop_spinning(&inputs, idle, &mut spin, |fired| {
                let t0 = monotonic_ns();
                let mut s = Step {
                    tick: None,
                    telemetry: &mut ctx.telemetry,
                    stop: false,
                    next_idle: None,
                };
                let r = node.step(&ports, &mut s);
                let (stop, next_idle) = (s.stop, s.next_idle.unwrap_or(idle));
                if fired != 0 {
                    if !N::TIMES_ITSELF {
                        ctx.telemetry.record_compute(monotonic_ns() - t0);
                    }
                    last_input = t0;
                    if stale {
                        stale = false;
                        ctx.telemetry.set_health(NodeHealth::Ok, "");
                    }
                } else if let Some(limit) = stale_after {
                    if !stale && t0 - last_input > limit.as_nanos() as u64 {
                        stale = true;
                        let msg = format!("no input for {:.1} s", limit.as_secs_f64());
                        ctx.telemetry.set_health(NodeHealth::Warn, &msg);
                    }
                }
                if let Err(e) = r {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
                if stop {
                    return ControlFlow::Break(());
                }
                match ctx.keep_running() {
                    ControlFlow::Continue(()) => ControlFlow::Continue(next_idle),
                    ControlFlow::Break(()) => ControlFlow::Break(()),
                }
            });
            if spin.enabled() {
                log::info!(
                    "arrival spin: {} messages caught while polling, {:.1} ms polled in all",
                    spin.caught,
                    spin.spin_ns as f64 / 1e6
                );
            }
            match (failure, r) {
                (Some(e), _) => Err(e),
                (None, r) => r.map_err(Into::into),
            }
        }
    };
    // `stop` runs after a failed step too: what the node holds (a bag, a GIF) is finished.
    let stopped = node.stop(&ports, &mut ctx);
    match (result, stopped) {
        (Err(e), stopped) => {
            if let Err(s) = stopped {
                log::error!("stopping after a failure: {s:#}");
            }
            ctx.telemetry
                .set_health(NodeHealth::Error, &format!("{e:#}"));
            ctx.telemetry.maybe_publish(true);
            Err(e)
        }
        (Ok(()), stopped) => {
            ctx.telemetry
                .set_health(NodeHealth::Stopping, "shutting down");
            ctx.telemetry.maybe_publish(true);
            stopped
        }
    }
}

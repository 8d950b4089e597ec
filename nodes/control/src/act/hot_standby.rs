//! Hot standby: two Act processes on the same states and chunks, one of them publishing.
//!
//! Each process of a pair (`hot_standby = true`) takes in every state as it arrives. The
//! active one computes and publishes its command; the standby prepares the tick up to the
//! network (history, latent, noise, observation) and watches the command topic. When the
//! active one's command for a state has not come by its usual latency (the slowest of the last
//! [`LATENCY_WINDOW`] answers) plus `takeover_margin_ms`, the standby runs the network,
//! publishes its own command for that state and is active from then on (if the peer has stayed
//! silent since the state arrived): the motors get that state's target a few milliseconds late
//! instead of not at all, well before the next state. The standby runs the network only then
//! and once every [`STATUS_EVERY`] states to check that its targets match the active one's, so
//! the pair costs the control cores about one network per state, not two.
//!
//! The standby's commands match the active one's because everything they depend on is shared:
//! the states, the chunks, the DDIM noise (a function of the state's tick) and the history —
//! each command the standby sees replaces its own newest action, and its rate limiter continues
//! from it. A process that starts finds commands flowing and stands by, so the supervisor's
//! respawn of a dead one is the new standby; one that sees no command for 300 ms from its first
//! state (a cold start, or both members died) takes over. Two active processes (a start-up
//! race) settle by publisher id: the greater one steps back.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::time::Duration;

use daji_msgs::{
    CommandMode, EStop, ExecutedIntent, IntentChunk, JointCommand, NodeHealth, RobotState,
    NUM_JOINTS,
};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop_until, Publisher, Subscriber};

use super::controller::{ActController, ActTick, PreparedTick};
use super::inputs::{drain_inputs, log_stop, tick_health};
use super::prewarm::Prewarm;

/// Answers of the active Act whose latency sets the takeover deadline.
pub const LATENCY_WINDOW: usize = 100;
/// How long a process that has seen no peer listens before it takes over (a cold start with
/// no peer starts publishing this late).
const LISTEN_NS: u64 = 300_000_000;
/// How a standby's status line begins.
pub const STANDBY: &str = "hot standby";
/// States between two updates of a standby's status line, and between two of its checks of
/// its own targets against the active one's.
const STATUS_EVERY: u64 = 50;

/// The ports of one member of the pair.
pub struct Ports {
    pub states: Subscriber<RobotState>,
    pub chunks: Subscriber<IntentChunk>,
    pub estop: Subscriber<EStop>,
    pub commands: Publisher<JointCommand>,
    pub executed: Publisher<ExecutedIntent>,
    /// The command topic, to see the peer's commands.
    pub peers: Subscriber<JointCommand>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Standby,
    Active,
}

/// A state prepared while standing by, waiting for the peer's command for it.
struct Shadow {
    state: RobotState,
    tick: PreparedTick,
    arrived_ns: u64,
}

/// When to take over: the peer's answer latency, learned from what it publishes.
#[derive(Debug)]
pub struct TakeoverClock {
    latencies: VecDeque<u64>,
    margin_ns: u64,
    period_ns: u64,
}

impl TakeoverClock {
    pub fn new(margin_ns: u64, period_ns: u64) -> Self {
        Self {
            latencies: VecDeque::with_capacity(LATENCY_WINDOW),
            margin_ns,
            period_ns,
        }
    }

    /// The peer answered a state `ns` after it reached us.
    pub fn observe(&mut self, ns: u64) {
        if self.latencies.len() == LATENCY_WINDOW {
            self.latencies.pop_front();
        }
        self.latencies.push_back(ns);
    }

    /// How long after a state arrives the standby waits for the peer's command: the slowest
    /// recent answer plus the margin, within [margin, ¾ period]; 1.5 periods before any answer
    /// was seen, long enough to see a live peer's next command (a process that starts alone
    /// takes over its first state 30 ms late).
    pub fn deadline_ns(&self) -> u64 {
        let cap = self.period_ns * 3 / 4;
        match self.latencies.iter().max() {
            Some(&slowest) => (slowest + self.margin_ns).clamp(self.margin_ns, cap),
            None => self.period_ns * 3 / 2,
        }
    }
}

/// The largest |Δq| between two commands' targets, rad.
fn divergence(a: &JointCommand, b: &JointCommand) -> f32 {
    (0..NUM_JOINTS)
        .map(|i| (a.motors[i].q - b.motors[i].q).abs())
        .fold(0.0, f32::max)
}

/// Continues from the peer's command as if it were our own (history and rate limiter).
/// The peer's command `c` answered the state of `mine`: our history continues from it (from
/// our own action when it was no position command, e.g. damping).
fn follow(ctl: &mut ActController, mine: PreparedTick, c: &JointCommand) {
    if c.mode() == Some(CommandMode::Normal) {
        let action = ctl.targets_to_action(&c.motors.map(|m| m.q));
        ctl.executed_instead(&action, c);
    } else {
        ctl.finish(mine);
    }
}

/// The divergence of our own command from the peer's, where we computed one.
fn checked(mine: &PreparedTick, c: &JointCommand) -> Option<f32> {
    mine.done().map(|t| divergence(&t.command, c))
}

/// Runs one member of a hot-standby pair until shutdown.
pub fn run(ctx: &mut NodeContext, ctl: &mut ActController, p: &Ports) -> anyhow::Result<()> {
    let me = p.commands.id();
    let params = ctl.params.clone();
    let mut clock =
        TakeoverClock::new((params.takeover_margin_ms as f64 * 1e6) as u64, ctl.dt_ns());
    let state_timeout = params.state_timeout_ms * 1_000_000;
    let mut prewarm = Prewarm::new(params.prewarm_us * 1000, ctl.dt_ns());
    let mut role = Role::Standby;
    let mut shadow: Option<Shadow> = None;
    // The peer's command for a state we have not computed yet (the peer is ahead of us).
    let mut early: Option<JointCommand> = None;
    let mut last_state: Option<(RobotState, u64)> = None;
    let mut answered: Option<(u64, u64)> = None;
    let mut last_fallback = 0u64;
    let mut health = NodeHealth::Starting;
    let mut takeovers = 0u64;
    // When a peer's command last came: a standby takes over only from a peer silent since the
    // state arrived (the first state a process gets may be the topic's history, which the peer
    // answered before this process could see it; its next command shows it is alive).
    let mut last_peer_ns = 0u64;
    let mut states_seen = 0u64;
    // Until a peer's command is seen, a process listens LISTEN_NS from its first state before it
    // takes over: a new subscriber sees the peer's commands only once iceoryx2 has connected
    // it, and the first state it gets may be history the peer answered out of its sight.
    let mut first_state_ns: Option<u64> = None;
    // Over states after the first second (a fresh standby's history fills first); the recent
    // one (the last STATUS_EVERY states) goes into the status line.
    let mut max_divergence = 0f32;
    let mut recent_divergence = 0f32;
    let mut failure: Option<anyhow::Error> = None;
    ctx.telemetry.set_health(NodeHealth::Ok, STANDBY);
    log::info!(
        "hot standby: publishing only while no other Act does, taking over {} ms after the \
         active one's usual answer",
        params.takeover_margin_ms
    );

    let publish = |s: &RobotState, t: &ActTick| -> anyhow::Result<()> {
        p.commands.publish(&t.command)?;
        p.executed.publish(&t.executed(s))?;
        Ok(())
    };

    event_loop_until(
        &[
            p.states.listener(),
            p.chunks.listener(),
            p.estop.listener(),
            p.peers.listener(),
        ],
        Duration::from_millis(20),
        |_| {
            let now = monotonic_ns();
            let mut step = || -> anyhow::Result<()> {
                if drain_inputs(ctl, &p.estop, &p.chunks) && role == Role::Active {
                    let tick = last_state.map_or(0, |s| s.0.tick);
                    p.commands.publish(&ctl.fallback(tick).command)?;
                }
                // The peer's commands: its latency, our history, who is active.
                while let Some(c) = p.peers.receive()? {
                    let from = c.publisher();
                    if from == me {
                        continue;
                    }
                    let c = *c;
                    last_peer_ns = now;
                    if role == Role::Active && me > from {
                        role = Role::Standby;
                        log::warn!("another Act is publishing commands: standing by");
                        ctx.telemetry.set_health(NodeHealth::Ok, STANDBY);
                        health = NodeHealth::Ok;
                    }
                    match shadow.take_if(|sh| sh.state.tick == c.state_tick) {
                        Some(sh) => {
                            clock.observe(now - sh.arrived_ns);
                            if let Some(d) = checked(&sh.tick, &c).filter(|_| states_seen > 50) {
                                max_divergence = max_divergence.max(d);
                                recent_divergence = recent_divergence.max(d);
                            }
                            follow(ctl, sh.tick, &c);
                        }
                        None if answered.is_none_or(|(t, _)| c.state_tick > t) => early = Some(c),
                        None => {}
                    }
                }
                // The peer missed its deadline: publish what we computed and stay active.
                let listening =
                    last_peer_ns == 0 && first_state_ns.is_none_or(|t| now < t + LISTEN_NS);
                if let Some(sh) =
                    shadow.take_if(|sh| !listening && now >= sh.arrived_ns + clock.deadline_ns())
                {
                    if role == Role::Standby && last_peer_ns < sh.arrived_ns {
                        role = Role::Active;
                        takeovers += 1;
                        log::warn!(
                            "no command from the active Act for state {} within {:.1} ms: \
                             taking over",
                            sh.state.tick,
                            (now - sh.arrived_ns) as f64 / 1e6
                        );
                        health = NodeHealth::Starting;
                        let t = ctl.finish(sh.tick);
                        publish(&sh.state, &t)?;
                    }
                }
                // New states.
                while let Some(s) = p.states.receive()? {
                    let s = *s;
                    last_state = Some((s, now));
                    if answered == Some((s.tick, s.robot_time_ns)) {
                        continue;
                    }
                    answered = Some((s.tick, s.robot_time_ns));
                    prewarm.state_arrived(now);
                    states_seen += 1;
                    first_state_ns.get_or_insert(now);
                    let t0 = monotonic_ns();
                    // A state left unanswered by both (the peer was silent and its deadline
                    // has not come): its history entry gets our own action, as if answered.
                    let unanswered = shadow.take();
                    let old = unanswered.map(|sh| {
                        let missed = last_peer_ns < sh.arrived_ns;
                        ctl.finish(sh.tick);
                        (missed, sh.state.tick)
                    });
                    let mut prepared = ctl.prepare(&s);
                    if role == Role::Active || states_seen.is_multiple_of(STATUS_EVERY) {
                        prepared = PreparedTick::Done(ctl.finish(prepared));
                    }
                    ctx.telemetry.record_compute(monotonic_ns() - t0);
                    match role {
                        Role::Active => {
                            let Some(&t) = prepared.done() else {
                                unreachable!("an active member's tick has run")
                            };
                            publish(&s, &t)?;
                            let h = tick_health(ctl, t.source);
                            if h.0 != health {
                                health = h.0;
                                ctx.telemetry.set_health(h.0, h.1);
                                log::info!("tick {}: {}", s.tick, h.1);
                            }
                        }
                        Role::Standby => match (early.take(), old) {
                            (Some(c), _) if c.state_tick == s.tick => {
                                clock.observe(0);
                                if let Some(d) = checked(&prepared, &c).filter(|_| states_seen > 50)
                                {
                                    max_divergence = max_divergence.max(d);
                                    recent_divergence = recent_divergence.max(d);
                                }
                                follow(ctl, prepared, &c);
                            }
                            // The previous state is still unanswered and the peer silent since:
                            // it missed a whole period (its deadline passed unseen).
                            (_, Some((true, old_tick))) if !listening => {
                                role = Role::Active;
                                takeovers += 1;
                                log::warn!(
                                    "no command from the active Act for state {old_tick}: taking \
                                     over"
                                );
                                health = NodeHealth::Starting;
                                let t = ctl.finish(prepared);
                                publish(&s, &t)?;
                            }
                            _ => {
                                shadow = Some(Shadow {
                                    state: s,
                                    tick: prepared,
                                    arrived_ns: now,
                                })
                            }
                        },
                    }
                    if role == Role::Standby
                        && states_seen > 50
                        && states_seen.is_multiple_of(STATUS_EVERY)
                    {
                        ctx.telemetry.set_health(
                            NodeHealth::Ok,
                            &format!(
                                "{STANDBY} (targets within {recent_divergence:.4} rad of the \
                                 active Act's)"
                            ),
                        );
                        recent_divergence = 0.0;
                    }
                }
                // The active member warms its weights just before the next state.
                if prewarm.due(monotonic_ns()) && role == Role::Active {
                    std::hint::black_box(ctl.model.net.touch());
                }
                // The active member damps when the states stop (as a single Act does).
                if let (Role::Active, Some((s, at))) = (role, last_state) {
                    let quiet = now.saturating_sub(at);
                    if quiet > state_timeout && now - last_fallback >= ctl.dt_ns() {
                        if last_fallback < at {
                            log::warn!("no robot state for {} ms: damping", quiet / 1_000_000);
                            ctx.telemetry
                                .set_health(NodeHealth::Warn, "state stale: damping");
                            health = NodeHealth::Warn;
                        }
                        last_fallback = now;
                        p.commands.publish(&ctl.fallback(s.tick).command)?;
                    }
                }
                Ok(())
            };
            if let Err(e) = step() {
                failure = Some(e);
                return ControlFlow::Break(());
            }
            if ctx.keep_running().is_break() {
                return ControlFlow::Break(());
            }
            // Sleep until the next event, or exactly until the pending takeover deadline.
            let listen_end = match (last_peer_ns, first_state_ns) {
                (0, Some(t)) => t + LISTEN_NS,
                _ => 0,
            };
            let wait_ns = match &shadow {
                Some(sh) => (sh.arrived_ns + clock.deadline_ns())
                    .max(listen_end)
                    .saturating_sub(monotonic_ns()),
                None if role == Role::Active => {
                    let now = monotonic_ns();
                    state_timeout
                        .min(20_000_000)
                        .min(prewarm.wait_ns(now).unwrap_or(u64::MAX))
                }
                None => 20_000_000,
            };
            ControlFlow::Continue(Duration::from_nanos(wait_ns.max(1)))
        },
    )?;
    log::info!(
        "hot standby: {} takeovers, largest difference from the active Act's targets after the \
         first second {:.4} rad",
        takeovers,
        max_divergence
    );
    log_stop(ctl);
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_takeover_deadline_follows_the_slowest_recent_answer() {
        let mut c = TakeoverClock::new(3_000_000, 20_000_000);
        assert_eq!(c.deadline_ns(), 30_000_000, "no answer seen: 1.5 periods");
        c.observe(1_000_000);
        c.observe(2_500_000);
        assert_eq!(c.deadline_ns(), 5_500_000);
        c.observe(40_000_000);
        assert_eq!(c.deadline_ns(), 15_000_000, "never past ¾ of a period");
        for _ in 0..LATENCY_WINDOW {
            c.observe(500_000);
        }
        assert_eq!(c.deadline_ns(), 3_500_000, "old answers age out");
    }
}

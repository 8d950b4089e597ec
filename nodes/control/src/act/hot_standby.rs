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
use std::time::Duration;

use daji_msgs::{CommandMode, JointCommand, NodeHealth, RobotState, NUM_JOINTS};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::telemetry::Telemetry;
use daji_runtime::transport::PublisherId;

use super::controller::{ActController, ActTick, PreparedTick};
use super::inputs::{drain_inputs, tick_health, ActPorts};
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
/// One member of a hot-standby pair: both compute every state; the active one publishes, the
/// standby follows the active one's commands (its history stays the executed one) and takes
/// over when the active one misses its deadline.
pub struct Pair {
    me: PublisherId,
    clock: TakeoverClock,
    state_timeout: u64,
    prewarm: Prewarm,
    role: Role,
    shadow: Option<Shadow>,
    /// The peer's command for a state we have not computed yet (the peer is ahead of us).
    early: Option<JointCommand>,
    last_state: Option<(RobotState, u64)>,
    answered: Option<(u64, u64)>,
    last_fallback: u64,
    health: NodeHealth,
    takeovers: u64,
    /// When a peer's command last came: a standby takes over only from a peer silent since
    /// the state arrived (the first state a process gets may be the topic's history, which the
    /// peer answered before this process could see it; its next command shows it is alive).
    last_peer_ns: u64,
    states_seen: u64,
    /// Until a peer's command is seen, a process listens LISTEN_NS from its first state before
    /// it takes over: a new subscriber sees the peer's commands only once iceoryx2 has
    /// connected it, and the first state it gets may be history the peer answered out of its
    /// sight.
    first_state_ns: Option<u64>,
    /// Over states after the first second (a fresh standby's history fills first); the recent
    /// one (the last STATUS_EVERY states) goes into the status line.
    max_divergence: f32,
    recent_divergence: f32,
}

fn publish(p: &ActPorts, s: &RobotState, t: &ActTick) -> anyhow::Result<()> {
    p.commands.publish(&t.command)?;
    p.executed.publish(&t.executed(s))?;
    Ok(())
}

impl Pair {
    pub fn new(ctl: &ActController, p: &ActPorts, tel: &mut Telemetry) -> Self {
        let params = &ctl.params;
        tel.set_health(NodeHealth::Ok, STANDBY);
        log::info!(
            "hot standby: publishing only while no other Act does, taking over {} ms after the \
             active one's usual answer",
            params.takeover_margin_ms
        );
        Self {
            me: p.commands.id(),
            clock: TakeoverClock::new((params.takeover_margin_ms as f64 * 1e6) as u64, ctl.dt_ns()),
            state_timeout: params.state_timeout_ms * 1_000_000,
            prewarm: Prewarm::new(params.prewarm_us * 1000, ctl.dt_ns()),
            role: Role::Standby,
            shadow: None,
            early: None,
            last_state: None,
            answered: None,
            last_fallback: 0,
            health: NodeHealth::Starting,
            takeovers: 0,
            last_peer_ns: 0,
            states_seen: 0,
            first_state_ns: None,
            max_divergence: 0.0,
            recent_divergence: 0.0,
        }
    }

    /// Handles what woke the member; returns how long it may sleep (exactly until the pending
    /// takeover deadline, if there is one).
    pub fn wake(
        &mut self,
        ctl: &mut ActController,
        p: &ActPorts,
        tel: &mut Telemetry,
    ) -> anyhow::Result<Duration> {
        let now = monotonic_ns();
        let peers = p
            .peers
            .as_ref()
            .expect("a pair member subscribes to its peer");
        if drain_inputs(ctl, &p.estop, &p.chunks) && self.role == Role::Active {
            let tick = self.last_state.map_or(0, |s| s.0.tick);
            p.commands.publish(&ctl.fallback(tick).command)?;
        }
        // The peer's commands: its latency, our history, who is active.
        while let Some(c) = peers.receive()? {
            let from = c.publisher();
            if from == self.me {
                continue;
            }
            let c = *c;
            self.last_peer_ns = now;
            if self.role == Role::Active && self.me > from {
                self.role = Role::Standby;
                log::warn!("another Act is publishing commands: standing by");
                tel.set_health(NodeHealth::Ok, STANDBY);
                self.health = NodeHealth::Ok;
            }
            match self.shadow.take_if(|sh| sh.state.tick == c.state_tick) {
                Some(sh) => {
                    self.clock.observe(now - sh.arrived_ns);
                    if let Some(d) = checked(&sh.tick, &c).filter(|_| self.states_seen > 50) {
                        self.max_divergence = self.max_divergence.max(d);
                        self.recent_divergence = self.recent_divergence.max(d);
                    }
                    follow(ctl, sh.tick, &c);
                }
                None if self.answered.is_none_or(|(t, _)| c.state_tick > t) => self.early = Some(c),
                None => {}
            }
        }
        // The peer missed its deadline: publish what we computed and stay active.
        let listening =
            self.last_peer_ns == 0 && self.first_state_ns.is_none_or(|t| now < t + LISTEN_NS);
        if let Some(sh) = self
            .shadow
            .take_if(|sh| !listening && now >= sh.arrived_ns + self.clock.deadline_ns())
        {
            if self.role == Role::Standby && self.last_peer_ns < sh.arrived_ns {
                self.role = Role::Active;
                self.takeovers += 1;
                log::warn!(
                    "no command from the active Act for state {} within {:.1} ms: \
                     taking over",
                    sh.state.tick,
                    (now - sh.arrived_ns) as f64 / 1e6
                );
                self.health = NodeHealth::Starting;
                let t = ctl.finish(sh.tick);
                publish(p, &sh.state, &t)?;
            }
        }
        // New states.
        while let Some(s) = p.states.receive()? {
            let s = *s;
            self.last_state = Some((s, now));
            if self.answered == Some((s.tick, s.robot_time_ns)) {
                continue;
            }
            self.answered = Some((s.tick, s.robot_time_ns));
            self.prewarm.state_arrived(now);
            self.states_seen += 1;
            self.first_state_ns.get_or_insert(now);
            let t0 = monotonic_ns();
            // A state left unanswered by both (the peer was silent and its deadline
            // has not come): its history entry gets our own action, as if self.answered.
            let unanswered = self.shadow.take();
            let old = unanswered.map(|sh| {
                let missed = self.last_peer_ns < sh.arrived_ns;
                ctl.finish(sh.tick);
                (missed, sh.state.tick)
            });
            let mut prepared = ctl.prepare(&s);
            if self.role == Role::Active || self.states_seen.is_multiple_of(STATUS_EVERY) {
                prepared = PreparedTick::Done(ctl.finish(prepared));
            }
            tel.record_compute(monotonic_ns() - t0);
            match self.role {
                Role::Active => {
                    let Some(&t) = prepared.done() else {
                        unreachable!("an active member's tick has run")
                    };
                    publish(p, &s, &t)?;
                    let h = tick_health(ctl, t.source);
                    if h.0 != self.health {
                        self.health = h.0;
                        tel.set_health(h.0, h.1);
                        log::info!("tick {}: {}", s.tick, h.1);
                    }
                }
                Role::Standby => match (self.early.take(), old) {
                    (Some(c), _) if c.state_tick == s.tick => {
                        self.clock.observe(0);
                        if let Some(d) = checked(&prepared, &c).filter(|_| self.states_seen > 50) {
                            self.max_divergence = self.max_divergence.max(d);
                            self.recent_divergence = self.recent_divergence.max(d);
                        }
                        follow(ctl, prepared, &c);
                    }
                    // The previous state is still unanswered and the peer silent since:
                    // it missed a whole period (its deadline passed unseen).
                    (_, Some((true, old_tick))) if !listening => {
                        self.role = Role::Active;
                        self.takeovers += 1;
                        log::warn!(
                            "no command from the active Act for state {old_tick}: taking \
                             over"
                        );
                        self.health = NodeHealth::Starting;
                        let t = ctl.finish(prepared);
                        publish(p, &s, &t)?;
                    }
                    _ => {
                        self.shadow = Some(Shadow {
                            state: s,
                            tick: prepared,
                            arrived_ns: now,
                        })
                    }
                },
            }
            if self.role == Role::Standby
                && self.states_seen > 50
                && self.states_seen.is_multiple_of(STATUS_EVERY)
            {
                tel.set_health(
                    NodeHealth::Ok,
                    &format!(
                        "{STANDBY} (targets within {:.4} rad of the active Act's)",
                        self.recent_divergence
                    ),
                );
                self.recent_divergence = 0.0;
            }
        }
        // The active member warms its weights just before the next state.
        if self.prewarm.due(monotonic_ns()) && self.role == Role::Active {
            std::hint::black_box(ctl.model.net.touch());
        }
        // The active member damps when the states stop (as a single Act does).
        if let (Role::Active, Some((s, at))) = (self.role, self.last_state) {
            let quiet = now.saturating_sub(at);
            if quiet > self.state_timeout && now - self.last_fallback >= ctl.dt_ns() {
                if self.last_fallback < at {
                    log::warn!("no robot state for {} ms: damping", quiet / 1_000_000);
                    tel.set_health(NodeHealth::Warn, "state stale: damping");
                    self.health = NodeHealth::Warn;
                }
                self.last_fallback = now;
                p.commands.publish(&ctl.fallback(s.tick).command)?;
            }
        }
        // Sleep until the next event, or exactly until the pending takeover deadline.
        let listen_end = match (self.last_peer_ns, self.first_state_ns) {
            (0, Some(t)) => t + LISTEN_NS,
            _ => 0,
        };
        let wait_ns = match &self.shadow {
            Some(sh) => (sh.arrived_ns + self.clock.deadline_ns())
                .max(listen_end)
                .saturating_sub(monotonic_ns()),
            None if self.role == Role::Active => {
                let now = monotonic_ns();
                self.state_timeout
                    .min(20_000_000)
                    .min(self.prewarm.wait_ns(now).unwrap_or(u64::MAX))
            }
            None => 20_000_000,
        };
        Ok(Duration::from_nanos(wait_ns.max(1)))
    }

    pub fn log_stop(&self) {
        log::info!(
            "hot standby: {} takeovers, largest difference from the active Act's targets after \
             the first second {:.4} rad",
            self.takeovers,
            self.max_divergence
        );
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

//! `act`: DAJI-Act, the 50 Hz intent-decoding controller (paper Sec. 3.2).
//!
//! Each tick: newest `RobotState` → 812-D observation → E_prop; the latent due now from the
//! intent buffer (chunks are scheduled on the robot clock); 2-step DDIM → action →
//! q* = default + scale·clip(action) → [`SafetyLayer`] → `JointCommand`; the latent used is
//! reported as an `ExecutedIntent` (DAJI-Flow's history and clock).
//!
//! Safety: nothing due → the last latent for `intent_grace_ms`, then the model's learned stop
//! latent (a stand from any motion; a model without one: the default pose, rate limited); state stale (`state_timeout_ms`) or non-finite → damping;
//! `EStop` → e-stop commands at once and from then on; a chunk with NaN/Inf is refused with an
//! error and never reaches a motor; every target is clamped to the URDF limits and rate
//! limited.
//!
//! Triggers: `periodic` (default) runs on the runtime's periodic executor at the model's
//! control rate and answers the newest state, as on hardware whose state stream is faster than
//! the policy (an answered state makes it wait up to half a period for the next); `state`
//! answers every state as it arrives (a lockstep sim), and with `wait_for_intent_ms` > 0 a
//! state with no latent due waits for its chunk (deterministic lockstep with a generator in
//! the loop).

pub mod hot_standby;
pub mod manifest;
pub mod net;
pub mod prewarm;
pub mod safety;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Duration;

use daji_msgs::{
    EStop, ExecutedIntent, IntentChunk, JointCommand, NodeHealth, RobotState, LATENT_DIM,
    NUM_JOINTS,
};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::{self, run_periodic, PeriodicOptions};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics, Subscriber};
use serde::Deserialize;

use crate::controller::Controller;
use crate::intent::{IntentBuffer, IntentSource};
use crate::obs::{action_to_targets, ActObservation, ACT_OBS_DIM};
use daji_runtime::kind::NodeKind;
pub use manifest::{ActManifest, ActModel, ModelError};
pub use net::{ActArch, ActNet};
pub use safety::SafetyLayer;

pub const ACT: NodeKind = NodeKind {
    name: "act",
    about: "DAJI-Act: IntentChunk + RobotState → JointCommand at 50 Hz, with the safety layer",
    check,
    run,
};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    Periodic,
    State,
}

fn default_urdf() -> PathBuf {
    daji_msgs::assets::g1_urdf()
}

/// Weight precision of the deployment network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    F32,
    /// Half-precision weights, f32 arithmetic (AVX-512 or AVX2 + F16C; f32 elsewhere).
    F16,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActParams {
    /// The model's manifest (or its folder), relative to the graph file.
    pub model: PathBuf,
    /// Joint limits come from this URDF, relative to the graph file.
    #[serde(default = "default_urdf")]
    pub urdf: PathBuf,
    #[serde(default = "periodic")]
    pub trigger: Trigger,
    #[serde(default = "f16")]
    pub precision: Precision,
    /// Rate limit of every target, rad/s.
    #[serde(default = "ten")]
    pub max_joint_speed: f32,
    /// Kept inside the URDF limits, rad.
    #[serde(default)]
    pub limit_margin: f32,
    /// How far past a URDF limit a PD target may go, rad. A position-controlled joint held
    /// against gravity near a limit needs its target beyond it: the teacher's T-pose holds the
    /// shoulder roll at ~1.9 rad (limit 2.25) with targets up to 2.46. At the limit the PD
    /// then presses with at most kp·overshoot (4.3 N·m on the G1's arms at 0.3 rad).
    #[serde(default = "overshoot")]
    pub limit_overshoot: f32,
    #[serde(default = "hundred")]
    pub state_timeout_ms: u64,
    #[serde(default = "hundred")]
    pub intent_grace_ms: u64,
    #[serde(default)]
    pub wait_for_intent_ms: u64,
    /// kd of damping and e-stop commands.
    #[serde(default = "two")]
    pub damping_kd: f32,
    /// Seed of the DDIM start noise x_T (drawn per tick from seed and state tick, so a
    /// replay of the same states gives the same commands).
    #[serde(default)]
    pub noise_seed: u64,
    /// The observation's compliance flags.
    #[serde(default)]
    pub compliance: [f32; 3],
    /// One of a hot-standby pair on the same topics (see [`hot_standby`]): publishes only while
    /// no other Act does, takes over when the active one misses a state. Needs `trigger = "state"`.
    #[serde(default)]
    pub hot_standby: bool,
    /// How much later than the active Act's usual answer the standby takes over, ms.
    #[serde(default = "three")]
    pub takeover_margin_ms: f32,
    /// The active member of a hot-standby pair reads the weights into cache this long before
    /// each predicted state arrival (see [`prewarm`]); 0 = never.
    #[serde(default = "thousand")]
    pub prewarm_us: u64,
}

fn thousand() -> u64 {
    1000
}

fn f16() -> Precision {
    Precision::F16
}
fn periodic() -> Trigger {
    Trigger::Periodic
}
fn ten() -> f32 {
    10.0
}
fn overshoot() -> f32 {
    0.3
}
fn hundred() -> u64 {
    100
}
fn two() -> f32 {
    2.0
}
fn three() -> f32 {
    3.0
}

impl ActParams {
    /// The node's defaults for `model` (what a graph file with only `model` gets).
    pub fn new(model: PathBuf) -> Self {
        Self {
            model,
            urdf: default_urdf(),
            trigger: periodic(),
            precision: f16(),
            max_joint_speed: ten(),
            limit_margin: 0.0,
            limit_overshoot: overshoot(),
            state_timeout_ms: hundred(),
            intent_grace_ms: hundred(),
            wait_for_intent_ms: 0,
            damping_kd: two(),
            noise_seed: 0,
            compliance: [0.0; 3],
            hot_standby: false,
            takeover_margin_ms: three(),
            prewarm_us: thousand(),
        }
    }

    pub fn check(&self) -> Result<(), (String, String)> {
        if !(self.max_joint_speed.is_finite() && self.max_joint_speed > 0.0) {
            return Err((
                "max_joint_speed".into(),
                format!("expected rad/s > 0, found {}", self.max_joint_speed),
            ));
        }
        if !(self.limit_margin.is_finite() && (0.0..0.5).contains(&self.limit_margin)) {
            return Err((
                "limit_margin".into(),
                format!("expected 0 ≤ rad < 0.5, found {}", self.limit_margin),
            ));
        }
        if !(self.limit_overshoot.is_finite() && (0.0..0.5).contains(&self.limit_overshoot)) {
            return Err((
                "limit_overshoot".into(),
                format!("expected 0 ≤ rad < 0.5, found {}", self.limit_overshoot),
            ));
        }
        if !(self.damping_kd.is_finite() && self.damping_kd >= 0.0) {
            return Err((
                "damping_kd".into(),
                format!("expected ≥ 0, found {}", self.damping_kd),
            ));
        }
        if self.state_timeout_ms == 0 {
            return Err(("state_timeout_ms".into(), "expected > 0".into()));
        }
        if self.compliance.iter().any(|v| !v.is_finite()) {
            return Err(("compliance".into(), "expected finite values".into()));
        }
        if self.hot_standby && (self.trigger != Trigger::State || self.wait_for_intent_ms > 0) {
            return Err((
                "hot_standby".into(),
                "a hot-standby pair answers each state as it arrives: it needs trigger = \"state\" \
                 and wait_for_intent_ms = 0"
                    .into(),
            ));
        }
        if self.prewarm_us > 5000 {
            return Err((
                "prewarm_us".into(),
                format!("expected at most 5000 µs, found {}", self.prewarm_us),
            ));
        }
        if !(self.takeover_margin_ms.is_finite() && (0.5..=15.0).contains(&self.takeover_margin_ms))
        {
            return Err((
                "takeover_margin_ms".into(),
                format!(
                    "expected 0.5 ≤ ms ≤ 15 (inside one 20 ms period), found {}",
                    self.takeover_margin_ms
                ),
            ));
        }
        Ok(())
    }
}

/// What one tick produced.
#[derive(Debug, Clone, Copy)]
pub struct ActTick {
    pub command: JointCommand,
    pub source: IntentSource,
    pub chunk_index: u64,
    pub instruction_id: u64,
    pub frame: u32,
    pub latent: [f32; LATENT_DIM],
}

impl ActTick {
    /// The `ExecutedIntent` that reports this tick for `state`.
    pub fn executed(&self, state: &RobotState) -> ExecutedIntent {
        let mut e: ExecutedIntent = daji_msgs::Message::zeroed();
        e.tick = state.tick;
        e.robot_time_ns = state.robot_time_ns;
        e.chunk_index = self.chunk_index;
        e.instruction_id = self.instruction_id;
        e.frame = self.frame;
        e.source = self.source as u32;
        e.latent = self.latent;
        e
    }
}

/// A tick prepared by [`ActController::prepare`].
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // moved, never boxed: no allocation on the control path
pub enum PreparedTick {
    /// No network to run (e-stop, damping, no latent): the tick as it is.
    Done(ActTick),
    /// What the network runs on.
    Network(NetworkInput),
}

impl PreparedTick {
    /// The command, when the tick needs no network (or it has run).
    pub fn done(&self) -> Option<&ActTick> {
        match self {
            PreparedTick::Done(t) => Some(t),
            PreparedTick::Network(_) => None,
        }
    }
}

/// The inputs of one network run, fixed when the tick was prepared.
#[derive(Debug, Clone)]
pub struct NetworkInput {
    /// Which prepare this was (the history's newest action is its own only until the next).
    number: u64,
    state_tick: u64,
    q: [f32; NUM_JOINTS],
    obs: [f32; ACT_OBS_DIM],
    noise: [f32; NUM_JOINTS],
    source: IntentSource,
    held: Held,
}

/// The last latent taken from a chunk, for the grace period.
#[derive(Debug, Clone, Copy)]
struct Held {
    z: [f32; LATENT_DIM],
    chunk_index: u64,
    instruction_id: u64,
    frame: u32,
    at_ns: u64,
}

/// DAJI-Act with its observation history, intent buffer and safety layer, driven one state
/// at a time (by the node, by evaluation and by training).
pub struct ActController {
    pub model: ActModel,
    pub params: ActParams,
    default_q: [f32; NUM_JOINTS],
    scale: [f32; NUM_JOINTS],
    clip: f32,
    kp: [f32; NUM_JOINTS],
    kd: [f32; NUM_JOINTS],
    obs: ActObservation,
    obs_buf: Box<[f32; ACT_OBS_DIM]>,
    feat: Vec<f32>,
    noise: [f32; NUM_JOINTS],
    pub safety: SafetyLayer,
    pub intents: IntentBuffer,
    held: Option<Held>,
    /// Ticks prepared so far (see [`NetworkInput`]).
    prepared: u64,
    /// The model's learned stop latent, decoded when nothing is due past the grace period.
    stop: Option<[f32; LATENT_DIM]>,
    estopped: bool,
    damping: bool,
    /// Chunks refused (NaN/Inf) and network outputs that were not finite.
    pub rejected_chunks: u64,
    pub bad_outputs: u64,
}

impl ActController {
    pub fn new(mut model: ActModel, params: ActParams, limits: &[(f32, f32); NUM_JOINTS]) -> Self {
        model.net.use_f16(params.precision == Precision::F16);
        let m = &model.manifest;
        let r = &m.robot;
        let dt = 1.0 / r.control_hz;
        let default_q = ActManifest::arr(&r.default_q);
        Self {
            default_q,
            scale: ActManifest::arr(&r.action_scale),
            clip: r.action_clip,
            kp: ActManifest::arr(&r.kp),
            kd: ActManifest::arr(&r.kd),
            obs: ActObservation::new(default_q, m.obs),
            obs_buf: Box::new([0.0; ACT_OBS_DIM]),
            feat: vec![0.0; m.arch.d_feat()],
            noise: [0.0; NUM_JOINTS],
            safety: SafetyLayer::new(
                limits,
                params.limit_margin - params.limit_overshoot,
                params.max_joint_speed * dt as f32,
            ),
            intents: IntentBuffer::new((dt * 1e9).round() as u64),
            held: None,
            prepared: 0,
            stop: m.stop_latent.as_ref().map(|v| {
                let mut z = [0.0; LATENT_DIM];
                z[..v.len()].copy_from_slice(v);
                z
            }),
            estopped: false,
            damping: false,
            rejected_chunks: 0,
            bad_outputs: 0,
            model,
            params,
        }
    }

    /// Loads the model and URDF named by `params` (paths relative to `base`).
    pub fn load(params: ActParams, base: &Path) -> anyhow::Result<Self> {
        params
            .check()
            .map_err(|(k, m)| anyhow::anyhow!("act parameter {k}: {m}"))?;
        let model = ActModel::load(&base.join(&params.model))?;
        let urdf_path = base.join(&params.urdf);
        let urdf = std::fs::read_to_string(&urdf_path)
            .map_err(|e| anyhow::anyhow!("{}: cannot read the URDF: {e}", urdf_path.display()))?;
        let limits = crate::kinematics::joint_limits(&urdf)
            .map_err(|e| anyhow::anyhow!("{}: {e}", urdf_path.display()))?;
        Ok(Self::new(model, params, &limits))
    }

    pub fn dt_ns(&self) -> u64 {
        self.intents.dt_ns()
    }

    /// Adds a chunk; a non-finite one is refused (the error says which value).
    /// Continues from `c` as the last command sent (replay of a recording that starts
    /// mid-run: the rate limiter then starts where the recorded run was).
    pub fn resume_from(&mut self, c: &JointCommand) {
        self.safety.resume_from(&c.motors.map(|m| m.q));
    }

    pub fn push_chunk(&mut self, c: &IntentChunk) -> Result<(), String> {
        self.intents
            .push(c)
            .inspect_err(|_| self.rejected_chunks += 1)
    }

    pub fn engage_estop(&mut self) {
        self.estopped = true;
    }

    pub fn estopped(&self) -> bool {
        self.estopped
    }

    /// Whether a latent is due at `t_ns` (a chunk covers it).
    pub fn has_latent(&self, t_ns: u64) -> bool {
        self.intents.at(t_ns).is_some()
    }

    fn no_latent(&self, command: JointCommand) -> ActTick {
        ActTick {
            command,
            source: IntentSource::None,
            chunk_index: 0,
            instruction_id: 0,
            frame: 0,
            latent: [0.0; LATENT_DIM],
        }
    }

    /// E-stop (if engaged) or damping for the state last seen (its tick), e.g. when the
    /// state stream went stale.
    pub fn fallback(&mut self, state_tick: u64) -> ActTick {
        self.safety.reset();
        self.damping = true;
        let kd = self.params.damping_kd;
        self.no_latent(if self.estopped {
            safety::estop(state_tick, kd)
        } else {
            safety::damping(state_tick, kd)
        })
    }

    /// DDIM start noise for a tick: a function of the seed and the state's tick only.
    fn draw_noise(&mut self, tick: u64) {
        let mut rng =
            daji_msgs::Rng::new(self.params.noise_seed ^ tick.wrapping_mul(0xD1B5_4A32_D192_ED03));
        for v in &mut self.noise {
            *v = rng.gaussian() as f32;
        }
    }

    /// One control tick answering `state`.
    pub fn tick(&mut self, state: &RobotState) -> ActTick {
        let p = self.prepare(state);
        self.finish(p)
    }

    /// A tick up to DAJI-Act's network: the state is in the history, the latent and the
    /// noise are chosen and the observation is built. [`Self::finish`] runs the network; a
    /// hot standby runs it only for the states it has to answer (the peer's command stands in
    /// for the rest), so a pair costs the control cores one network per state, not two.
    /// Call `finish` before the next `prepare`, or not at all.
    pub fn prepare(&mut self, state: &RobotState) -> PreparedTick {
        if self.estopped || !safety::state_is_finite(state) {
            return PreparedTick::Done(self.fallback(state.tick));
        }
        if self.damping {
            // Back from damping: the robot is not where the last target was.
            self.damping = false;
            self.safety.reset();
        }
        let t = state.robot_time_ns;
        self.obs.push_state(state);
        self.intents.forget_before(t.saturating_sub(self.dt_ns()));
        let latent = match self.intents.at(t) {
            Some(l) => {
                let h = Held {
                    z: *l.z,
                    chunk_index: l.chunk_index,
                    instruction_id: l.instruction_id,
                    frame: l.frame,
                    at_ns: t,
                };
                self.held = Some(h);
                Some((IntentSource::Chunk, h))
            }
            None => match self.held {
                Some(h) if t.saturating_sub(h.at_ns) <= self.params.intent_grace_ms * 1_000_000 => {
                    Some((IntentSource::Held, h))
                }
                // Past the grace period: the learned stop, a trained transition to a stand.
                _ => self.stop.map(|z| {
                    let h = Held {
                        z,
                        chunk_index: 0,
                        instruction_id: 0,
                        frame: 0,
                        at_ns: t,
                    };
                    (IntentSource::Stop, h)
                }),
            },
        };
        let Some((source, held)) = latent else {
            // Nothing to execute and no learned stop: stand (default pose through the rate
            // limiter); the observation records a zero action.
            let q = self.safety.apply(&self.default_q, &state.joints.q);
            self.obs.push_action(&[0.0; NUM_JOINTS]);
            return PreparedTick::Done(
                self.no_latent(safety::position(state.tick, &q, &self.kp, &self.kd)),
            );
        };
        self.obs.build(self.params.compliance, &mut self.obs_buf);
        self.draw_noise(state.tick);
        // This tick's place in the action history: `finish` (or the peer's command) fills it.
        self.obs.push_action(&[0.0; NUM_JOINTS]);
        self.prepared += 1;
        PreparedTick::Network(NetworkInput {
            number: self.prepared,
            state_tick: state.tick,
            q: state.joints.q,
            obs: *self.obs_buf,
            noise: self.noise,
            source,
            held,
        })
    }

    /// Runs the network of a prepared tick and the safety layer: the command.
    pub fn finish(&mut self, p: PreparedTick) -> ActTick {
        let n = match p {
            PreparedTick::Done(t) => return t,
            PreparedTick::Network(n) => n,
        };
        self.model.net.e_prop(&n.obs[..], &mut self.feat);
        let mut action = [0.0f32; NUM_JOINTS];
        self.model
            .net
            .decode(&self.feat, &n.held.z, &n.noise, &mut action);
        let clipped: [f32; NUM_JOINTS];
        let wanted = if action.iter().all(|v| v.is_finite()) {
            clipped = std::array::from_fn(|i| action[i].clamp(-self.clip, self.clip));
            action_to_targets(&clipped, self.clip, &self.scale, &self.default_q)
        } else {
            self.bad_outputs += 1;
            clipped = [0.0; NUM_JOINTS];
            self.default_q
        };
        debug_assert_eq!(n.number, self.prepared, "finish before the next prepare");
        if n.number == self.prepared {
            self.obs.replace_newest_action(&clipped);
        }
        let q = self.safety.apply(&wanted, &n.q);
        let h = n.held;
        ActTick {
            command: safety::position(n.state_tick, &q, &self.kp, &self.kd),
            source: n.source,
            chunk_index: h.chunk_index,
            instruction_id: h.instruction_id,
            frame: h.frame,
            latent: h.z,
        }
    }

    /// The observation the last tick decoded from (valid after a tick that had a latent).
    pub fn observation(&self) -> &[f32; ACT_OBS_DIM] {
        &self.obs_buf
    }

    /// This tick executed `action` (model units) and the command `c` instead of DAJI-Act's
    /// own: its history and rate limiter continue from them (teacher-driven distillation).
    pub fn executed_instead(&mut self, action: &[f32; NUM_JOINTS], c: &JointCommand) {
        let a = action.map(|v| v.clamp(-self.clip, self.clip));
        self.obs.replace_newest_action(&a);
        self.resume_from(c);
    }

    /// Model units of joint targets q: (q − default) / scale (unclipped).
    pub fn targets_to_action(&self, q: &[f32; NUM_JOINTS]) -> [f32; NUM_JOINTS] {
        std::array::from_fn(|i| (q[i] - self.default_q[i]) / self.scale[i])
    }

    /// A new episode: history, intents and the previous target are forgotten.
    pub fn reset_episode(&mut self) {
        self.obs.reset();
        self.intents.clear();
        self.held = None;
        self.safety.reset();
        self.damping = false;
    }
}

impl Controller for ActController {
    fn name(&self) -> String {
        format!("DAJI-Act {}", self.model.describe())
    }
    fn reset(&mut self) {
        self.reset_episode()
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        Ok(self.tick(state).command)
    }
}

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

/// Takes the inputs other than states: e-stop first, then chunks. True when the e-stop was
/// engaged now.
fn drain_inputs(
    ctl: &mut ActController,
    estop: &Subscriber<EStop>,
    chunks: &Subscriber<IntentChunk>,
) -> bool {
    let mut engaged_now = false;
    while let Ok(Some(e)) = estop.receive() {
        if e.engaged != 0 && !ctl.estopped() {
            log::error!(
                "E-STOP engaged (source {}): e-stop commands until restart",
                e.source
            );
            ctl.engage_estop();
            engaged_now = true;
        }
    }
    loop {
        match chunks.receive() {
            Ok(Some(c)) => {
                if let Err(e) = ctl.push_chunk(&c) {
                    log::error!("{e}");
                }
            }
            Ok(None) => break,
            Err(e) => log::warn!("intent chunk: {e}"),
        }
    }
    engaged_now
}

/// The node's health after a tick whose latent came from `source`.
fn tick_health(ctl: &ActController, source: IntentSource) -> (NodeHealth, &'static str) {
    match source {
        _ if ctl.estopped() => (NodeHealth::Error, "E-STOP"),
        IntentSource::Chunk => (NodeHealth::Ok, "executing intents"),
        IntentSource::Held => (NodeHealth::Warn, "intent late: holding the last latent"),
        IntentSource::None => (NodeHealth::Warn, "no intent: standing"),
        IntentSource::Stop => (NodeHealth::Warn, "no intent: stopping (the learned stop)"),
        IntentSource::Waiting => (NodeHealth::Ok, "waiting for intent"),
    }
}

fn log_stop(ctl: &ActController) {
    log::info!(
        "stopped: {} chunks refused, {} non-finite network outputs, {} safety interventions",
        ctl.rejected_chunks,
        ctl.bad_outputs,
        ctl.safety.interventions
    );
}

/// Parameters of a graph's `act` node, for in-process tools (eval, bench).
pub fn graph_act_params(
    graph: &daji_runtime::config::Graph,
    name: Option<&str>,
) -> anyhow::Result<(ActParams, PathBuf)> {
    let (index, node) = graph
        .config
        .nodes
        .iter()
        .enumerate()
        .find(|(_, n)| name.map_or(n.kind == "act", |x| n.name == x))
        .ok_or_else(|| anyhow::anyhow!("{}: no act node", graph.file.display()))?;
    let p: ActParams = parse_params(&graph.file, index, &node.params)?;
    Ok((p, daji_runtime::kind::graph_dir(&graph.file).to_path_buf()))
}

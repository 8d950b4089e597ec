//! DAJI-Act in-process: one tick from a state (prepare → network → finish), the intent
//! buffer, the safety layer and the stop behaviour; the node, the hot standby, evaluation and
//! training all drive this.

use std::path::Path;

use daji_msgs::{ExecutedIntent, IntentChunk, JointCommand, RobotState, LATENT_DIM, NUM_JOINTS};

use super::params::{ActParams, Precision};
use super::safety::{self, SafetyLayer};
use super::{ActManifest, ActModel};
use crate::controller::Controller;
use crate::intent::{IntentBuffer, IntentSource};
use crate::obs::{action_to_targets, ActObservation, ACT_OBS_DIM};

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

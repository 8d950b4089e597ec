//! The composite teacher that DAJI-Act is distilled from (paper Sec. 3.2, with the privileged
//! teacher replaced by real pretrained policies): the holosoma G1 walker on legs and waist,
//! following a velocity command, and scripted arm gestures on the arms.
//!
//! Composition ("hide", measured in `docs/teachers.md`): the walker is shown the
//! arms at their default pose at rest and its arm actions are ignored; the arm PD targets are
//! the script's pose plus a static gravity offset τ_g/kp (without it the arms sag 0.1–0.4 rad).
//! Commands switch hard; gestures blend over [`GESTURE_BLEND_S`].
//!
//! The same scripted references give DAJI-Act's training-only reference observation o_ref
//! ([`Reference::o_ref`]): per control tick, the commanded velocity, the walker's gait phase
//! and the arm targets with their velocities, at the paper's future and past offsets.

use std::path::Path;
use std::sync::Arc;

use daji_msgs::{JointCommand, RobotState, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use daji_control::controller::Controller;
use daji_control::obs::{position_command, GaitPhase};
use daji_control::policy::PolicyController;

/// Motor indices of the arms (left then right: shoulder pitch, roll, yaw, elbow, wrist roll,
/// pitch, yaw).
pub const ARM_START: usize = 15;
pub const ARM_JOINTS: usize = 14;
/// Gestures blend in and out over this long, s.
pub const GESTURE_BLEND_S: f64 = 1.0;

/// Scripted upper-body behaviours (targets from `docs/teachers.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Gesture {
    WaveRight,
    WaveLeft,
    /// Both arms raised overhead.
    RaiseArms,
    Clap,
    TPose,
}

/// Mirror of a right-arm target to the left arm (and back).
fn mirror(a: [f32; 7]) -> [f32; 7] {
    [a[0], -a[1], -a[2], a[3], -a[4], a[5], -a[6]]
}

impl Gesture {
    /// Arm joint targets (left arm then right arm) at `t` s into the gesture.
    pub fn arm_targets(self, t: f64, default_arms: &[f32; ARM_JOINTS]) -> [f32; ARM_JOINTS] {
        let tau = std::f64::consts::TAU;
        let left_default: [f32; 7] = std::array::from_fn(|i| default_arms[i]);
        let right_default: [f32; 7] = std::array::from_fn(|i| default_arms[7 + i]);
        let (left, right) = match self {
            Gesture::WaveRight | Gesture::WaveLeft => {
                let r = [
                    -2.25,
                    -0.5,
                    (-0.2 + 0.4 * (tau * t / 1.2).sin()) as f32,
                    0.3,
                    0.0,
                    0.0,
                    0.0,
                ];
                if self == Gesture::WaveRight {
                    (left_default, r)
                } else {
                    (mirror(r), right_default)
                }
            }
            Gesture::RaiseArms => {
                let p = (-2.9 + 0.15 * (tau * t / 3.0).sin()) as f32;
                let r = [p, -0.5, 0.0, 1.35, 0.0, 0.0, 0.0];
                (mirror(r), r)
            }
            Gesture::Clap => {
                let s = (1.0 - (tau * t / 1.0).cos()) / 2.0;
                let r = [-1.7, (-0.6 * (1.0 - s)) as f32, 0.0, 1.15, 0.0, 0.0, 0.0];
                (mirror(r), r)
            }
            Gesture::TPose => {
                let roll = (1.95 + 0.15 * (tau * t / 3.0).sin()) as f32;
                let r = [0.0, -roll, 0.0, 1.5, 0.0, 0.0, 0.0];
                (mirror(r), r)
            }
        };
        std::array::from_fn(|i| if i < 7 { left[i] } else { right[i - 7] })
    }
}

/// A behaviour: a velocity command for the walker and an optional gesture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Behaviour {
    pub name: &'static str,
    pub command: [f64; 3],
    pub gesture: Option<Gesture>,
}

const fn b(name: &'static str, command: [f64; 3], gesture: Option<Gesture>) -> Behaviour {
    Behaviour {
        name,
        command,
        gesture,
    }
}

/// Every behaviour the teacher demonstrates (and DAJI-Flow learns to ask for).
pub const BEHAVIOURS: &[Behaviour] = &[
    b("stand", [0.0, 0.0, 0.0], None),
    b("walk_forward", [0.5, 0.0, 0.0], None),
    b("walk_backward", [-0.3, 0.0, 0.0], None),
    b("turn_left", [0.0, 0.0, 0.5], None),
    b("turn_right", [0.0, 0.0, -0.5], None),
    b("sidestep_left", [0.0, 0.3, 0.0], None),
    b("sidestep_right", [0.0, -0.3, 0.0], None),
    b("walk_circle", [0.4, 0.0, 0.4], None),
    b("wave_right", [0.0, 0.0, 0.0], Some(Gesture::WaveRight)),
    b("wave_left", [0.0, 0.0, 0.0], Some(Gesture::WaveLeft)),
    b("raise_arms", [0.0, 0.0, 0.0], Some(Gesture::RaiseArms)),
    b("clap", [0.0, 0.0, 0.0], Some(Gesture::Clap)),
    b("t_pose", [0.0, 0.0, 0.0], Some(Gesture::TPose)),
    b("walk_and_wave", [0.4, 0.0, 0.0], Some(Gesture::WaveRight)),
];

pub fn behaviour(name: &str) -> Option<&'static Behaviour> {
    BEHAVIOURS.iter().find(|b| b.name == name)
}

/// Offsets (control ticks) of the reference frames in o_ref: the paper's future and past
/// offsets.
pub const REF_OFFSETS: [i64; 11] = [0, 1, 2, 3, 4, -1, -2, -4, -8, -12, -16];
/// One reference frame: command (3), gait phase sin L/R and cos L/R (4), arm targets relative
/// to the default pose (14), arm target velocities × [`ARM_VEL_SCALE`] (14).
pub const REF_FRAME: usize = 3 + 4 + 2 * ARM_JOINTS;
pub const REF_DIM: usize = REF_FRAME * REF_OFFSETS.len();
pub const ARM_VEL_SCALE: f32 = 0.2;

/// A scripted sequence of behaviours: (start s, behaviour), sorted, the first at 0.
#[derive(Debug, Clone, Serialize)]
pub struct Script {
    pub segments: Vec<(f64, &'static Behaviour)>,
}

impl Script {
    pub fn constant(b: &'static Behaviour) -> Self {
        Self {
            segments: vec![(0.0, b)],
        }
    }

    /// A random sequence for training: segments of 3–8 s, any behaviour.
    pub fn random(rng: &mut daji_msgs::Rng, seconds: f64) -> Self {
        Self::random_with(rng, seconds, 0.0, 1.0)
    }

    /// A random sequence: segments of 3–8 s, or with probability `long_p` of 10–20 s;
    /// behaviours drawn uniformly, standing gestures with weight `gesture_weight`.
    pub fn random_with(
        rng: &mut daji_msgs::Rng,
        seconds: f64,
        long_p: f64,
        gesture_weight: f64,
    ) -> Self {
        let weight = |b: &Behaviour| {
            if b.gesture.is_some() && b.command == [0.0; 3] {
                gesture_weight
            } else {
                1.0
            }
        };
        let total: f64 = BEHAVIOURS.iter().map(weight).sum();
        let mut segments = Vec::new();
        let mut t = 0.0;
        while t < seconds {
            let mut u = rng.uniform() * total;
            let mut pick = &BEHAVIOURS[BEHAVIOURS.len() - 1];
            for b in BEHAVIOURS {
                u -= weight(b);
                if u < 0.0 {
                    pick = b;
                    break;
                }
            }
            segments.push((t, pick));
            t += if long_p > 0.0 && rng.uniform() < long_p {
                10.0 + 10.0 * rng.uniform()
            } else {
                3.0 + 5.0 * rng.uniform()
            };
        }
        Self { segments }
    }

    /// A streaming sequence: a new behaviour (never the one before) every `period` s, drawn
    /// uniformly (the instruction-switch protocol of `daji eval --switch-every`).
    pub fn every(rng: &mut daji_msgs::Rng, seconds: f64, period: f64) -> Self {
        let mut segments: Vec<(f64, &'static Behaviour)> = Vec::new();
        let mut t = 0.0;
        while t < seconds {
            let prev = segments.last().map(|s| s.1.name);
            let choices: Vec<&'static Behaviour> =
                BEHAVIOURS.iter().filter(|b| Some(b.name) != prev).collect();
            let k = ((rng.uniform() * choices.len() as f64) as usize).min(choices.len() - 1);
            segments.push((t, choices[k]));
            t += period.max(0.1);
        }
        Self { segments }
    }

    fn segment_at(&self, t: f64) -> usize {
        self.segments
            .iter()
            .rposition(|(s, _)| t + 1e-9 >= *s)
            .unwrap_or(0)
    }

    pub fn behaviour_at(&self, t: f64) -> &'static Behaviour {
        self.segments[self.segment_at(t)].1
    }
}

/// The arm pose of a gesture (or the default arms) at time `t` of a segment that started at
/// `start`.
fn gesture_pose(g: Option<Gesture>, t: f64, default_arms: &[f32; ARM_JOINTS]) -> [f32; ARM_JOINTS] {
    match g {
        Some(g) => g.arm_targets(t, default_arms),
        None => *default_arms,
    }
}

/// The per-tick reference of a script, precomputed for its whole length (future offsets need
/// it): commands, the walker's gait phase (the walker's own clock replayed), arm targets.
#[derive(Debug, Clone)]
pub struct Reference {
    pub script: Script,
    pub dt: f64,
    pub commands: Vec<[f64; 3]>,
    pub phase: Vec<[f64; 2]>,
    pub arms: Vec<[f32; ARM_JOINTS]>,
    default_arms: [f32; ARM_JOINTS],
}

impl Reference {
    /// The arm joints of the default pose (what the arms return to without a gesture).
    pub fn default_arms(&self) -> &[f32; ARM_JOINTS] {
        &self.default_arms
    }

    /// `ticks` control ticks of `script` for a walker with gait clock `gait` (fresh).
    pub fn new(
        script: Script,
        ticks: usize,
        dt: f64,
        mut gait: Option<GaitPhase>,
        default_q: &[f32; NUM_JOINTS],
    ) -> Self {
        let default_arms: [f32; ARM_JOINTS] = std::array::from_fn(|i| default_q[ARM_START + i]);
        let mut commands = Vec::with_capacity(ticks + 1);
        let mut phase = Vec::with_capacity(ticks + 1);
        let mut arms = Vec::with_capacity(ticks + 1);
        for k in 0..=ticks {
            let t = k as f64 * dt;
            let si = script.segment_at(t);
            let (start, b) = script.segments[si];
            commands.push(b.command);
            // The walker advances its clock with the command before building its observation.
            if let Some(g) = gait.as_mut() {
                g.advance(b.command);
            }
            phase.push(gait.as_ref().map_or([0.0; 2], |g| g.phase));
            let now = gesture_pose(b.gesture, t - start, &default_arms);
            let a = if si > 0 && t - start < GESTURE_BLEND_S {
                let (pstart, pb) = script.segments[si - 1];
                let before = gesture_pose(pb.gesture, t - pstart, &default_arms);
                let x = (t - start) / GESTURE_BLEND_S;
                let w = (x * x * (3.0 - 2.0 * x)) as f32;
                std::array::from_fn(|i| before[i] + w * (now[i] - before[i]))
            } else if si == 0 && t < GESTURE_BLEND_S && b.gesture.is_some() {
                let x = t / GESTURE_BLEND_S;
                let w = (x * x * (3.0 - 2.0 * x)) as f32;
                std::array::from_fn(|i| default_arms[i] + w * (now[i] - default_arms[i]))
            } else {
                now
            };
            arms.push(a);
        }
        Self {
            script,
            dt,
            commands,
            phase,
            arms,
            default_arms,
        }
    }

    pub fn ticks(&self) -> usize {
        self.commands.len() - 1
    }

    fn frame(&self, k: i64, out: &mut [f32]) {
        let k = k.clamp(0, self.ticks() as i64) as usize;
        let c = self.commands[k];
        let p = self.phase[k];
        out[0..3].copy_from_slice(&c.map(|v| v as f32));
        out[3..7]
            .copy_from_slice(&[p[0].sin(), p[1].sin(), p[0].cos(), p[1].cos()].map(|v| v as f32));
        let prev = &self.arms[k.saturating_sub(1)];
        for i in 0..ARM_JOINTS {
            out[7 + i] = self.arms[k][i] - self.default_arms[i];
            out[7 + ARM_JOINTS + i] = (self.arms[k][i] - prev[i]) / self.dt as f32 * ARM_VEL_SCALE;
        }
    }

    /// DAJI-Act's reference observation at tick `k` ([`REF_DIM`] values).
    pub fn o_ref(&self, k: usize, out: &mut [f32]) {
        for (j, &o) in REF_OFFSETS.iter().enumerate() {
            self.frame(k as i64 + o, &mut out[j * REF_FRAME..(j + 1) * REF_FRAME]);
        }
    }
}

/// The reference of `script` for the walker of `spec` (its gait clock and default pose), over
/// `ticks` control ticks. Needs only the policy config, not the network.
pub fn reference_from_spec(
    spec: &daji_control::policy::PolicySpec,
    script: Script,
    ticks: usize,
) -> Reference {
    let default_q: [f32; NUM_JOINTS] = std::array::from_fn(|i| spec.default_q[i] as f32);
    Reference::new(
        script,
        ticks,
        1.0 / spec.control_hz,
        spec.gait_clock(),
        &default_q,
    )
}

/// E_ref's mean for every tick of `r` (the ground-truth latents of a distilled model).
pub fn encode_reference(
    m: &mut daji_control::act::ActModel,
    r: &Reference,
) -> anyhow::Result<Vec<[f32; daji_msgs::LATENT_DIM]>> {
    let d = m.manifest.arch.d_z;
    anyhow::ensure!(
        m.manifest.arch.d_ref == REF_DIM,
        "{}: arch.d_ref is {}, not the composite teacher's o_ref ({REF_DIM}): not a distilled model",
        m.file.display(),
        m.manifest.arch.d_ref
    );
    let (mut o, mut mu, mut lv) = (vec![0.0; REF_DIM], vec![0.0; d], vec![0.0; d]);
    Ok((0..=r.ticks())
        .map(|k| {
            r.o_ref(k, &mut o);
            m.net.e_ref(&o, &mut mu, &mut lv);
            let mut z = [0.0; daji_msgs::LATENT_DIM];
            z[..d].copy_from_slice(&mu);
            z
        })
        .collect())
}

/// Ticks of the stand reference averaged into the stop latent (after one second of it).
const STOP_TICKS: std::ops::Range<usize> = 50..300;

/// DAJI-Act's learned stop: E_ref's mean latent over the teacher's `stand` reference (zero
/// velocity, default arms) for the walker of `spec`, and its largest per-dimension spread over
/// those ticks (how constant it is). Decoding it from any motion is the trained transition to a
/// stand, what Act falls back to when its intents stop.
pub fn stop_latent(
    m: &mut daji_control::act::ActModel,
    spec: &daji_control::policy::PolicySpec,
) -> anyhow::Result<(Vec<f32>, f32)> {
    let stand = behaviour("stand").expect("the stand behaviour exists");
    let r = reference_from_spec(spec, Script::constant(stand), STOP_TICKS.end);
    let z = encode_reference(m, &r)?;
    let d = m.manifest.arch.d_z;
    let n = STOP_TICKS.len() as f32;
    let mean: Vec<f32> = (0..d)
        .map(|j| z[STOP_TICKS].iter().map(|v| v[j]).sum::<f32>() / n)
        .collect();
    let spread = (0..d)
        .map(|j| {
            let var = z[STOP_TICKS]
                .iter()
                .map(|v| (v[j] - mean[j]).powi(2))
                .sum::<f32>()
                / n;
            var.sqrt()
        })
        .fold(0.0, f32::max);
    Ok((mean, spread))
}

/// A second walker that labels the pure sidesteps (lateral command only), with its lateral
/// command scaled by `lateral_gain`. The PPO walker saturates at +0.24 / −0.20 m/s sideways for
/// any command up to ±1 m/s, short of the sidestep behaviours' 0.3; FastSAC commanded 0.6
/// sidesteps 0.28 / −0.27 (`daji eval configs/teacher-walk.toml --scenarios vel:0:0.6:0`,
/// with the FastSAC walker's config in the graph). The reference
/// (and so E_ref's latents) keeps the behaviour's own command; only the label changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidestepTeacher {
    /// The walker's policy config.
    pub walker: std::path::PathBuf,
    /// Its lateral command is the behaviour's times this.
    pub lateral_gain: f64,
}

/// Whether `cmd` is a pure sidestep (lateral only), the commands a [`SidestepTeacher`] labels.
pub fn is_sidestep(cmd: [f64; 3]) -> bool {
    cmd[0] == 0.0 && cmd[2] == 0.0 && cmd[1] != 0.0
}

/// The joints a walker is shown at their default pose ("hide" composition): the arms.
const ARMS_HIDDEN: [bool; NUM_JOINTS] = {
    let mut m = [false; NUM_JOINTS];
    let mut i = ARM_START;
    while i < NUM_JOINTS {
        m[i] = true;
        i += 1;
    }
    m
};

/// The walker + scripted arms, as a [`Controller`] that follows a [`Reference`] tick by tick.
pub struct CompositeTeacher {
    pub walker: PolicyController,
    /// Labels the pure sidesteps instead of `walker` (with its lateral gain). It steps every
    /// tick on the same state, and both walkers' last-action inputs are set to the targets
    /// used, so either can take over at a behaviour switch with a consistent history.
    sidestep: Option<(PolicyController, f64)>,
    gravity: daji_sim::LocalBodies,
    reference: Option<Arc<Reference>>,
    k: usize,
    default_q: [f32; NUM_JOINTS],
    kp: [f32; NUM_JOINTS],
    kd: [f32; NUM_JOINTS],
    /// The joint targets of the last step.
    pub targets: [f32; NUM_JOINTS],
}

impl CompositeTeacher {
    /// Loads the walker (a policy config) and the sim model (for the arms' gravity offsets).
    pub fn load(walker: &Path, sim: &daji_sim::G1Sim) -> anyhow::Result<Self> {
        let mut walker = PolicyController::load(walker)?;
        anyhow::ensure!(
            walker.spec.gait.is_some(),
            "{}: the composite teacher needs a velocity-command walker with a gait clock",
            walker.spec.name
        );
        walker.hide_joints(ARMS_HIDDEN);
        let (kp, kd) = walker.gains();
        Ok(Self {
            default_q: walker.default_q(),
            gravity: daji_sim::LocalBodies::new(Arc::clone(sim.model()), sim.map().clone()),
            walker,
            sidestep: None,
            reference: None,
            k: 0,
            kp,
            kd,
            targets: [0.0; NUM_JOINTS],
        })
    }

    /// The composite teacher of `walker`, with `sidestep` labelling the pure sidesteps.
    pub fn load_with(
        walker: &Path,
        sidestep: Option<&SidestepTeacher>,
        sim: &daji_sim::G1Sim,
    ) -> anyhow::Result<Self> {
        let mut t = Self::load(walker, sim)?;
        if let Some(s) = sidestep {
            t.set_sidestep(s)?;
        }
        Ok(t)
    }

    /// Lets the walker of `s` label the pure sidesteps. It must share the main walker's gait
    /// clock, default pose and gains: the reference (E_ref's input) and the PD loop are the
    /// main walker's.
    pub fn set_sidestep(&mut self, s: &SidestepTeacher) -> anyhow::Result<()> {
        anyhow::ensure!(
            s.lateral_gain.is_finite() && s.lateral_gain > 0.0,
            "sidestep walker {}: lateral gain {} must be a positive number",
            s.walker.display(),
            s.lateral_gain
        );
        let mut w = PolicyController::load(&s.walker)?;
        let name = &w.spec.name;
        anyhow::ensure!(
            w.spec.gait == self.walker.spec.gait,
            "sidestep walker {name}: its gait clock differs from {}'s (the reference's)",
            self.walker.spec.name
        );
        anyhow::ensure!(
            w.default_q() == self.default_q && w.gains() == (self.kp, self.kd),
            "sidestep walker {name}: its default pose or PD gains differ from {}'s",
            self.walker.spec.name
        );
        anyhow::ensure!(
            w.spec.control_hz == self.walker.spec.control_hz,
            "sidestep walker {name}: control rate {} Hz, not {} Hz",
            w.spec.control_hz,
            self.walker.spec.control_hz
        );
        w.hide_joints(ARMS_HIDDEN);
        self.sidestep = Some((w, s.lateral_gain));
        Ok(())
    }

    /// A fresh gait clock like the walker's (for [`Reference::new`]).
    pub fn gait_clock(&self) -> Option<GaitPhase> {
        self.walker.spec.gait_clock()
    }

    pub fn default_q(&self) -> [f32; NUM_JOINTS] {
        self.default_q
    }

    pub fn gains(&self) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS]) {
        (self.kp, self.kd)
    }

    /// The reference for `script` over `ticks` control ticks.
    pub fn reference(&self, script: Script, ticks: usize) -> Reference {
        reference_from_spec(&self.walker.spec, script, ticks)
    }

    /// The command `c` was executed this tick instead of the teacher's: the walker's next
    /// last-action input is `c`'s leg and waist targets (the arms are hidden from it), so its
    /// label for the next state depends on that state only, not on the teacher's own
    /// unexecuted history.
    pub fn executed(&mut self, c: &JointCommand) {
        let q = c.motors.map(|m| m.q);
        self.walker.executed_targets(&q, ARM_START);
        if let Some((w, _)) = self.sidestep.as_mut() {
            w.executed_targets(&q, ARM_START);
        }
    }

    fn reset_walkers(&mut self) {
        self.walker.reset();
        if let Some((w, _)) = self.sidestep.as_mut() {
            w.reset();
        }
    }

    /// Starts following `r` from its tick 0 (and resets the walkers).
    pub fn follow(&mut self, r: Arc<Reference>) {
        self.reset_walkers();
        self.reference = Some(r);
        self.k = 0;
    }
}

impl Controller for CompositeTeacher {
    fn name(&self) -> String {
        match &self.sidestep {
            None => format!("teacher: {} + scripted arms", self.walker.spec.name),
            Some((w, g)) => format!(
                "teacher: {} (sidesteps: {}, lateral command ×{g}) + scripted arms",
                self.walker.spec.name, w.spec.name
            ),
        }
    }
    fn reset(&mut self) {
        self.reset_walkers();
        self.k = 0;
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        let r = self
            .reference
            .as_ref()
            .ok_or("the composite teacher has no reference to follow")?;
        let k = self.k.min(r.ticks());
        let cmd = r.commands[k];
        self.walker.set_command(cmd)?;
        let mut c = self.walker.step(state)?;
        if let Some((w, gain)) = self.sidestep.as_mut() {
            w.set_command([cmd[0], cmd[1] * *gain, cmd[2]])?;
            let s = w.step(state)?;
            if is_sidestep(cmd) {
                c = s;
            }
            // Both walkers' next last action is the one used (the other's is overwritten).
            let q = c.motors.map(|m| m.q);
            self.walker.executed_targets(&q, ARM_START);
            w.executed_targets(&q, ARM_START);
        }
        let mut pose = self.default_q;
        pose[ARM_START..].copy_from_slice(&r.arms[k]);
        let tau = self.gravity.gravity_torques(&pose);
        for i in 0..NUM_JOINTS {
            self.targets[i] = if i >= ARM_START {
                pose[i] + (tau[i] / self.kp[i].max(1e-3) as f64) as f32
            } else {
                c.motors[i].q
            };
        }
        self.k += 1;
        Ok(position_command(state, &self.targets, &self.kp, &self.kd))
    }
}

/// DAJI-Act fed with ground-truth latents: E_ref's mean over a scripted [`Reference`]
/// (encoded when the episode starts), sent as intent chunks on the same schedule as the `flow`
/// node's. What Table 1 evaluates, and what drives the sim during distillation.
pub struct ReferenceAct {
    pub act: daji_control::act::ActController,
    latents: Vec<[f32; daji_msgs::LATENT_DIM]>,
    schedule: daji_control::intent::ChunkSchedule,
}

impl ReferenceAct {
    pub fn new(act: daji_control::act::ActController) -> Self {
        let dt = act.dt_ns();
        Self {
            act,
            latents: Vec::new(),
            schedule: daji_control::intent::ChunkSchedule::new(dt, 1),
        }
    }

    /// Starts a new episode that follows `r` from its tick 0.
    pub fn follow(&mut self, r: &Reference) -> anyhow::Result<()> {
        self.act.reset_episode();
        self.schedule.reset();
        self.latents = encode_reference(&mut self.act.model, r)?;
        Ok(())
    }
}

impl Controller for ReferenceAct {
    fn name(&self) -> String {
        format!(
            "{} with E_ref latents of the scripted references",
            Controller::name(&self.act)
        )
    }
    fn reset(&mut self) {
        self.act.reset_episode();
        self.schedule.reset();
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        if self.latents.is_empty() {
            return Err("no reference to follow".into());
        }
        let dt = self.act.dt_ns();
        self.schedule.observe(state.robot_time_ns);
        while let Some(due) = self.schedule.due(state.robot_time_ns) {
            let mut c: daji_msgs::IntentChunk = daji_msgs::Message::zeroed();
            c.chunk_index = due.chunk_index;
            c.first_frame_ns = due.first_frame_ns;
            let k0 = ((due.first_frame_ns + dt / 2) / dt) as usize;
            for (j, row) in c.latents.iter_mut().enumerate() {
                *row = self.latents[(k0 + j).min(self.latents.len() - 1)];
            }
            self.act.push_chunk(&c)?;
        }
        Ok(self.act.tick(state).command)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn default_q() -> [f32; NUM_JOINTS] {
        let mut q = [0.0f32; NUM_JOINTS];
        q[ARM_START..ARM_START + 7].copy_from_slice(&[0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0]);
        q[ARM_START + 7..].copy_from_slice(&[0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]);
        q
    }

    #[test]
    fn left_gestures_mirror_the_right_ones_and_keep_the_other_arm_at_default() {
        let d = default_q();
        let arms: [f32; ARM_JOINTS] = std::array::from_fn(|i| d[ARM_START + i]);
        for t in [0.0, 0.3, 1.7] {
            let r = Gesture::WaveRight.arm_targets(t, &arms);
            let l = Gesture::WaveLeft.arm_targets(t, &arms);
            let right: [f32; 7] = std::array::from_fn(|i| r[7 + i]);
            let left: [f32; 7] = std::array::from_fn(|i| l[i]);
            assert_eq!(mirror(right), left, "t = {t}");
            assert_eq!(
                &r[..7],
                &arms[..7],
                "waving right leaves the left arm alone"
            );
            assert_eq!(&l[7..], &arms[7..]);
        }
        // Both-arm gestures are symmetric.
        for g in [Gesture::RaiseArms, Gesture::Clap, Gesture::TPose] {
            let a = g.arm_targets(0.4, &arms);
            let left: [f32; 7] = std::array::from_fn(|i| a[i]);
            let right: [f32; 7] = std::array::from_fn(|i| a[7 + i]);
            assert_eq!(mirror(right), left, "{g:?}");
        }
    }

    #[test]
    fn o_ref_holds_frames_at_the_paper_offsets_with_blended_gestures() {
        let script = Script {
            segments: vec![
                (0.0, behaviour("walk_forward").unwrap()),
                (2.0, behaviour("raise_arms").unwrap()),
            ],
        };
        let dt = 0.02;
        let gait = GaitPhase::new(
            1.0,
            dt,
            [0.0, std::f64::consts::PI],
            [std::f64::consts::PI; 2],
            0.01,
        );
        let r = Reference::new(script, 300, dt, Some(gait), &default_q());
        assert_eq!(REF_DIM, 385);
        let mut o = vec![0.0; REF_DIM];
        let mut f = vec![0.0; REF_FRAME];
        let k = 100; // t = 2.0 s: the switch
        r.o_ref(k, &mut o);
        for (j, &off) in REF_OFFSETS.iter().enumerate() {
            r.frame(k as i64 + off, &mut f);
            assert_eq!(
                &o[j * REF_FRAME..(j + 1) * REF_FRAME],
                &f[..],
                "offset {off}"
            );
        }
        // Offset +1 already holds the new command (stand: 0), offset −1 still walks.
        assert_eq!(o[REF_FRAME], 0.0);
        assert_eq!(o[5 * REF_FRAME], 0.5);
        // The walker's clock: pinned to (π, π) while standing, advancing while walking.
        assert!((r.phase[k + 1][0] - std::f64::consts::PI).abs() < 1e-12);
        assert!((r.phase[1][0] - 2.0 * 2.0 * std::f64::consts::PI * dt).abs() < 1e-9);
        // The raise blends over 1 s: halfway there at t = 2.5 s, there at 3 s.
        let full = Gesture::RaiseArms
            .arm_targets(1.0, &std::array::from_fn(|i| default_q()[ARM_START + i]));
        let d0 = default_q()[ARM_START];
        let half = r.arms[125][0];
        let x = 0.5f32;
        let full_125 = Gesture::RaiseArms
            .arm_targets(0.5, &std::array::from_fn(|i| default_q()[ARM_START + i]))[0];
        assert!((half - (d0 + x * (full_125 - d0))).abs() < 1e-5, "{half}");
        assert!((r.arms[150][0] - full[0]).abs() < 1e-5);
        // Arm velocities are the scaled finite difference; reference ends clamp.
        r.frame(126, &mut f);
        let v = (r.arms[126][0] - r.arms[125][0]) / dt as f32 * ARM_VEL_SCALE;
        assert!((f[7 + ARM_JOINTS] - v).abs() < 1e-4);
        let mut a = vec![0.0; REF_FRAME];
        r.frame(-5, &mut a);
        r.frame(0, &mut f);
        assert_eq!(a, f);
    }
}

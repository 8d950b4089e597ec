//! Scripted references: a behaviour script → per-tick commands, arm targets and the reference
//! observation o_ref; E_ref latents of them and the learned stop latent.

use daji_msgs::NUM_JOINTS;
use serde::Serialize;

use super::behaviours::behaviour;
use super::behaviours::Behaviour;
use super::behaviours::Gesture;
use super::behaviours::ARM_JOINTS;
use super::behaviours::ARM_START;
use super::behaviours::BEHAVIOURS;
use super::behaviours::GESTURE_BLEND_S;
use daji_control::obs::GaitPhase;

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

    pub(super) fn segment_at(&self, t: f64) -> usize {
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
pub(super) fn gesture_pose(
    g: Option<Gesture>,
    t: f64,
    default_arms: &[f32; ARM_JOINTS],
) -> [f32; ARM_JOINTS] {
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
    pub(super) default_arms: [f32; ARM_JOINTS],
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

    pub(super) fn frame(&self, k: i64, out: &mut [f32]) {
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
pub(super) const STOP_TICKS: std::ops::Range<usize> = 50..300;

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

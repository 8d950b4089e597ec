//! `daji train act`'s options and the model shape, observation scales and node parameters
//! they imply.

use std::path::{Path, PathBuf};

use daji_msgs::{JOINT_NAMES, NUM_JOINTS};
use daji_sim::SimConfig;
use serde::{Deserialize, Serialize};

use crate::teacher::{CompositeTeacher, SidestepTeacher, ARM_START, REF_DIM};
use daji_control::act::manifest::RobotSpec;
use daji_control::act::{ActArch, ActParams, Trigger};
use daji_control::obs::{ActObsScales, ACT_OBS_DIM};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ActTrainConfig {
    /// The walker's policy config (the composite teacher's legs).
    pub walker: PathBuf,
    /// The G1 MJCF (relative to the working directory); the rest of the sim is
    /// [`SimConfig::default`].
    pub sim_model: PathBuf,
    /// Initial joint noise of every episode, rad.
    pub initial_q_noise: f64,
    /// The URDF for DAJI-Act's joint limits.
    pub urdf: PathBuf,
    pub seed: u64,
    pub iterations: u64,
    /// Control ticks collected per iteration (over all workers).
    pub ticks_per_iter: u64,
    pub steps_per_iter: u64,
    pub batch: usize,
    pub lr: f64,
    /// Final learning rate of the cosine decay.
    pub lr_min: f64,
    pub kl_beta: f64,
    pub grad_clip: f64,
    /// Rows kept (FIFO).
    pub buffer_rows: usize,
    pub episode_s: f64,
    pub workers: usize,
    /// Pushes during collection: every `push_interval_s`, up to `push_velocity` m/s.
    pub push_interval_s: f64,
    pub push_velocity: f64,
    /// Iterations whose ticks are (partly) teacher-driven: β = 1, 0.5, 0.25, … then 0.
    pub warm_iterations: u64,
    /// Size of the intent latent (64 in the paper; 16 for its ablation).
    #[serde(default = "d_z_default")]
    pub d_z: usize,
    /// Probability of a long (10–20 s) segment in the random scripts (else 3–8 s).
    #[serde(default)]
    pub long_segments: f64,
    /// Sampling weight of the standing gestures relative to the other behaviours.
    #[serde(default = "one")]
    pub gesture_weight: f64,
    /// Start from this trained model (its weights and observation normalisation) instead of
    /// the seeded initialisation: a fine-tune on its own schedule.
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// Keep E_ref fixed: the latents it gives every reference, and so the DAJI-Flow dataset
    /// and any Flow model trained on it, stay valid.
    #[serde(default)]
    pub freeze_encoder: bool,
    /// Ticks of the initial student's rollouts collected into the buffer before the first
    /// iteration (a fine-tune's; 0: none).
    #[serde(default)]
    pub prefill_ticks: u64,
    /// Gradient steps of linear learning-rate warm-up.
    #[serde(default)]
    pub warmup_steps: u64,
    /// Tell the teacher, every student-driven tick, the command that was executed: its next
    /// last-action input is the student's, so each label depends on the visited state only.
    /// Off, the walker runs on its own unexecuted action history, which on standing gestures
    /// drifts 0.03–0.09 rad from the executed one (`examples/teacher_history.rs`).
    #[serde(default)]
    pub teacher_sees_executed: bool,
    /// The collection's safety band: how far past the URDF limits the student's targets may
    /// go (the Act node's `limit_overshoot`). 0, targets clamped at the limits, is what every
    /// shipped stage was collected with; the node deploys with 0.3.
    #[serde(default)]
    pub limit_overshoot: f32,
    /// A second walker that labels the pure sidesteps (E_ref's input, and so every latent,
    /// is unchanged by it).
    #[serde(default)]
    pub sidestep: Option<SidestepTeacher>,
}

pub(super) fn one() -> f64 {
    1.0
}

pub(super) fn d_z_default() -> usize {
    64
}

impl Default for ActTrainConfig {
    fn default() -> Self {
        Self {
            walker: "configs/policies/holosoma_g1_walk.toml".into(),
            sim_model: daji_msgs::assets::g1_scene(),
            initial_q_noise: 0.05,
            urdf: daji_msgs::assets::g1_urdf(),
            seed: 1,
            iterations: 60,
            ticks_per_iter: 30_000,
            steps_per_iter: 250,
            batch: 1024,
            lr: 5e-4,
            lr_min: 5e-5,
            kl_beta: 1e-4,
            grad_clip: 1.0,
            buffer_rows: 300_000,
            episode_s: 20.0,
            workers: 2,
            push_interval_s: 4.0,
            push_velocity: 0.4,
            warm_iterations: 3,
            d_z: 64,
            long_segments: 0.0,
            gesture_weight: 1.0,
            init_from: None,
            freeze_encoder: false,
            prefill_ticks: 0,
            warmup_steps: 0,
            teacher_sees_executed: false,
            limit_overshoot: 0.0,
            sidestep: None,
        }
    }
}

impl ActTrainConfig {
    pub fn sim(&self) -> SimConfig {
        SimConfig {
            model: self.sim_model.clone(),
            initial_q_noise: self.initial_q_noise,
            ..SimConfig::default()
        }
    }

    /// β of iteration `i`.
    pub fn teacher_prob(&self, i: u64) -> f64 {
        if i >= self.warm_iterations {
            0.0
        } else {
            0.5f64.powi(i as i32)
        }
    }
}

/// Model action units: legs and waist as the walker (0.25 rad per unit), arms 0.5 (gestures
/// reach 3.1 rad from the default pose).
pub const ARM_ACTION_SCALE: f32 = 0.5;
/// Teacher targets beyond ±this many action units are clipped (model `action_clip`).
pub const ACTION_CLIP: f32 = 20.0;
/// One training row: observation, o_ref, teacher targets.
pub(super) const ROW: usize = ACT_OBS_DIM + REF_DIM + NUM_JOINTS;

/// The architecture: the paper's, with this teacher's reference observation.
pub fn arch(d_z: usize) -> ActArch {
    ActArch {
        d_ref: REF_DIM,
        d_z,
        ..ActArch::default()
    }
}

pub(super) fn robot_spec(teacher: &CompositeTeacher) -> RobotSpec {
    let (kp, kd) = teacher.gains();
    let mut scale = teacher.walker.action_scale();
    scale[ARM_START..]
        .iter_mut()
        .for_each(|s| *s = ARM_ACTION_SCALE);
    RobotSpec {
        joint_names: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        default_q: teacher.default_q().to_vec(),
        action_scale: scale.to_vec(),
        action_clip: ACTION_CLIP,
        kp: kp.to_vec(),
        kd: kd.to_vec(),
        control_hz: teacher.walker.spec.control_hz,
    }
}

pub(super) fn obs_scales() -> ActObsScales {
    ActObsScales {
        ang_vel: 0.25,
        gravity: 1.0,
        joint_pos: 1.0,
        joint_vel: 0.05,
        action: 1.0,
    }
}

/// The Act node's parameters for the student at `model` during `cfg`'s collection: lockstep,
/// the run's noise seed and safety band.
pub fn act_params(model: &Path, cfg: &ActTrainConfig) -> ActParams {
    ActParams {
        urdf: cfg.urdf.clone(),
        trigger: Trigger::State,
        noise_seed: cfg.seed,
        limit_overshoot: cfg.limit_overshoot,
        ..ActParams::new(model.to_path_buf())
    }
}

/// The options that change what is learned, said in the start-up line and the provenance.
pub(super) fn options_note(cfg: &ActTrainConfig) -> String {
    let mut s = String::new();
    if cfg.freeze_encoder {
        s += ", E_ref frozen";
    }
    if cfg.teacher_sees_executed {
        s += ", the teacher sees the executed command";
    }
    if cfg.limit_overshoot > 0.0 {
        s += &format!(
            ", student targets up to {} rad past the URDF limits",
            cfg.limit_overshoot
        );
    }
    if let Some(st) = &cfg.sidestep {
        s += &format!(
            ", pure sidesteps labelled by {} with the lateral command ×{}",
            st.walker.display(),
            st.lateral_gain
        );
    }
    s
}

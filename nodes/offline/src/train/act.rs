//! `daji train act`: DAJI-Act by student-driven in-loop distillation (paper Sec. 3.2, Stage 2),
//! scaled to a 2-core CPU.
//!
//! Each iteration:
//! 1. **Collect** (worker threads, each with its own MuJoCo G1, composite teacher and student):
//!    randomized 20 s behaviour scripts (command switches, gestures, pushes). The student
//!    (DAJI-Act with z = E_ref's mean, as deployed) drives the sim; the frozen teacher labels
//!    every visited state. A tick executes the teacher's command instead with probability β
//!    (β = 1 in iteration 0, the warm start, then halving, then 0), so the final data comes
//!    from student-visited states. Rows: the student's 812-D observation (the runtime's
//!    builder), o_ref, the teacher's targets in the model's action units.
//! 2. **Train** on a FIFO buffer of the most recent rows: the denoising MSE of the teacher
//!    action (x̂₀-parameterised, cosine schedule T = 50) + β_KL·KL(q(z|o_ref) ‖ N(0, I)), with
//!    z sampled by reparameterisation, Adam and gradient clipping 1.0.
//! 3. **Checkpoint** the model, the optimiser moments and the run state; `--resume` goes on.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use daji_msgs::{JOINT_NAMES, NUM_JOINTS};
use daji_sim::{G1Sim, PushConfig, SimConfig};
use serde::{Deserialize, Serialize};

use super::adam::Adam;
use super::{derive_seed, fmt_duration};
use crate::act_candle::ActNetCandle;
use crate::eval::FallCriteria;
use crate::teacher::{CompositeTeacher, ReferenceAct, Script, SidestepTeacher, ARM_START, REF_DIM};
use daji_control::act::manifest::{ActManifest, RobotSpec, MANIFEST_FORMAT};
use daji_control::act::{ActArch, ActController, ActModel, ActNet, ActParams, Trigger};
use daji_control::controller::Controller;
use daji_control::obs::{ActObsScales, ACT_OBS_DIM};

/// Model action units: legs and waist as the walker (0.25 rad per unit), arms 0.5 (gestures
/// reach 3.1 rad from the default pose).
pub const ARM_ACTION_SCALE: f32 = 0.5;
/// Teacher targets beyond ±this many action units are clipped (model `action_clip`).
pub const ACTION_CLIP: f32 = 20.0;
const ROW: usize = ACT_OBS_DIM + REF_DIM + NUM_JOINTS;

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

fn one() -> f64 {
    1.0
}

fn d_z_default() -> usize {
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

/// What one iteration's collection saw.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CollectStats {
    pub episodes: u64,
    pub falls: u64,
    pub ticks: u64,
    /// Ticks the teacher's command was executed.
    pub teacher_ticks: u64,
}

impl CollectStats {
    fn add(&mut self, o: &CollectStats) {
        self.episodes += o.episodes;
        self.falls += o.falls;
        self.ticks += o.ticks;
        self.teacher_ticks += o.teacher_ticks;
    }

    /// Share of the rollouts that stayed up, % (0 with none).
    fn success_pct(&self) -> f64 {
        if self.episodes > 0 {
            100.0 * (self.episodes - self.falls) as f64 / self.episodes as f64
        } else {
            0.0
        }
    }
}

/// One line of `train_log.csv`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IterLog {
    pub iteration: u64,
    pub beta: f64,
    pub episodes: u64,
    pub falls: u64,
    pub ticks: u64,
    pub buffer: usize,
    pub mse: f64,
    pub kl: f64,
    pub grad_norm: f64,
    pub lr: f64,
    pub collect_s: f64,
    pub train_s: f64,
}

/// Run state saved with each checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunState {
    config: ActTrainConfig,
    /// Iterations done.
    done: u64,
    log: Vec<IterLog>,
    obs_mean: Vec<f32>,
    obs_std: Vec<f32>,
    /// The provenance of the `init_from` model, carried into this one's.
    #[serde(default)]
    init_provenance: Option<String>,
}

/// The architecture: the paper's, with this teacher's reference observation.
pub fn arch(d_z: usize) -> ActArch {
    ActArch {
        d_ref: REF_DIM,
        d_z,
        ..ActArch::default()
    }
}

fn robot_spec(teacher: &CompositeTeacher) -> RobotSpec {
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

fn obs_scales() -> ActObsScales {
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

/// Collects `ticks` control ticks of episodes `first..` with the student at `model`.
#[allow(clippy::too_many_arguments)]
fn collect(
    cfg: &ActTrainConfig,
    model: &Path,
    iteration: u64,
    worker: u64,
    ticks: u64,
    beta: f64,
    rows: &mut Vec<f32>,
) -> anyhow::Result<CollectStats> {
    let base = Path::new(".");
    let mut sim_cfg = cfg.sim();
    sim_cfg.push = (cfg.push_velocity > 0.0).then_some(PushConfig {
        interval_s: cfg.push_interval_s,
        max_velocity: cfg.push_velocity,
    });
    let probe = G1Sim::new(&sim_cfg, base)?;
    let mut teacher = CompositeTeacher::load_with(&cfg.walker, cfg.sidestep.as_ref(), &probe)?;
    drop(probe);
    let act = ActController::load(act_params(model, cfg), base)?;
    let mut student = ReferenceAct::new(act);
    let dt = 1.0 / teacher.walker.spec.control_hz;
    let ep_ticks = (cfg.episode_s / dt).round() as usize;
    let fall = FallCriteria::default();
    let mut stats = CollectStats::default();
    let mut o_ref = vec![0.0f32; REF_DIM];
    let mut e = 0u64;
    while stats.ticks < ticks {
        let ep_seed = derive_seed(cfg.seed, 1 + iteration * 64 + worker, e);
        e += 1;
        let mut rng = daji_msgs::Rng::new(ep_seed);
        let script = Script::random_with(
            &mut rng,
            cfg.episode_s,
            cfg.long_segments,
            cfg.gesture_weight,
        );
        let reference = Arc::new(teacher.reference(script, ep_ticks));
        let mut sim = G1Sim::new(
            &SimConfig {
                seed: ep_seed,
                ..sim_cfg.clone()
            },
            base,
        )?;
        Controller::reset(&mut teacher);
        teacher.follow(Arc::clone(&reference));
        student.follow(&reference)?;
        stats.episodes += 1;
        let mut state = sim.state();
        for k in 0..ep_ticks {
            let tcmd = teacher.step(&state).map_err(anyhow::Error::msg)?;
            let scmd = student.step(&state).map_err(anyhow::Error::msg)?;
            let label = student.act.targets_to_action(&teacher.targets);
            reference.o_ref(k, &mut o_ref);
            rows.extend_from_slice(student.act.observation());
            rows.extend_from_slice(&o_ref);
            rows.extend(label.iter().map(|v| v.clamp(-ACTION_CLIP, ACTION_CLIP)));
            stats.ticks += 1;
            let cmd = if beta > 0.0 && rng.uniform() < beta {
                student.act.executed_instead(&label, &tcmd);
                stats.teacher_ticks += 1;
                tcmd
            } else {
                scmd
            };
            if cfg.teacher_sees_executed {
                teacher.executed(&cmd);
            }
            sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
            state = sim.state();
            if fall.fallen(&state) {
                stats.falls += 1;
                break;
            }
        }
    }
    Ok(stats)
}

/// Collects `ticks` ticks over `cfg.workers` threads: one result per worker, in worker order
/// (so a run is reproducible).
fn collect_parallel(
    cfg: &ActTrainConfig,
    model: &Path,
    iteration: u64,
    ticks: u64,
    beta: f64,
) -> Vec<anyhow::Result<(Vec<f32>, CollectStats)>> {
    let per = ticks.div_ceil(cfg.workers as u64);
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..cfg.workers as u64)
            .map(|w| {
                s.spawn(move || {
                    let mut rows = Vec::with_capacity(per as usize * ROW);
                    let st = collect(cfg, model, iteration, w, per, beta, &mut rows)?;
                    Ok((rows, st))
                })
            })
            .collect();
        hs.into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a worker panicked")))
            })
            .collect()
    })
}

/// The options that change what is learned, said in the start-up line and the provenance.
fn options_note(cfg: &ActTrainConfig) -> String {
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

/// The episode-seed stream of the prefill collection (apart from every iteration's).
const PREFILL_STREAM: u64 = 1 << 20;

/// FIFO of training rows.
struct Buffer {
    rows: Vec<f32>,
    cap: usize,
    /// Next row to overwrite once full.
    head: usize,
}

impl Buffer {
    fn len(&self) -> usize {
        self.rows.len() / ROW
    }
    fn extend(&mut self, new: &[f32]) {
        for r in new.chunks_exact(ROW) {
            if self.len() < self.cap {
                self.rows.extend_from_slice(r);
            } else {
                self.rows[self.head * ROW..(self.head + 1) * ROW].copy_from_slice(r);
                self.head = (self.head + 1) % self.cap;
            }
        }
    }
    fn row(&self, i: usize) -> &[f32] {
        &self.rows[i * ROW..(i + 1) * ROW]
    }
}

/// Per-dimension mean and std of the observations in `rows` (std floored at 1e-2; constant
/// inputs such as the compliance flags get 1).
fn obs_stats(rows: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let n = (rows.len() / ROW) as f64;
    let mut sum = vec![0.0f64; ACT_OBS_DIM];
    let mut sq = vec![0.0f64; ACT_OBS_DIM];
    for r in rows.chunks_exact(ROW) {
        for i in 0..ACT_OBS_DIM {
            let v = r[i] as f64;
            sum[i] += v;
            sq[i] += v * v;
        }
    }
    let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    let std = (0..ACT_OBS_DIM)
        .map(|i| {
            let var = (sq[i] / n - (sum[i] / n).powi(2)).max(0.0);
            let s = var.sqrt();
            if s < 1e-6 {
                1.0
            } else {
                s.max(1e-2) as f32
            }
        })
        .collect();
    (mean, std)
}

/// The trainable network and its optimiser.
struct Learner {
    varmap: VarMap,
    net: ActNetCandle,
    adam: Adam,
    rng: daji_msgs::Rng,
}

impl Learner {
    fn new(init_weights: &Path, seed: u64, d_z: usize) -> anyhow::Result<Self> {
        let mut varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = ActNetCandle::new(arch(d_z), vb)?;
        varmap.load(init_weights)?;
        let vars: std::collections::HashMap<String, Var> =
            varmap.data().lock().expect("varmap").clone();
        let adam = Adam::new(&vars)?;
        Ok(Self {
            varmap,
            net,
            adam,
            rng: daji_msgs::Rng::new(derive_seed(seed, 7, 0)),
        })
    }

    fn gaussians(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.rng.gaussian() as f32).collect()
    }

    /// One gradient step on a random minibatch; returns (mse, kl, grad norm).
    fn step(
        &mut self,
        buf: &Buffer,
        batch: usize,
        lr: f64,
        cfg: &ActTrainConfig,
    ) -> anyhow::Result<(f64, f64, f64)> {
        let dev = Device::Cpu;
        let (mut obs, mut oref, mut act) = (
            Vec::with_capacity(batch * ACT_OBS_DIM),
            Vec::with_capacity(batch * REF_DIM),
            Vec::with_capacity(batch * NUM_JOINTS),
        );
        for _ in 0..batch {
            let i = (self.rng.uniform() * buf.len() as f64) as usize;
            let r = buf.row(i.min(buf.len() - 1));
            obs.extend_from_slice(&r[..ACT_OBS_DIM]);
            oref.extend_from_slice(&r[ACT_OBS_DIM..ACT_OBS_DIM + REF_DIM]);
            act.extend_from_slice(&r[ACT_OBS_DIM + REF_DIM..]);
        }
        let obs = Tensor::from_vec(obs, (batch, ACT_OBS_DIM), &dev)?;
        let oref = Tensor::from_vec(oref, (batch, REF_DIM), &dev)?;
        let a = Tensor::from_vec(act, (batch, NUM_JOINTS), &dev)?;
        let d_z = self.net.arch.d_z;
        let (mu, logvar) = self.net.e_ref(&oref)?;
        let (mu, logvar) = if cfg.freeze_encoder {
            (mu.detach(), logvar.detach())
        } else {
            (mu, logvar)
        };
        let logvar = logvar.clamp(-12.0, 6.0)?;
        let eps_z = Tensor::from_vec(self.gaussians(batch * d_z), (batch, d_z), &dev)?;
        let z = (&mu + (logvar.affine(0.5, 0.0)?.exp()? * eps_z)?)?;
        let feat = self.net.e_prop(&obs)?;
        let cond = Tensor::cat(&[&feat, &z], 1)?;
        // Timesteps: half at the two the sampler visits (τ = T, T/2), half uniform in 1..=T.
        let sched = self.net.schedule().clone();
        let t_max = sched.t_max();
        let visit = sched.sampling_steps(self.net.arch.sampling_steps);
        let mut taus = Vec::with_capacity(batch);
        let (mut sa, mut s1a) = (Vec::with_capacity(batch), Vec::with_capacity(batch));
        for _ in 0..batch {
            let tau = if self.rng.uniform() < 0.5 {
                visit[((self.rng.uniform() * visit.len() as f64) as usize).min(visit.len() - 1)]
            } else {
                1 + ((self.rng.uniform() * t_max as f64) as usize).min(t_max - 1)
            };
            let ab = sched.alpha_bar(tau);
            taus.push(tau as f32);
            sa.push(ab.sqrt() as f32);
            s1a.push((1.0 - ab).max(0.0).sqrt() as f32);
        }
        let eps_a = Tensor::from_vec(
            self.gaussians(batch * NUM_JOINTS),
            (batch, NUM_JOINTS),
            &dev,
        )?;
        let sa = Tensor::from_vec(sa, (batch, 1), &dev)?;
        let s1a = Tensor::from_vec(s1a, (batch, 1), &dev)?;
        let x = (a.broadcast_mul(&sa)? + eps_a.broadcast_mul(&s1a)?)?;
        let tau = Tensor::from_vec(taus, batch, &dev)?;
        let x0 = self.net.denoise(&x, &tau, &cond)?;
        let mse = (x0 - &a)?.sqr()?.sum(1)?.mean(0)?;
        let kl = ((mu.sqr()? + logvar.exp()? - &logvar)? - 1.0)?
            .sum(1)?
            .mean(0)?
            .affine(0.5, 0.0)?;
        let loss = (&mse + (&kl * cfg.kl_beta)?)?;
        let grads = loss.backward()?;
        let norm = self.adam.apply(&grads, lr, cfg.grad_clip)?;
        Ok((
            mse.to_scalar::<f32>()? as f64,
            kl.to_scalar::<f32>()? as f64,
            norm,
        ))
    }

    /// The weights as the deployment network reads them (plus the observation normalisation).
    fn write_weights(&self, path: &Path, mean: &[f32], std: &[f32]) -> anyhow::Result<()> {
        let mut w = daji_control::nn::TensorWriter::default();
        let data = self.varmap.data().lock().expect("varmap");
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for n in names {
            let t = data[n].as_tensor();
            let v: Vec<f32> = t.flatten_all()?.to_vec1()?;
            w.add(n, t.dims(), &v);
        }
        if !mean.is_empty() {
            w.add("obs_norm.mean", &[ACT_OBS_DIM], mean);
            w.add("obs_norm.std", &[ACT_OBS_DIM], std);
        }
        w.write(path)
    }
}

/// Cosine decay from `lr` to `lr_min`, after a linear warm-up over `warmup_steps` (which
/// lets a fresh Adam's moments settle before full-size steps move a trained model).
fn cosine_lr(cfg: &ActTrainConfig, step: u64, total: u64) -> f64 {
    let x = (step as f64 / total.max(1) as f64).min(1.0);
    let lr = cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + (std::f64::consts::PI * x).cos());
    if step < cfg.warmup_steps {
        lr * (step + 1) as f64 / cfg.warmup_steps as f64
    } else {
        lr
    }
}

fn manifest(
    teacher: &CompositeTeacher,
    cfg: &ActTrainConfig,
    trained: bool,
    provenance: String,
) -> ActManifest {
    ActManifest {
        format: MANIFEST_FORMAT.into(),
        name: format!("daji-act-g1-{}d-distilled-seed{}", cfg.d_z, cfg.seed),
        trained,
        weights: "weights.safetensors".into(),
        provenance,
        arch: arch(cfg.d_z),
        robot: robot_spec(teacher),
        obs: obs_scales(),
        stop_latent: None,
    }
}

fn write_model(
    dir: &Path,
    m: &ActManifest,
    learner: &Learner,
    mean: &[f32],
    std: &[f32],
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    learner.write_weights(&dir.join("weights.safetensors"), mean, std)?;
    daji_control::model_file::write_manifest(dir, m)
}

/// What a resumed run may change: its length and the script distribution (a curriculum
/// stage). Everything else comes from the checkpoint.
#[derive(Debug, Clone, Default)]
pub struct ResumeChanges {
    pub long_segments: Option<f64>,
    pub gesture_weight: Option<f64>,
}

/// Runs (or resumes) a training run into `out`.
pub fn train(
    cfg: ActTrainConfig,
    out: &Path,
    resume: bool,
    changes: &ResumeChanges,
) -> anyhow::Result<PathBuf> {
    let ckpt = out.join("checkpoint");
    let state_file = ckpt.join("state.json");
    let (cfg, mut state) = if resume {
        let s: RunState = serde_json::from_str(
            &std::fs::read_to_string(&state_file)
                .map_err(|e| anyhow::anyhow!("{}: {e}", state_file.display()))?,
        )?;
        let mut c = s.config.clone();
        // Only the length of the run and the script distribution may change on resume.
        c.iterations = cfg.iterations.max(s.done);
        if let Some(p) = changes.long_segments {
            c.long_segments = p;
        }
        if let Some(w) = changes.gesture_weight {
            c.gesture_weight = w;
        }
        let mut s = s;
        s.config = c.clone();
        (c, s)
    } else {
        (
            cfg.clone(),
            RunState {
                config: cfg,
                done: 0,
                log: Vec::new(),
                obs_mean: Vec::new(),
                obs_std: Vec::new(),
                init_provenance: None,
            },
        )
    };
    std::fs::create_dir_all(&ckpt)?;
    let probe = G1Sim::new(&cfg.sim(), Path::new("."))?;
    let teacher = CompositeTeacher::load_with(&cfg.walker, cfg.sidestep.as_ref(), &probe)?;
    drop(probe);
    let student_dir = ckpt.join("student");
    let learner_init = ckpt.join("init.safetensors");
    if !resume {
        let net = match &cfg.init_from {
            Some(from) => {
                let e = |m: String| anyhow::anyhow!("--init-from {}: {m}", from.display());
                let init = ActModel::load(from).map_err(|err| e(err.to_string()))?;
                anyhow::ensure!(
                    init.manifest.trained,
                    e("its manifest says trained = false".into())
                );
                anyhow::ensure!(
                    init.manifest.arch == arch(cfg.d_z),
                    e(format!(
                        "its architecture ({:?}) is not this run's (d_z {})",
                        init.manifest.arch, cfg.d_z
                    ))
                );
                let (mean, std) =
                    init.net.obs_norm().cloned().ok_or_else(|| {
                        e("its weights have no obs_norm.mean / obs_norm.std".into())
                    })?;
                // The student's inputs keep the normalisation the model was trained with.
                state.obs_mean = mean;
                state.obs_std = std;
                state.init_provenance = Some(init.manifest.provenance.clone());
                init.net
            }
            // The paper's initialisation: Xavier uniform, zero final modulation and output.
            None => ActNet::seeded(arch(cfg.d_z), cfg.seed, true),
        };
        net.to_tensors().write(&learner_init)?;
        let m = manifest(&teacher, &cfg, false, "distillation in progress".into());
        ActModel::save(&m, &net, &student_dir)?;
    }
    let mut learner = Learner::new(
        &if resume {
            student_dir.join("weights.safetensors")
        } else {
            learner_init.clone()
        },
        cfg.seed,
        cfg.d_z,
    )?;
    if cfg.freeze_encoder {
        let n = learner.adam.freeze("e_ref.");
        anyhow::ensure!(n > 0, "the network has no e_ref.* parameters to freeze");
    }
    if !state.obs_mean.is_empty() {
        learner.net.set_obs_norm(&state.obs_mean, &state.obs_std)?;
    }
    if resume {
        learner.adam.load(&ckpt.join("adam.safetensors"))?;
        learner.rng = daji_msgs::Rng::new(derive_seed(cfg.seed, 7, state.done));
        println!(
            "resuming {} after iteration {} of {} (the row buffer refills from new rollouts); scripts: long segments p = {}, standing-gesture weight {}",
            out.display(),
            state.done,
            cfg.iterations,
            cfg.long_segments,
            cfg.gesture_weight
        );
    }
    let mut buf = Buffer {
        rows: Vec::new(),
        cap: cfg.buffer_rows,
        head: 0,
    };
    let total_steps = cfg.iterations * cfg.steps_per_iter;
    let first = state.done;
    let mut log_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join("train_log.csv"))?;
    if !resume {
        writeln!(
            log_file,
            "iteration,beta,episodes,falls,ticks,buffer,mse,kl,grad_norm,lr,collect_s,train_s"
        )?;
    }
    println!(
        "daji train act: {} iterations × ({} ticks on {} workers + {} steps of {}), buffer {} rows, seed {}{}{}",
        cfg.iterations,
        cfg.ticks_per_iter,
        cfg.workers,
        cfg.steps_per_iter,
        cfg.batch,
        cfg.buffer_rows,
        cfg.seed,
        cfg.init_from
            .as_ref()
            .map_or(String::new(), |p| format!(", from {}", p.display())),
        options_note(&cfg)
    );
    if !resume && cfg.prefill_ticks > 0 {
        // A fine-tune starts on a buffer of the initial student's own rollouts: training the
        // first iterations on a few dozen episodes over-fits them.
        let t0 = Instant::now();
        let mut st = CollectStats::default();
        for r in collect_parallel(&cfg, &student_dir, PREFILL_STREAM, cfg.prefill_ticks, 0.0) {
            let (rows, s) = r?;
            buf.extend(&rows);
            st.add(&s);
        }
        println!(
            "prefill: {} rows from {} rollouts of the initial student (success {:.1}%) in {}",
            buf.len(),
            st.episodes,
            st.success_pct(),
            fmt_duration(t0.elapsed().as_secs_f64())
        );
    }
    // The ETA counts iterations only (not the prefill).
    let t_run = Instant::now();
    for it in state.done..cfg.iterations {
        let beta = cfg.teacher_prob(it);
        let t0 = Instant::now();
        let results = collect_parallel(&cfg, &student_dir, it, cfg.ticks_per_iter, beta);
        let mut st = CollectStats::default();
        for r in results {
            let (rows, s) = r?;
            buf.extend(&rows);
            st.add(&s);
            if state.obs_mean.is_empty() {
                // Normalisation from the first (teacher-driven) data, fixed from then on.
                let (m, sd) = obs_stats(&rows);
                state.obs_mean = m;
                state.obs_std = sd;
                learner.net.set_obs_norm(&state.obs_mean, &state.obs_std)?;
            }
        }
        let collect_s = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let (mut mse, mut kl, mut gn) = (0.0, 0.0, 0.0);
        let mut lr = cfg.lr;
        for s in 0..cfg.steps_per_iter {
            lr = cosine_lr(&cfg, it * cfg.steps_per_iter + s, total_steps);
            let (a, b, c) = learner.step(&buf, cfg.batch, lr, &cfg)?;
            mse += a;
            kl += b;
            gn += c;
        }
        let n = cfg.steps_per_iter.max(1) as f64;
        let train_s = t1.elapsed().as_secs_f64();
        let entry = IterLog {
            iteration: it,
            beta,
            episodes: st.episodes,
            falls: st.falls,
            ticks: st.ticks,
            buffer: buf.len(),
            mse: mse / n,
            kl: kl / n,
            grad_norm: gn / n,
            lr,
            collect_s,
            train_s,
        };
        writeln!(
            log_file,
            "{},{},{},{},{},{},{:.6},{:.4},{:.4},{:.3e},{:.1},{:.1}",
            entry.iteration,
            entry.beta,
            entry.episodes,
            entry.falls,
            entry.ticks,
            entry.buffer,
            entry.mse,
            entry.kl,
            entry.grad_norm,
            entry.lr,
            entry.collect_s,
            entry.train_s
        )?;
        state.log.push(entry);
        state.done = it + 1;
        // Checkpoint: the student the next collection runs, the optimiser and the run state.
        let m = manifest(&teacher, &cfg, false, "distillation in progress".into());
        write_model(&student_dir, &m, &learner, &state.obs_mean, &state.obs_std)?;
        learner.adam.save(&ckpt.join("adam.safetensors"))?;
        std::fs::write(&state_file, serde_json::to_string_pretty(&state)?)?;
        let done = (it + 1 - first) as f64;
        let eta = t_run.elapsed().as_secs_f64() / done * (cfg.iterations - it - 1) as f64;
        let succ = st.success_pct();
        println!(
            "iter {:>3}/{}  β {:.2}  rollouts {:>3} (student {} ticks, success {:>5.1}%)  buffer {:>6}  mse {:.4}  kl {:.2}  |g| {:.2}  lr {:.1e}  collect {:.0} s train {:.0} s  ETA {}",
            it + 1,
            cfg.iterations,
            beta,
            st.episodes,
            st.ticks - st.teacher_ticks,
            succ,
            buf.len(),
            mse / n,
            kl / n,
            gn / n,
            lr,
            collect_s,
            train_s,
            fmt_duration(eta)
        );
    }
    let last = state.log.last();
    let mut provenance = format!(
        "distilled by `daji train act` (seed {}, {} iterations, {} control ticks of student-driven \
         in-loop distillation{}) from the composite teacher: {} on legs and waist + scripted arm \
         gestures (hide composition), {} behaviours; final denoising MSE {:.4}, KL {:.2}",
        cfg.seed,
        state.done,
        state.log.iter().map(|l| l.ticks).sum::<u64>(),
        options_note(&cfg),
        teacher.walker.spec.name,
        crate::teacher::BEHAVIOURS.len(),
        last.map_or(f64::NAN, |l| l.mse),
        last.map_or(f64::NAN, |l| l.kl),
    );
    if let (Some(from), Some(p)) = (&cfg.init_from, &state.init_provenance) {
        provenance = format!(
            "{provenance}; a fine-tune started from {} (long segments p = {}, standing-gesture weight {}), whose provenance is: {p}",
            from.display(),
            cfg.long_segments,
            cfg.gesture_weight,
        );
    }
    let m = manifest(&teacher, &cfg, true, provenance);
    let file = write_model(out, &m, &learner, &state.obs_mean, &state.obs_std)?;
    // The learned stop comes from the trained E_ref: the model written, then its stop latent.
    let mut model = ActModel::load(&file)?;
    let (stop, spread) = crate::teacher::stop_latent(&mut model, &teacher.walker.spec)?;
    log::info!("stop latent: E_ref of the stand reference (spread over time {spread:.2e})");
    let m = ActManifest {
        stop_latent: Some(stop),
        ..m
    };
    let file = daji_control::model_file::write_manifest(out, &m)?;
    ActModel::load(&file)?;
    Ok(file)
}

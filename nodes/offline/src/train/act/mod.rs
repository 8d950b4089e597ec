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

mod checkpoint;
mod collect;
mod config;
mod learner;

pub use checkpoint::ResumeChanges;
pub use collect::CollectStats;
pub use config::{act_params, arch, ActTrainConfig};

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use daji_sim::G1Sim;

use super::{derive_seed, fmt_duration};
use crate::teacher::CompositeTeacher;
use checkpoint::manifest;
use checkpoint::write_model;
use checkpoint::IterLog;
use checkpoint::RunState;
use collect::collect_parallel;
use config::options_note;
use daji_control::act::manifest::ActManifest;
use daji_control::act::{ActModel, ActNet};
use learner::cosine_lr;
use learner::obs_stats;
use learner::Buffer;
use learner::Learner;
use learner::PREFILL_STREAM;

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

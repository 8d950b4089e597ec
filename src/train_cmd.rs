//! `daji train …`: distillation of DAJI-Act, the latent dataset for DAJI-Flow, and DAJI-Flow.

use std::path::PathBuf;

use clap::Subcommand;
use daji_offline::phrases::PhrasingSet;
use daji_offline::teacher::{SidestepTeacher, BEHAVIOURS};
use daji_offline::train::act::{train, ActTrainConfig};
use daji_offline::train::flow::FlowTrainConfig;

// Parsed once per process: the size of the Flow variant costs nothing worth boxing for.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
pub enum TrainCmd {
    /// Distil DAJI-Act from the composite teacher (walker + scripted arms) by student-driven
    /// in-loop distillation; checkpoints every iteration, --resume goes on.
    Act {
        #[arg(long, default_value = "models/daji-act-g1")]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        iterations: Option<u64>,
        /// Control ticks collected per iteration.
        #[arg(long)]
        ticks_per_iter: Option<u64>,
        /// Gradient steps per iteration.
        #[arg(long)]
        steps_per_iter: Option<u64>,
        #[arg(long)]
        batch: Option<usize>,
        #[arg(long)]
        workers: Option<usize>,
        #[arg(long)]
        lr: Option<f64>,
        /// Intent latent size (64 as in the paper; 16 for the ablation).
        #[arg(long, default_value_t = 64)]
        d_z: usize,
        /// Probability of a long (10–20 s) behaviour segment in the training scripts
        /// (else 3–8 s); also changes a resumed run.
        #[arg(long)]
        long_segments: Option<f64>,
        /// Sampling weight of the standing gestures; also changes a resumed run.
        #[arg(long)]
        gesture_weight: Option<f64>,
        /// Iterations with teacher-driven ticks (β = 1, 0.5, … then 0); 0 starts
        /// student-driven, as a fine-tune of a trained model should.
        #[arg(long)]
        warm_iterations: Option<u64>,
        /// Start from this trained DAJI-Act model (folder or manifest.toml), its weights and
        /// observation normalisation, on this run's own schedule: a fine-tune.
        #[arg(long, conflicts_with = "resume")]
        init_from: Option<PathBuf>,
        /// Keep E_ref fixed, so the latents of every behaviour (the DAJI-Flow dataset, and
        /// the Flow model trained on it) stay valid; needs --init-from.
        #[arg(long, requires = "init_from")]
        freeze_encoder: bool,
        /// Ticks of the initial student's rollouts in the buffer before the first iteration
        /// (e.g. a full buffer, 300000, for a fine-tune); needs --init-from.
        #[arg(long, requires = "init_from")]
        prefill_ticks: Option<u64>,
        /// Gradient steps of linear learning-rate warm-up.
        #[arg(long)]
        warmup_steps: Option<u64>,
        /// Each student-driven tick, give the teacher the executed command as its last action,
        /// so its labels depend on the visited state only (not on its own unexecuted history).
        #[arg(long)]
        teacher_sees_executed: bool,
        /// How far past the URDF limits the student's targets may go while collecting (the
        /// Act node's `limit_overshoot`; default 0, as every shipped stage was collected).
        #[arg(long)]
        limit_overshoot: Option<f32>,
        /// A second walker that labels the pure sidesteps (e.g.
        /// configs/policies/holosoma_g1_walk_fastsac.toml); E_ref's input is unchanged.
        #[arg(long)]
        sidestep_walker: Option<PathBuf>,
        /// The sidestep walker's lateral command is the behaviour's times this.
        #[arg(long, requires = "sidestep_walker", default_value_t = 2.0)]
        sidestep_gain: f64,
        /// Continue the run in OUT from its last checkpoint.
        #[arg(long)]
        resume: bool,
    },
    /// E_ref mean latents over the reference of every behaviour (and random switch
    /// sequences): the DAJI-Flow dataset.
    Extract {
        #[arg(long, default_value = "models/daji-act-g1")]
        model: PathBuf,
        #[arg(long, default_value = "models/latents")]
        out: PathBuf,
        /// Length of every sequence, s.
        #[arg(long, default_value_t = 60.0)]
        seconds: f64,
        /// Random switch sequences besides one per behaviour.
        #[arg(long, default_value_t = 32)]
        switch_sequences: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Train DAJI-Flow on the extracted latents paired with the training phrasings (flow
    /// matching, scheduled self-conditioning); checkpoints, --resume goes on.
    Flow {
        /// Output of `daji train extract`.
        #[arg(long, default_value = "models/latents")]
        data: PathBuf,
        #[arg(long, default_value = "models/daji-flow-g1")]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long)]
        steps: Option<u64>,
        #[arg(long)]
        batch: Option<usize>,
        #[arg(long)]
        lr: Option<f64>,
        /// Chunks unrolled per self-conditioned step (K_sc).
        #[arg(long)]
        sc_depth: Option<usize>,
        /// Sequences per self-conditioned step.
        #[arg(long)]
        sc_batch: Option<usize>,
        /// Teacher-forced training only (the paper's w/o Self-Cond. ablation).
        #[arg(long)]
        no_self_conditioning: bool,
        /// Steps between checkpoints (and validation).
        #[arg(long)]
        checkpoint_every: Option<u64>,
        /// The all-MiniLM-L6-v2 folder.
        #[arg(long)]
        text_dir: Option<PathBuf>,
        /// Continue the run in OUT from its last checkpoint.
        #[arg(long)]
        resume: bool,
        /// Start OUT from another run's snapshot (its checkpoint/before-self-conditioning)
        /// and finish that run's schedule; with --no-self-conditioning this is the ablation.
        #[arg(long, conflicts_with = "resume")]
        branch_from: Option<PathBuf>,
        /// Checkpoint and stop after this step (--resume goes on).
        #[arg(long)]
        stop_after: Option<u64>,
        /// Probability of training a sample on the null text (the empty instruction) instead
        /// of its phrasing, for classifier-free guidance at deployment.
        #[arg(long)]
        text_dropout: Option<f64>,
        /// The guidance weight the model's manifest gets (needs --text-dropout).
        #[arg(long)]
        guidance: Option<f64>,
        /// Start from this model's weights (its folder or a weights.safetensors) instead of
        /// the seeded initialisation: a second training stage on its own schedule.
        #[arg(long, conflicts_with_all = ["resume", "branch_from"])]
        init_from: Option<PathBuf>,
        /// Fractions of the run where p_sc starts rising from 0, and where it reaches 1.
        #[arg(long)]
        sc_start: Option<f64>,
        #[arg(long)]
        sc_full: Option<f64>,
        /// Warm-up steps of the learning rate.
        #[arg(long)]
        warmup: Option<u64>,
        /// Pooled text in the AdaLN conditioning as well as in the cross-attention.
        #[arg(long)]
        pooled_text: bool,
        /// Probability that a sample starts just after a behaviour switch.
        #[arg(long)]
        p_switch: Option<f64>,
        /// Probability that a sample starts at frame 0 (empty history).
        #[arg(long)]
        p_start: Option<f64>,
        /// Pad each instruction's token features with [PAD] to N tokens (reproduces the
        /// shipped model's first stages, which were trained on padded features).
        #[arg(long, value_name = "N")]
        text_pad_to: Option<usize>,
        /// Held-out items scored at each checkpoint (default 64).
        #[arg(long, value_name = "N")]
        val_items: Option<usize>,
        /// Learning-rate multiplier of the pooled-text branch (needs --pooled-text).
        #[arg(long, value_name = "X")]
        text_lr_mult: Option<f64>,
        /// Probability that a teacher-forced sample's history comes from another
        /// behaviour (its text and target unchanged): the text must win over the history.
        #[arg(long, value_name = "P")]
        p_foreign_history: Option<f64>,
        /// Weight of the cross-entropy of a linear behaviour read-out of the pooled-text
        /// embedding, trained beside the network (needs --pooled-text).
        #[arg(long, value_name = "W")]
        text_aux_weight: Option<f64>,
        /// Train on 15 phrasings per behaviour instead of 7 (the held-out ones stay out).
        #[arg(long)]
        extra_phrasings: bool,
        /// Train on 23 phrasings per behaviour (implies --extra-phrasings).
        #[arg(long)]
        more_phrasings: bool,
        /// Train on the written phrasings and the corpus generated from
        /// data/phrases/lexicon.toml (implies --more-phrasings).
        #[arg(long)]
        lexicon: bool,
        /// Probability that a phrased sample's cross-attention sees the null text's tokens
        /// while the pooled text keeps the phrasing (needs --pooled-text).
        #[arg(long, value_name = "P")]
        token_dropout: Option<f64>,
        /// Probability that a sample's phrasing has one word left out (each
        /// leave-one-word-out variant encoded once).
        #[arg(long, value_name = "P")]
        word_dropout: Option<f64>,
        /// Gaussian noise of this standard deviation (relative to the feature's RMS) on every
        /// training sample's pooled text feature (needs --pooled-text).
        #[arg(long, value_name = "SIGMA")]
        text_noise: Option<f64>,
        /// Keep the text noise out of the span of the behaviours' mean training features
        /// (and the null text's): it perturbs only what phrasings differ by beyond that.
        #[arg(long, requires = "text_noise")]
        text_noise_off_span: bool,
    },
    /// Which behaviour DAJI-Flow plans for each behaviour's phrasing, open loop without the
    /// simulator (Flow's history is its own chunks, as Act executes them): each chunk gets
    /// the behaviour of its nearest dataset chunk; from an empty history and after
    /// switches from standing and walking forward.
    Probe {
        #[arg(long, default_value = "models/daji-flow-g1")]
        model: PathBuf,
        #[arg(long, default_value = "models/latents")]
        data: PathBuf,
        /// development, validation, test, train (data/phrases/) or a phrasing file (TOML:
        /// behaviour = ["phrasing", …]).
        #[arg(long, default_value = "development", value_parser = PhrasingSet::parse)]
        phrasings: PhrasingSet,
        /// Chunks generated per rollout (0.3 s each).
        #[arg(long, default_value_t = 20)]
        chunks: usize,
        /// Classifier-free guidance weight instead of the model's.
        #[arg(long)]
        guidance: Option<f64>,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Every phrasing from every start (default: one per start, rotating).
        #[arg(long)]
        every_phrasing: bool,
        /// Sentence-only sampling: the instruction enters through the pooled text alone.
        #[arg(long)]
        sentence_only: bool,
        #[arg(long)]
        json: Option<PathBuf>,
    },
    /// List the behaviours of the composite teacher.
    Behaviours,
    /// Print the training corpus generated from data/phrases/lexicon.toml (behaviour, tab,
    /// sentence), as `daji train flow --lexicon` trains on it.
    Corpus {
        /// Only this behaviour's sentences.
        #[arg(long)]
        behaviour: Option<String>,
    },
}

pub fn run(cmd: TrainCmd) -> anyhow::Result<()> {
    match cmd {
        TrainCmd::Act {
            out,
            seed,
            iterations,
            ticks_per_iter,
            steps_per_iter,
            batch,
            workers,
            lr,
            d_z,
            long_segments,
            gesture_weight,
            warm_iterations,
            init_from,
            freeze_encoder,
            prefill_ticks,
            warmup_steps,
            teacher_sees_executed,
            limit_overshoot,
            sidestep_walker,
            sidestep_gain,
            resume,
        } => {
            for (k, v) in [
                ("--long-segments", long_segments),
                ("--gesture-weight", gesture_weight),
            ] {
                if let Some(v) = v {
                    anyhow::ensure!(v.is_finite() && v >= 0.0, "{k} must be ≥ 0, found {v}");
                }
            }
            anyhow::ensure!(
                (1..=daji_msgs::LATENT_DIM).contains(&d_z),
                "--d-z must be 1..={}",
                daji_msgs::LATENT_DIM
            );
            let d = ActTrainConfig::default();
            let cfg = ActTrainConfig {
                seed,
                iterations: iterations.unwrap_or(d.iterations),
                ticks_per_iter: ticks_per_iter.unwrap_or(d.ticks_per_iter),
                steps_per_iter: steps_per_iter.unwrap_or(d.steps_per_iter),
                batch: batch.unwrap_or(d.batch),
                workers: workers.unwrap_or(d.workers).max(1),
                lr: lr.unwrap_or(d.lr),
                d_z,
                long_segments: long_segments.unwrap_or(d.long_segments),
                gesture_weight: gesture_weight.unwrap_or(d.gesture_weight),
                warm_iterations: warm_iterations.unwrap_or(d.warm_iterations),
                init_from,
                freeze_encoder,
                prefill_ticks: prefill_ticks.unwrap_or(d.prefill_ticks),
                warmup_steps: warmup_steps.unwrap_or(d.warmup_steps),
                teacher_sees_executed,
                limit_overshoot: limit_overshoot.unwrap_or(d.limit_overshoot),
                sidestep: sidestep_walker.map(|walker| SidestepTeacher {
                    walker,
                    lateral_gain: sidestep_gain,
                }),
                ..d
            };
            anyhow::ensure!(
                cfg.batch > 0 && cfg.iterations > 0,
                "--batch and --iterations must be > 0"
            );
            let changes = daji_offline::train::act::ResumeChanges {
                long_segments,
                gesture_weight,
            };
            let file = train(cfg, &out, resume, &changes)?;
            println!("wrote {}", file.display());
            Ok(())
        }
        TrainCmd::Extract {
            model,
            out,
            seconds,
            switch_sequences,
            seed,
        } => {
            let d = ActTrainConfig::default();
            let file = daji_offline::train::extract::extract(
                &model,
                &d.walker,
                &d.sim(),
                &out,
                seconds,
                switch_sequences,
                seed,
            )?;
            println!("wrote {}", file.display());
            Ok(())
        }
        TrainCmd::Flow {
            data,
            out,
            seed,
            steps,
            batch,
            lr,
            sc_depth,
            sc_batch,
            no_self_conditioning,
            checkpoint_every,
            text_dir,
            resume,
            branch_from,
            stop_after,
            text_dropout,
            guidance,
            init_from,
            sc_start,
            sc_full,
            warmup,
            pooled_text,
            p_switch,
            p_start,
            text_pad_to,
            val_items,
            text_lr_mult,
            p_foreign_history,
            text_aux_weight,
            extra_phrasings,
            more_phrasings,
            lexicon,
            token_dropout,
            word_dropout,
            text_noise,
            text_noise_off_span,
        } => {
            let d = FlowTrainConfig::default();
            let cfg = FlowTrainConfig {
                data,
                seed,
                steps: steps.unwrap_or(d.steps),
                batch: batch.unwrap_or(d.batch),
                lr: lr.unwrap_or(d.lr),
                sc_depth: sc_depth.unwrap_or(d.sc_depth),
                sc_batch: sc_batch.unwrap_or(d.sc_batch),
                self_conditioning: !no_self_conditioning,
                checkpoint_every: checkpoint_every.unwrap_or(d.checkpoint_every),
                text_dir: text_dir.unwrap_or(d.text_dir.clone()),
                text_dropout: text_dropout.unwrap_or(d.text_dropout),
                guidance: guidance.unwrap_or(d.guidance),
                init_from,
                sc_start: sc_start.unwrap_or(d.sc_start),
                sc_full: sc_full.unwrap_or(d.sc_full),
                warmup: warmup.unwrap_or(d.warmup),
                text_pool: pooled_text,
                p_switch: p_switch.unwrap_or(d.p_switch),
                p_start: p_start.unwrap_or(d.p_start),
                pad_to: text_pad_to,
                val_items: val_items.unwrap_or(d.val_items),
                text_lr_mult: text_lr_mult.unwrap_or(d.text_lr_mult),
                p_foreign_history: p_foreign_history.unwrap_or(d.p_foreign_history),
                text_aux_weight: text_aux_weight.unwrap_or(d.text_aux_weight),
                extra_phrasings,
                more_phrasings,
                lexicon,
                token_dropout: token_dropout.unwrap_or(d.token_dropout),
                word_dropout: word_dropout.unwrap_or(d.word_dropout),
                text_noise: text_noise.unwrap_or(d.text_noise),
                text_noise_off_span,
                ..d
            };
            anyhow::ensure!(
                [cfg.p_switch, cfg.p_start, cfg.p_foreign_history]
                    .iter()
                    .all(|p| (0.0..=1.0).contains(p)),
                "--p-switch, --p-start and --p-foreign-history must be in [0, 1]"
            );
            anyhow::ensure!(
                (0.0..1.0).contains(&cfg.text_dropout),
                "--text-dropout must be in [0, 1), found {}",
                cfg.text_dropout
            );
            daji_flow::model::check_guidance(cfg.guidance, (cfg.text_dropout > 0.0).then_some(""))
                .map_err(|e| anyhow::anyhow!("--guidance: {e}"))?;
            anyhow::ensure!(
                (0.0..=1.0).contains(&cfg.sc_start)
                    && (0.0..=1.0).contains(&cfg.sc_full)
                    && cfg.sc_start <= cfg.sc_full,
                "--sc-start and --sc-full must satisfy 0 ≤ start ≤ full ≤ 1"
            );
            anyhow::ensure!(
                cfg.steps > 0 && cfg.batch > 0 && cfg.sc_batch > 0 && cfg.checkpoint_every > 0,
                "--steps, --batch, --sc-batch and --checkpoint-every must be > 0"
            );
            anyhow::ensure!(cfg.sc_depth >= 2, "--sc-depth must be ≥ 2");
            anyhow::ensure!(
                cfg.lr.is_finite() && cfg.lr > 0.0,
                "--lr must be > 0, found {}",
                cfg.lr
            );
            use daji_offline::train::flow::Start;
            let start = match (branch_from, resume) {
                (Some(snapshot), _) => Start::Branch {
                    snapshot,
                    self_conditioning: !no_self_conditioning,
                },
                (None, true) => Start::Resume { steps },
                (None, false) => Start::Fresh,
            };
            if let Some(file) = daji_offline::train::flow::train(cfg, &out, start, stop_after)? {
                println!("wrote {}", file.display());
            }
            Ok(())
        }
        TrainCmd::Probe {
            model,
            data,
            phrasings,
            chunks,
            guidance,
            seed,
            every_phrasing,
            sentence_only,
            json,
        } => crate::probe_cmd::probe(
            &model,
            &data,
            &phrasings,
            chunks,
            guidance,
            seed,
            (every_phrasing, sentence_only),
            json,
        ),
        TrainCmd::Behaviours => {
            for b in BEHAVIOURS {
                println!(
                    "{:<15} command vx {:+.2} vy {:+.2} yaw {:+.2}  gesture {}",
                    b.name,
                    b.command[0],
                    b.command[1],
                    b.command[2],
                    b.gesture.map_or("—".to_string(), |g| format!("{g:?}"))
                );
            }
            Ok(())
        }
        TrainCmd::Corpus { behaviour } => {
            if let Some(b) = &behaviour {
                anyhow::ensure!(
                    BEHAVIOURS.iter().any(|k| k.name == b),
                    "unknown behaviour {b:?}; `daji train behaviours` lists them"
                );
            }
            for b in BEHAVIOURS {
                if behaviour.as_deref().is_some_and(|x| x != b.name) {
                    continue;
                }
                for s in daji_offline::phrases::training_phrasings(
                    b.name,
                    daji_offline::phrases::PhraseSets::Lexicon,
                ) {
                    println!("{}\t{s}", b.name);
                }
            }
            Ok(())
        }
    }
}

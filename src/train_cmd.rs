//! `daji train …`: distillation of DAJI-Act, and the latent dataset for DAJI-Flow.

use std::path::PathBuf;

use clap::Subcommand;
use daji_nodes::teacher::BEHAVIOURS;
use daji_nodes::train::act::{train, ActTrainConfig};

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
    /// List the behaviours of the composite teacher.
    Behaviours,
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
                ..d
            };
            anyhow::ensure!(
                cfg.batch > 0 && cfg.iterations > 0,
                "--batch and --iterations must be > 0"
            );
            let changes = daji_nodes::train::act::ResumeChanges {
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
            let file = daji_nodes::train::extract::extract(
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
    }
}

//! `daji train flow`: DAJI-Flow by flow matching on text–intent pairs with scheduled
//! self-conditioning (paper Sec. 3.3; Appendix B "Scheduled Self-Conditioned Training").
//!
//! - Data: the latent trajectories `daji train extract` writes (E_ref means of every behaviour
//!   and of random switch sequences, with per-tick behaviour labels), paired with the training
//!   phrasings of [`crate::phrases`]. The frozen text encoder runs once per phrasing.
//! - Loss: X_s = (1 − s)ε + sX₀, target velocity X₀ − ε, s = 0.999·u, u ~ Beta(1.5, 1).
//! - Self-conditioning: with probability p_sc(step) (0 until `sc_start`, linear to 1 at
//!   `sc_full`) a step unrolls `sc_depth` consecutive chunks: chunk 1 from ground-truth history,
//!   every later chunk from a history that holds the chunks the network generated before it
//!   (4 Euler steps, detached). Loss L⁽¹⁾ + λ_sc·mean(L⁽²⁾…L⁽ᴷ⁾).
//! - The network is the deployment [`FlowNet`] through its batched, differentiable path.

mod batch;
mod checkpoint;
mod config;
mod data;
mod text_cache;
mod text_head;
mod trainer;

pub use checkpoint::{relative_path, Start, BEFORE_SC};
pub use config::FlowTrainConfig;
pub use data::LatentData;
pub use text_cache::{leave_one_word_out, TextCache};
pub use trainer::StepLog;

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};

use super::adam::Adam;
use super::{derive_seed, fmt_duration};
use crate::phrases::{PhraseSets, Split};
use batch::pooled_span_basis;
use checkpoint::clause;
use checkpoint::copy_checkpoint;
use checkpoint::init_weights_from;
use checkpoint::log_line;
use checkpoint::manifest;
use checkpoint::sc_first_step;
use checkpoint::LOG_HEADER;
use daji_flow::model::{seeded_weights, FlowModel};
use daji_flow::net::FlowNet;
use daji_flow::text::TextEncoder;
use text_head::TextHead;
use text_head::TEXT_HEAD;
use trainer::RunState;
use trainer::Trainer;

/// Runs (or resumes, or branches) a training run into `out`; returns the model's manifest.
///
/// `stop_after`: checkpoint and return after this step (the model is written only when the
/// run's last step is done); `--resume` goes on.
pub fn train(
    cfg: FlowTrainConfig,
    out: &Path,
    start: Start,
    stop_after: Option<u64>,
) -> anyhow::Result<Option<PathBuf>> {
    super::keep_freed_memory();
    let ckpt = out.join("checkpoint");
    let state_file = ckpt.join("state.json");
    if let Start::Branch { snapshot, .. } = &start {
        copy_checkpoint(snapshot, &ckpt)?;
        let s: RunState = serde_json::from_str(&std::fs::read_to_string(&state_file)?)?;
        let mut log = format!("{LOG_HEADER}\n");
        for e in &s.log {
            log += &log_line(e);
            log.push('\n');
        }
        std::fs::write(out.join("train_log.csv"), log)?;
    }
    let resume = !matches!(start, Start::Fresh);
    let mut state = if resume {
        let s: RunState = serde_json::from_str(
            &std::fs::read_to_string(&state_file)
                .map_err(|e| anyhow::anyhow!("{}: {e}", state_file.display()))?,
        )?;
        let mut c = s.config.clone();
        if let Start::Resume { steps: Some(n) } = start {
            c.steps = n.max(s.done);
        }
        if let Start::Branch {
            self_conditioning, ..
        } = start
        {
            // A branch keeps the schedule (so its steps and learning rates match the run it
            // left) and changes only whether self-conditioning happens.
            c.self_conditioning = self_conditioning;
        }
        RunState { config: c, ..s }
    } else {
        RunState {
            config: cfg,
            done: 0,
            log: Vec::new(),
        }
    };
    let cfg = state.config.clone();
    let arch = cfg
        .arch()
        .ok_or_else(|| anyhow::anyhow!("unknown preset {:?} (paper, small)", cfg.preset))?;
    let data = LatentData::load(&cfg.data)?;
    anyhow::ensure!(
        data.d_z == arch.d_z,
        "{}: latents are {}-d; the {} preset generates {}-d",
        cfg.data.display(),
        data.d_z,
        cfg.preset,
        arch.d_z
    );
    let min_rows = data.sequences.iter().map(|s| s.1.len()).min().unwrap_or(0);
    anyhow::ensure!(
        min_rows >= cfg.sc_depth.max(1) * arch.chunk_len,
        "{}: a sequence of {min_rows} frames is shorter than {} chunks",
        cfg.data.display(),
        cfg.sc_depth
    );
    let mut enc =
        daji_flow::text::MiniLm::load(&cfg.text_dir, cfg.max_tokens)?.padded_to(cfg.pad_to);
    anyhow::ensure!(
        enc.d_text() == arch.d_text,
        "the text encoder gives {}-d tokens; the {} preset needs {}",
        enc.d_text(),
        cfg.preset,
        arch.d_text
    );
    anyhow::ensure!(cfg.val_items > 0, "val_items must be at least 1");
    anyhow::ensure!(
        cfg.text_lr_mult > 0.0 && cfg.text_lr_mult.is_finite(),
        "text_lr_mult must be positive, found {}",
        cfg.text_lr_mult
    );
    anyhow::ensure!(
        cfg.text_lr_mult == 1.0 || cfg.text_pool,
        "a text learning-rate multiplier needs the pooled-text branch (--pooled-text)"
    );
    for (name, p) in [
        ("p_switch", cfg.p_switch),
        ("p_foreign_history", cfg.p_foreign_history),
    ] {
        anyhow::ensure!(
            (0.0..=1.0).contains(&p),
            "{name} must be in [0, 1], found {p}"
        );
    }
    anyhow::ensure!(
        cfg.text_aux_weight >= 0.0 && cfg.text_aux_weight.is_finite(),
        "text_aux_weight must be ≥ 0, found {}",
        cfg.text_aux_weight
    );
    anyhow::ensure!(
        cfg.text_aux_weight == 0.0 || cfg.text_pool,
        "an auxiliary text loss needs the pooled-text branch (--pooled-text)"
    );
    anyhow::ensure!(
        (0.0..1.0).contains(&cfg.text_dropout),
        "text dropout must be in [0, 1), found {}",
        cfg.text_dropout
    );
    anyhow::ensure!(
        (0.0..1.0).contains(&cfg.token_dropout),
        "token dropout must be in [0, 1), found {}",
        cfg.token_dropout
    );
    anyhow::ensure!(
        cfg.token_dropout == 0.0 || cfg.text_pool,
        "token dropout needs the pooled-text branch (--pooled-text): it alone then carries the phrasing"
    );
    anyhow::ensure!(
        cfg.text_noise >= 0.0 && cfg.text_noise.is_finite(),
        "text noise must be ≥ 0, found {}",
        cfg.text_noise
    );
    anyhow::ensure!(
        !cfg.text_noise_off_span || cfg.text_noise > 0.0,
        "--text-noise-off-span needs a text noise (--text-noise SIGMA)"
    );
    anyhow::ensure!(
        cfg.text_noise == 0.0 || cfg.text_pool,
        "text noise is on the pooled text feature: it needs the pooled-text branch (--pooled-text)"
    );
    let null_text = enc.encode(&cfg.null_text)?;
    anyhow::ensure!(
        (0.0..1.0).contains(&cfg.word_dropout),
        "word dropout must be in [0, 1), found {}",
        cfg.word_dropout
    );
    let mut train_text =
        TextCache::new(&mut enc, &data.behaviours, Split::Train, cfg.phrase_sets())?;
    if cfg.word_dropout > 0.0 {
        train_text =
            train_text.with_word_variants(&mut enc, &data.behaviours, cfg.phrase_sets())?;
    }
    let held_text = TextCache::new(
        &mut enc,
        &data.behaviours,
        Split::Development,
        PhraseSets::Base,
    )?;
    std::fs::create_dir_all(&ckpt)?;
    let weights_ckpt = ckpt.join("weights.safetensors");
    let init = ckpt.join("init.safetensors");
    if !resume {
        match &cfg.init_from {
            Some(from) => {
                // A second stage: another run's weights (f16 as shipped, or f32), as f32.
                let file = if from.is_dir() {
                    from.join("weights.safetensors")
                } else {
                    from.clone()
                };
                let ts = init_weights_from(&file, &arch, cfg.seed)
                    .map_err(|e| anyhow::anyhow!("--init-from {}: {e}", file.display()))?;
                candle_core::safetensors::save(&ts, &init)?;
            }
            // The paper's initialisation: Xavier uniform, zero final modulation and output.
            None => seeded_weights(&arch, cfg.seed, false).write(&init)?,
        }
    }
    let mut varmap = VarMap::new();
    let net = FlowNet::new(
        arch.clone(),
        VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu),
    )?;
    varmap.load(if resume { &weights_ckpt } else { &init })?;
    let mut vars: HashMap<String, Var> = varmap.data().lock().expect("varmap").clone();
    let text_head = if cfg.text_aux_weight > 0.0 {
        let h = TextHead::seeded(data.behaviours.len(), arch.width, cfg.seed)?;
        if resume {
            h.load(&ckpt.join(TEXT_HEAD))?;
        }
        vars.extend(h.vars());
        Some(h)
    } else {
        None
    };
    let mut adam = Adam::new(&vars)?;
    if cfg.text_lr_mult != 1.0 {
        let n = adam.scale_lr("dit.text_mlp.", cfg.text_lr_mult);
        anyhow::ensure!(n > 0, "the network has no pooled-text branch to speed up");
        // The read-out learns with the branch it reads.
        adam.scale_lr("text_head.", cfg.text_lr_mult);
    }
    if resume {
        adam.load(&ckpt.join("adam.safetensors"))?;
        println!(
            "resuming {} after step {} of {}",
            out.display(),
            state.done,
            cfg.steps
        );
    }
    // The span of every behaviour's mean training feature and the null text's.
    let noise_basis = if cfg.text_noise_off_span {
        let mut groups: Vec<Vec<&Tensor>> =
            train_text.h.iter().map(|p| p.iter().collect()).collect();
        groups.push(vec![&null_text]);
        Some(pooled_span_basis(&groups)?)
    } else {
        None
    };
    let mut tr = Trainer {
        cfg: &cfg,
        arch: arch.clone(),
        data: &data,
        train_text: &train_text,
        null_text,
        varmap,
        net,
        adam,
        switches: data
            .sequences
            .iter()
            .enumerate()
            .flat_map(|(q, (_, lab))| {
                (1..lab.len())
                    .filter(move |&k| lab[k] != lab[k - 1])
                    .map(move |k| (q, k))
            })
            .collect(),
        text_head,
        noise_basis,
    };
    let mut log_file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(out.join("train_log.csv"))?;
    if !resume {
        writeln!(log_file, "{LOG_HEADER}")?;
    }
    let frames: usize = data.sequences.iter().map(|s| s.1.len()).sum();
    println!(
        "daji train flow: {} preset, {} steps × batch {} (self-conditioning {}: {} chunks × {} sequences, p_sc 0 → 1 over steps {}–{}; text dropout {}; pooled text {}{}; switch samples {}; foreign histories {}; text read-out loss weight {}; token dropout {}; word dropout {}; text noise {}{}), {} sequences / {} frames, {} behaviours, {} training phrasings, seed {}{}",
        cfg.preset,
        cfg.steps,
        cfg.batch,
        if cfg.self_conditioning { "on" } else { "off" },
        cfg.sc_depth,
        cfg.sc_batch,
        (cfg.sc_start * cfg.steps as f64) as u64,
        (cfg.sc_full * cfg.steps as f64) as u64,
        cfg.text_dropout,
        if cfg.text_pool { "on" } else { "off" },
        if cfg.text_lr_mult != 1.0 {
            format!(" at {}× the learning rate", cfg.text_lr_mult)
        } else {
            String::new()
        },
        cfg.p_switch,
        cfg.p_foreign_history,
        cfg.text_aux_weight,
        cfg.token_dropout,
        cfg.word_dropout,
        cfg.text_noise,
        if cfg.text_noise_off_span { " off the text span" } else { "" },
        data.sequences.len(),
        frames,
        data.behaviours.len(),
        train_text.h.iter().map(Vec::len).sum::<usize>(),
        cfg.seed,
        cfg.init_from
            .as_ref()
            .map_or(String::new(), |p| format!(", from {}", p.display()))
    );
    let t_run = Instant::now();
    let elapsed0 = state.log.last().map_or(0.0, |l| l.elapsed_s);
    let first = state.done;
    let mut win = (0.0, 0usize, 0.0, 0usize, 0.0);
    // The read-out's cross-entropy over the window: (sum, steps).
    let mut win_ce = (0.0, 0usize);
    let end = stop_after.map_or(cfg.steps, |n| n.clamp(state.done, cfg.steps));
    for step in state.done..end {
        let mut rng = daji_msgs::Rng::new(derive_seed(cfg.seed, 21, step));
        let lr = cfg.lr_at(step);
        let p = cfg.p_sc(step);
        if p > 0.0 && rng.uniform() < p {
            let (loss, later, gn) = tr.step_sc(&mut rng, lr)?;
            win.0 += loss;
            win.2 += later;
            win.3 += 1;
            win.4 += gn;
        } else {
            let (loss, gn, ce) = tr.step_tf(&mut rng, lr)?;
            win.0 += loss;
            win.4 += gn;
            if let Some(ce) = ce {
                win_ce.0 += ce;
                win_ce.1 += 1;
            }
        }
        win.1 += 1;
        anyhow::ensure!(
            win.0.is_finite(),
            "the loss became non-finite at step {step}"
        );
        let done = step + 1;
        let snapshot = cfg.self_conditioning && done == sc_first_step(&cfg);
        if done % cfg.checkpoint_every == 0 || done == end || snapshot {
            let (val_loss, val_mse) = tr.validate(&held_text, cfg.seed)?;
            let n = win.1.max(1) as f64;
            let entry = StepLog {
                step: done,
                loss: win.0 / n,
                loss_sc: (win.3 > 0).then(|| win.2 / win.3 as f64),
                p_sc: p,
                lr,
                grad_norm: win.4 / n,
                val_loss,
                val_sample_mse: val_mse,
                elapsed_s: elapsed0 + t_run.elapsed().as_secs_f64(),
            };
            writeln!(log_file, "{}", log_line(&entry))?;
            let eta =
                t_run.elapsed().as_secs_f64() / (done - first) as f64 * (cfg.steps - done) as f64;
            println!(
                "step {:>6}/{}  loss {:.4}  later chunks {:.4}  p_sc {:.2}  lr {:.1e}  |g| {:.2}  held-out: loss {:.4} sampled-chunk mse {:.4}  ETA {}",
                done,
                cfg.steps,
                entry.loss,
                entry.loss_sc.unwrap_or(f64::NAN),
                p,
                lr,
                entry.grad_norm,
                val_loss,
                val_mse,
                fmt_duration(eta)
            );
            if let Some(h) = &tr.text_head {
                let net = tr.frozen()?;
                let (a, n) = h.hits(&net, &held_text)?;
                let (b, m) = h.hits(&net, &train_text)?;
                println!(
                    "             text read-out: cross-entropy {:.4}, right on {a}/{n} held-out and {b}/{m} training phrasings",
                    win_ce.0 / win_ce.1.max(1) as f64
                );
                h.save(&ckpt.join(TEXT_HEAD))?;
            }
            state.log.push(entry);
            state.done = done;
            win = (0.0, 0, 0.0, 0, 0.0);
            win_ce = (0.0, 0);
            tr.write_weights(&weights_ckpt, DType::F32)?;
            tr.adam.save(&ckpt.join("adam.safetensors"))?;
            std::fs::write(&state_file, serde_json::to_string_pretty(&state)?)?;
            if snapshot {
                copy_checkpoint(&ckpt, &ckpt.join(BEFORE_SC))?;
            }
        }
    }
    if state.done < cfg.steps {
        println!(
            "stopped after step {} of {}; --resume goes on",
            state.done, cfg.steps
        );
        return Ok(None);
    }
    let last = state.log.last();
    let provenance = format!(
        "trained by `daji train flow` ({}seed {}, {} steps of batch {}, lr {:.0e} cosine, scheduled self-conditioning {}{}{}{}{}{}{}{}{}{}{}) on {} ({} sequences, {} frames of E_ref latents of daji-act-g1) with {} training phrasings; held-out-phrasing flow loss {:.4}, sampled-chunk MSE {:.4}",
        cfg.init_from
            .as_ref()
            .map_or(String::new(), |p| format!("from the weights of {}, ", p.display())),
        cfg.seed,
        state.done,
        cfg.batch,
        cfg.lr,
        if cfg.self_conditioning {
            format!(
                "K_sc {} × {} sequences, λ {}, p_sc 0 → 1 over steps {}–{}",
                cfg.sc_depth,
                cfg.sc_batch,
                cfg.sc_lambda,
                (cfg.sc_start * cfg.steps as f64) as u64,
                (cfg.sc_full * cfg.steps as f64) as u64
            )
        } else {
            "off".to_string()
        },
        clause(cfg.text_dropout > 0.0, || format!(
            ", text dropout {} to {:?} for classifier-free guidance (w = {} by default)",
            cfg.text_dropout, cfg.null_text, cfg.guidance
        )),
        if cfg.text_pool {
            ", pooled text in the AdaLN conditioning"
        } else {
            ""
        },
        clause(cfg.text_lr_mult != 1.0, || format!(
            " (its branch at {}× the learning rate)",
            cfg.text_lr_mult
        )),
        clause(cfg.p_switch > 0.0, || format!(
            ", {} of the samples just after a behaviour switch",
            cfg.p_switch
        )),
        clause(cfg.p_foreign_history > 0.0, || format!(
            ", {} of the teacher-forced samples with the history of another behaviour",
            cfg.p_foreign_history
        )),
        clause(cfg.text_aux_weight > 0.0, || format!(
            ", plus {} × the cross-entropy of a linear behaviour read-out of the pooled-text embedding (teacher-forced steps; the read-out is not part of the model)",
            cfg.text_aux_weight
        )),
        clause(cfg.token_dropout > 0.0, || format!(
            ", {} of the phrased samples with the null text's tokens in the cross-attention and the phrasing in the pooled text",
            cfg.token_dropout
        )),
        clause(cfg.word_dropout > 0.0, || format!(
            ", {} of the samples with their phrasing missing one word",
            cfg.word_dropout
        )),
        clause(cfg.text_noise > 0.0, || format!(
            ", Gaussian noise of {} × its RMS on the pooled text feature{}",
            cfg.text_noise,
            if cfg.text_noise_off_span {
                " off the span of the behaviours' mean training features"
            } else {
                ""
            }
        )),
        cfg.pad_to.map_or(String::new(), |n| format!(
            ", text features padded to {n} [PAD] tokens"
        )),
        cfg.data.display(),
        data.sequences.len(),
        frames,
        train_text.h.iter().map(Vec::len).sum::<usize>(),
        last.map_or(f64::NAN, |l| l.val_loss),
        last.map_or(f64::NAN, |l| l.val_sample_mse),
    );
    let m = manifest(&cfg, out, true, provenance);
    std::fs::create_dir_all(out)?;
    tr.write_weights(&out.join("weights.safetensors"), DType::F16)?;
    let file = daji_control::model_file::write_manifest(out, &m)?;
    FlowModel::load(&file)?;
    Ok(Some(file))
}
#[cfg(test)]
mod tests {
    use super::batch::{batch_of, noisy_sums, Item, TextNoise};
    use super::*;
    use daji_flow::net::FlowArch;

    /// Two sequences: behaviour 0 for 200 frames then 1 for 100, and behaviour 2 for 50
    /// (shorter than a window, so never drawn).
    fn data() -> LatentData {
        let lab0: Vec<usize> = (0..300).map(|k| usize::from(k >= 200)).collect();
        LatentData {
            d_z: 1,
            behaviours: vec!["a".into(), "b".into(), "c".into()],
            sequences: vec![
                ((0..300).map(|k| k as f32).collect(), lab0),
                (vec![0.0; 50], vec![2; 50]),
            ],
        }
    }

    /// The noise lands on the mean, not the sum: 1 token or 4, the mean moves by about σ × its
    /// RMS per dimension, and the count is left alone.
    #[test]
    fn text_noise_is_sigma_times_the_mean_rms_per_dimension() {
        let d = 4000;
        let mut rng = daji_msgs::Rng::new(5);
        for tokens in [1.0f32, 4.0] {
            // Mean 0.5 in every dimension (RMS 0.5), summed over `tokens`.
            let sums = Tensor::from_vec(vec![0.5 * tokens; d], (1, d), &Device::Cpu).unwrap();
            let lens = Tensor::from_vec(vec![tokens], (1, 1), &Device::Cpu).unwrap();
            let noise = TextNoise {
                sigma: 0.2,
                basis: None,
                rng: &mut rng,
            };
            let noisy = noisy_sums(&sums, &lens, noise).unwrap();
            let dev: Vec<f32> = ((noisy - &sums).unwrap() / tokens as f64)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let rms = (dev.iter().map(|v| v * v).sum::<f32>() / d as f32).sqrt();
            assert!((rms - 0.1).abs() < 0.005, "{tokens} tokens: rms {rms}");
            let mean = dev.iter().sum::<f32>() / d as f32;
            assert!(mean.abs() < 0.01, "{tokens} tokens: mean {mean}");
        }
    }

    /// Off the span, the noise has no part along any group's mean feature, and the basis is
    /// orthonormal; a group in the span of the earlier ones adds no row.
    #[test]
    fn off_span_text_noise_leaves_the_behaviour_means_alone() {
        let d = 16;
        let dev = Device::Cpu;
        let t = |v: Vec<f32>, n: usize| Tensor::from_vec(v, (n, d), &dev).unwrap();
        let e = |i: usize| {
            (0..d)
                .map(|k| if k == i { 4.0 } else { 0.0 })
                .collect::<Vec<f32>>()
        };
        // Two "phrasings" of group a (tokens along e0 and e1), one of b along e2, and c = 2·b.
        let a = [t(e(0), 1), t([e(1), e(1)].concat(), 2)];
        let b = t(e(2), 1);
        let c = t(e(2).iter().map(|x| 2.0 * x).collect(), 1);
        let q = pooled_span_basis(&[vec![&a[0], &a[1]], vec![&b], vec![&c]]).unwrap();
        assert_eq!(q.dims2().unwrap(), (2, d));
        let gram: Vec<Vec<f32>> = q.matmul(&q.t().unwrap()).unwrap().to_vec2().unwrap();
        for (i, row) in gram.iter().enumerate() {
            for (j, g) in row.iter().enumerate() {
                assert!((g - f32::from(i == j)).abs() < 1e-5, "gram {gram:?}");
            }
        }
        let mut rng = daji_msgs::Rng::new(9);
        let sums = t(vec![1.0; d], 1);
        let lens = Tensor::from_vec(vec![1.0f32], (1, 1), &dev).unwrap();
        let noise = TextNoise {
            sigma: 1.0,
            basis: Some(&q),
            rng: &mut rng,
        };
        let dev_ = (noisy_sums(&sums, &lens, noise).unwrap() - &sums).unwrap();
        let along: Vec<f32> = dev_
            .matmul(&q.t().unwrap())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!(along.iter().all(|x| x.abs() < 1e-5), "{along:?}");
        let total: f32 = dev_.sqr().unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!(total > 1.0, "the noise is there off the span: {total}");
    }

    #[test]
    fn foreign_windows_end_in_another_behaviour_and_fit_their_sequence() {
        let d = data();
        let mut rng = daji_msgs::Rng::new(3);
        let (mut ends_in_a, mut ends_in_b, mut misses) = (0, 0, 0);
        for _ in 0..200 {
            for label in [0, 1] {
                // 16 draws may all miss (the caller then keeps the own history): rare.
                let Some((q, end)) = d.foreign_window(&mut rng, label, 120) else {
                    misses += 1;
                    continue;
                };
                assert_eq!(q, 0, "the 50-frame sequence cannot hold a 120-frame window");
                assert!((120..=300).contains(&end), "end {end}");
                let last = d.sequences[q].1[end - 1];
                assert_ne!(last, label);
                if last == 0 {
                    ends_in_a += 1;
                } else {
                    ends_in_b += 1;
                }
            }
        }
        // Both behaviours are drawn (each is the foreign one for the other).
        assert!(
            ends_in_a > 150 && ends_in_b > 150,
            "{ends_in_a} / {ends_in_b}"
        );
        assert!(misses < 20, "{misses} of 400 found no window");
    }

    #[test]
    fn no_foreign_window_where_every_window_shows_the_same_behaviour() {
        let d = LatentData {
            d_z: 1,
            behaviours: vec!["a".into()],
            sequences: vec![(vec![0.0; 300], vec![0; 300])],
        };
        assert_eq!(d.foreign_window(&mut daji_msgs::Rng::new(1), 0, 120), None);
    }

    /// Word dropout's variants: each word left out once, in order; short phrasings have none.
    #[test]
    fn leave_one_word_out_drops_each_word_once() {
        assert_eq!(
            leave_one_word_out("step to the right"),
            [
                "to the right",
                "step the right",
                "step to right",
                "step to the"
            ]
        );
        assert!(leave_one_word_out("turn left").is_empty());
        assert!(leave_one_word_out("  ").is_empty());
    }

    /// A token-dropped item: the cross-attention gets the null text's tokens (and masks the
    /// padding after them), the pooled text sums the phrasing's own tokens.
    #[test]
    fn a_token_dropped_item_pools_the_phrasing_and_attends_to_the_null_text() {
        let arch = FlowArch {
            d_z: 2,
            d_text: 3,
            max_obs: 4,
            ..FlowArch::small()
        };
        let t = |rows: &[[f32; 3]]| {
            Tensor::from_vec(rows.concat(), (rows.len(), 3), &Device::Cpu).unwrap()
        };
        let null = t(&[[1.0, 1.0, 1.0], [2.0, 2.0, 2.0]]);
        let phrasing = t(&[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 4.0]]);
        let item = |text: &Tensor, pooled: Option<&Tensor>| Item {
            text: text.clone(),
            pooled: pooled.cloned(),
            text_label: Some(0),
            hist: vec![0.0; 4],
            target: vec![0.0; 2 * arch.chunk_len],
            weight: 1.0,
        };
        let b = batch_of(
            &[item(&phrasing, None), item(&null, Some(&phrasing))],
            &arch,
        )
        .unwrap();
        assert_eq!(
            b.text_sum.to_vec2::<f32>().unwrap(),
            vec![vec![1.0, 1.0, 4.0]; 2]
        );
        assert_eq!(b.text_len.to_vec2::<f32>().unwrap(), vec![vec![3.0]; 2]);
        let mask = b.mask.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Text positions 0–2 of each row (3 tokens + 4 history slots, 2 of them real).
        assert_eq!(&mask[0..3], &[0.0, 0.0, 0.0]);
        assert_eq!(&mask[7..10], &[0.0, 0.0, -1e9]);
        let text = b.text.get(1).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(text[..2], null.to_vec2::<f32>().unwrap()[..]);
    }
}

//! What a run writes and resumes from: manifests, initial weights, checkpoints, the step log.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use super::config::FlowTrainConfig;
use super::text_head::TEXT_HEAD;
use super::trainer::StepLog;
use daji_flow::model::{seeded_weights, FlowManifest, TextSpec, MANIFEST_FORMAT};
use daji_flow::net::{FlowArch, FlowNet};

/// `target` relative to folder `base` (both made absolute), for manifests that point into
/// the checkout (the text encoder set-up fetched).
pub fn relative_path(base: &Path, target: &Path) -> PathBuf {
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let (b, t) = (abs(base), abs(target));
    let bc: Vec<_> = b.components().collect();
    let tc: Vec<_> = t.components().collect();
    let common = bc.iter().zip(&tc).take_while(|(x, y)| x == y).count();
    if common == 0 {
        return t;
    }
    let mut r = PathBuf::new();
    for _ in common..bc.len() {
        r.push("..");
    }
    for c in &tc[common..] {
        r.push(c);
    }
    r
}

pub(super) fn manifest(
    cfg: &FlowTrainConfig,
    out: &Path,
    trained: bool,
    provenance: String,
) -> FlowManifest {
    let arch = cfg.arch().unwrap_or_else(FlowArch::small);
    FlowManifest {
        format: MANIFEST_FORMAT.into(),
        // Named by the folder it is written to: a model is known by where it ships.
        name: out.file_name().map_or_else(
            || format!("daji-flow-g1-{}-seed{}", cfg.preset, cfg.seed),
            |n| n.to_string_lossy().into_owned(),
        ),
        trained,
        weights: "weights.safetensors".into(),
        provenance,
        arch,
        text: TextSpec::Minilm {
            pad_to: cfg.pad_to,
            dir: relative_path(out, &cfg.text_dir),
            max_tokens: cfg.max_tokens,
        },
        guidance: if cfg.text_dropout > 0.0 {
            cfg.guidance
        } else {
            1.0
        },
        null_text: (cfg.text_dropout > 0.0).then(|| cfg.null_text.clone()),
    }
}

/// `text()` where `on`, else nothing: an optional clause of the provenance.
pub(super) fn clause(on: bool, text: impl FnOnce() -> String) -> String {
    if on {
        text()
    } else {
        String::new()
    }
}

/// Another run's weights (f16 as shipped, or f32) as f32 for `arch`. A model trained without
/// the pooled text gains the pooled-text branch with its output layer at zero, so the run
/// starts from exactly the old model's function and learns the branch from there.
pub(super) fn init_weights_from(
    file: &Path,
    arch: &FlowArch,
    seed: u64,
) -> anyhow::Result<HashMap<String, Tensor>> {
    let plain = FlowArch {
        text_pool: false,
        ..arch.clone()
    };
    let add_pool = match daji_control::nn::check_shapes(file, &FlowNet::tensor_shapes(arch)) {
        Ok(()) => false,
        Err(_)
            if arch.text_pool
                && daji_control::nn::check_shapes(file, &FlowNet::tensor_shapes(&plain))
                    .is_ok() =>
        {
            true
        }
        Err(e) => anyhow::bail!("{}", e.message),
    };
    let mut ts: HashMap<String, Tensor> = candle_core::safetensors::load(file, &Device::Cpu)?
        .into_iter()
        .map(|(k, v)| Ok((k, v.to_dtype(DType::F32)?)))
        .collect::<candle_core::Result<_>>()?;
    if add_pool {
        let fresh = seeded_weights(arch, seed, false);
        for (name, shape, v) in fresh.tensors_f32() {
            if name.starts_with("dit.text_mlp.") {
                let t = Tensor::from_vec(v, shape, &Device::Cpu)?;
                let t = if name.starts_with("dit.text_mlp.2.") {
                    t.zeros_like()?
                } else {
                    t
                };
                ts.insert(name.to_string(), t);
            }
        }
    }
    Ok(ts)
}

/// How a run starts: fresh, resumed from its own checkpoint, or branched from a snapshot of
/// another run (the no-self-conditioning ablation branches from the main run where
/// self-conditioning would start, so both share everything before it).
#[derive(Debug, Clone)]
pub enum Start {
    Fresh,
    /// Go on from the run's checkpoint; `steps` lengthens (or shortens) the run, else the
    /// run's own length holds.
    Resume {
        steps: Option<u64>,
    },
    Branch {
        snapshot: PathBuf,
        self_conditioning: bool,
    },
}

/// The snapshot a self-conditioned run keeps of its checkpoint when self-conditioning starts.
pub const BEFORE_SC: &str = "before-self-conditioning";

pub(super) fn sc_first_step(cfg: &FlowTrainConfig) -> u64 {
    (cfg.sc_start * cfg.steps as f64).round() as u64
}

pub(super) fn copy_checkpoint(from: &Path, to: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(to)?;
    for f in ["weights.safetensors", "adam.safetensors", "state.json"] {
        std::fs::copy(from.join(f), to.join(f))
            .map_err(|e| anyhow::anyhow!("{}: {e}", from.join(f).display()))?;
    }
    // Only runs with the auxiliary text loss have it.
    if from.join(TEXT_HEAD).exists() {
        std::fs::copy(from.join(TEXT_HEAD), to.join(TEXT_HEAD))?;
    }
    Ok(())
}

pub(super) fn log_line(e: &StepLog) -> String {
    format!(
        "{},{:.6},{:.6},{:.3},{:.3e},{:.4},{:.6},{:.6},{:.1}",
        e.step,
        e.loss,
        e.loss_sc.unwrap_or(f64::NAN),
        e.p_sc,
        e.lr,
        e.grad_norm,
        e.val_loss,
        e.val_sample_mse,
        e.elapsed_s
    )
}

pub(super) const LOG_HEADER: &str =
    "step,loss,loss_sc,p_sc,lr,grad_norm,val_loss,val_sample_mse,elapsed_s";

//! What a run writes: the model's manifest and weights, and the run state `--resume` reads.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::config::arch;
use super::config::obs_scales;
use super::config::robot_spec;
use super::config::ActTrainConfig;
use super::learner::Learner;
use crate::teacher::CompositeTeacher;
use daji_control::act::manifest::{ActManifest, MANIFEST_FORMAT};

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
pub(super) struct RunState {
    pub(super) config: ActTrainConfig,
    /// Iterations done.
    pub(super) done: u64,
    pub(super) log: Vec<IterLog>,
    pub(super) obs_mean: Vec<f32>,
    pub(super) obs_std: Vec<f32>,
    /// The provenance of the `init_from` model, carried into this one's.
    #[serde(default)]
    pub(super) init_provenance: Option<String>,
}

pub(super) fn manifest(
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

pub(super) fn write_model(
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

//! `daji train extract`: the latent dataset of DAJI-Flow (paper Sec. 3.2, last paragraph):
//! E_ref's mean over the reference of every behaviour, per control tick, saved with the
//! behaviour label of every tick.
//!
//! Output folder: `latents.safetensors` (`latents` [rows, d_z] f32, `labels` [rows] f32 holding
//! the behaviour index) and `index.json` (behaviour names, and per sequence its segments and
//! row range). Sequences: one constant sequence per behaviour, and random switch sequences
//! (the behaviour changes every 3–8 s) for streaming training.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use daji_msgs::LATENT_DIM;
use serde::Serialize;

use crate::teacher::{CompositeTeacher, Script, BEHAVIOURS, REF_DIM};
use daji_control::act::ActModel;

#[derive(Debug, Clone, Serialize)]
pub struct SequenceIndex {
    /// (start s, behaviour name).
    pub segments: Vec<(f64, String)>,
    pub first_row: usize,
    pub rows: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct LatentIndex {
    pub format: &'static str,
    pub model: String,
    pub control_hz: f64,
    pub d_z: usize,
    pub behaviours: Vec<String>,
    pub sequences: Vec<SequenceIndex>,
}

/// Encodes `seconds` of every behaviour and `switch_sequences` random switch sequences.
pub fn extract(
    model: &Path,
    walker: &Path,
    sim: &daji_sim::SimConfig,
    out: &Path,
    seconds: f64,
    switch_sequences: usize,
    seed: u64,
) -> anyhow::Result<PathBuf> {
    let mut m = ActModel::load(model)?;
    anyhow::ensure!(
        m.manifest.arch.d_ref == REF_DIM,
        "{}: arch.d_ref is {}; the composite teacher's o_ref has {REF_DIM}",
        m.file.display(),
        m.manifest.arch.d_ref
    );
    let probe = daji_sim::G1Sim::new(sim, Path::new("."))?;
    let teacher = CompositeTeacher::load(walker, &probe)?;
    let dt = 1.0 / teacher.walker.spec.control_hz;
    let ticks = (seconds / dt).round() as usize;
    let d_z = m.manifest.arch.d_z;
    let mut scripts: Vec<Script> = BEHAVIOURS.iter().map(Script::constant).collect();
    let mut rng = daji_msgs::Rng::new(super::derive_seed(seed, 11, 0));
    for _ in 0..switch_sequences {
        scripts.push(Script::random(&mut rng, seconds));
    }
    let (mut latents, mut labels) = (Vec::new(), Vec::new());
    let mut sequences = Vec::new();
    let (mut o_ref, mut mu, mut logvar) = (vec![0.0; REF_DIM], vec![0.0; d_z], vec![0.0; d_z]);
    for script in scripts {
        let r = Arc::new(teacher.reference(script, ticks));
        let first_row = labels.len();
        for k in 0..ticks {
            r.o_ref(k, &mut o_ref);
            m.net.e_ref(&o_ref, &mut mu, &mut logvar);
            let mut z = [0.0f32; LATENT_DIM];
            z[..d_z].copy_from_slice(&mu);
            latents.extend_from_slice(&z[..d_z]);
            let b = r.script.behaviour_at(k as f64 * dt);
            labels.push(
                BEHAVIOURS
                    .iter()
                    .position(|x| x.name == b.name)
                    .unwrap_or(0) as f32,
            );
        }
        sequences.push(SequenceIndex {
            segments: r
                .script
                .segments
                .iter()
                .map(|(t, b)| (*t, b.name.to_string()))
                .collect(),
            first_row,
            rows: ticks,
        });
    }
    std::fs::create_dir_all(out)?;
    let rows = labels.len();
    let mut w = daji_control::nn::TensorWriter::default();
    w.add("latents", &[rows, d_z], &latents);
    w.add("labels", &[rows], &labels);
    w.write(&out.join("latents.safetensors"))?;
    let index = LatentIndex {
        format: "daji-latents/1",
        model: m.file.display().to_string(),
        control_hz: teacher.walker.spec.control_hz,
        d_z,
        behaviours: BEHAVIOURS.iter().map(|b| b.name.to_string()).collect(),
        sequences,
    };
    let file = out.join("index.json");
    std::fs::write(&file, serde_json::to_string_pretty(&index)?)?;
    Ok(file)
}

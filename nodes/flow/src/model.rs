//! DAJI-Flow model files: `manifest.toml` (format, provenance, architecture, text encoder) and
//! `weights.safetensors`. Every tensor's shape is checked against the architecture before the
//! network is built; a tensor too many or too few is an error naming it.

use std::path::{Path, PathBuf};

use candle_core::Device;
use serde::{Deserialize, Serialize};

use super::net::{FlowArch, FlowNet};
use daji_control::model_file;
use daji_control::nn::TensorWriter;

pub const MANIFEST_FORMAT: &str = "daji-flow/1";

/// Which text encoder produces H_text (its token width must equal `arch.d_text`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum TextSpec {
    /// all-MiniLM-L6-v2 (BERT, 384-d tokens): `dir` holds model.safetensors, config.json
    /// and tokenizer.json (relative to the manifest).
    Minilm {
        dir: PathBuf,
        max_tokens: usize,
        /// Pad every input with [PAD] tokens to this length before the cut to `max_tokens`,
        /// as daji did before it switched off tokenizer.json's own padding (to 128): models
        /// trained on such features keep seeing them. New models leave it out.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        pad_to: Option<usize>,
    },
    /// Deterministic features from hashed words, for timing presets whose real encoder is not
    /// installed (the paper's 2560-d Qwen3-VL tower). Carries no meaning.
    HashedWords { d_text: usize },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowManifest {
    pub format: String,
    pub name: String,
    pub trained: bool,
    pub weights: String,
    #[serde(default)]
    pub provenance: String,
    pub arch: FlowArch,
    pub text: TextSpec,
    /// Classifier-free guidance weight w: v = v(∅) + w·(v(text) − v(∅)). 1 is plain
    /// conditional sampling (the paper's); w > 1 needs a model trained with text dropout.
    #[serde(default = "unit_guidance")]
    pub guidance: f64,
    /// The instruction whose encoding stands for ∅ ("no instruction"), as in training's text
    /// dropout; absent for models trained without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub null_text: Option<String>,
}

fn unit_guidance() -> f64 {
    1.0
}

/// A guidance weight a model can use: finite, ≥ 0, and other than 1 only with a null text.
pub fn check_guidance(w: f64, null_text: Option<&str>) -> Result<(), String> {
    if !(w.is_finite() && w >= 0.0) {
        return Err(format!("guidance must be a finite number ≥ 0, found {w}"));
    }
    if w != 1.0 && null_text.is_none() {
        return Err(format!(
            "guidance {w} needs a model trained with text dropout (its manifest names a null_text); this one was not: use 1"
        ));
    }
    Ok(())
}

/// Sentence-only sampling needs the pooled-text branch (the instruction's only way in) and a
/// null text (what the cross-attention sees instead).
pub fn check_sentence_only(m: &FlowManifest) -> Result<(), String> {
    let missing: Vec<&str> = [
        (!m.arch.text_pool).then_some("the pooled-text branch (text_pool)"),
        m.null_text
            .is_none()
            .then_some("a null text (trained with text dropout)"),
    ]
    .into_iter()
    .flatten()
    .collect();
    if missing.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "sentence-only sampling needs a model with the pooled-text branch and a null text; this one lacks {}",
            missing.join(" and ")
        ))
    }
}

pub use daji_control::model_file::ModelError;

pub struct FlowModel {
    pub file: PathBuf,
    pub manifest: FlowManifest,
    pub net: FlowNet,
}

impl FlowModel {
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let (file, manifest): (PathBuf, FlowManifest) =
            model_file::read_manifest(path, "DAJI-Flow")?;
        let err = |m: String| ModelError::new(&file, m);
        if manifest.format != MANIFEST_FORMAT {
            return Err(err(format!(
                "format is {:?}; this build reads {MANIFEST_FORMAT:?}",
                manifest.format
            )));
        }
        manifest.arch.check().map_err(&err)?;
        if manifest.arch.d_z != daji_msgs::LATENT_DIM
            || manifest.arch.chunk_len != daji_msgs::CHUNK_LEN
        {
            return Err(err(format!(
                "arch has chunks of {}×{}; intent chunks are {}×{}",
                manifest.arch.chunk_len,
                manifest.arch.d_z,
                daji_msgs::CHUNK_LEN,
                daji_msgs::LATENT_DIM
            )));
        }
        if let TextSpec::HashedWords { d_text } = manifest.text {
            if d_text != manifest.arch.d_text {
                return Err(err(format!(
                    "text.d_text {d_text} differs from arch.d_text {}",
                    manifest.arch.d_text
                )));
            }
        }
        check_guidance(manifest.guidance, manifest.null_text.as_deref()).map_err(&err)?;
        let weights = model_file::weights_path(&file, &manifest.weights);
        // Shapes first, from the header: one clear error per wrong or missing tensor.
        daji_control::nn::check_shapes(&weights, &FlowNet::tensor_shapes(&manifest.arch))
            .map_err(|e| ModelError::new(&weights, e.message))?;
        let net = FlowNet::load(manifest.arch.clone(), &weights, &Device::Cpu)
            .map_err(|e| ModelError::new(&weights, e.to_string()))?;
        Ok(Self {
            file,
            manifest,
            net,
        })
    }

    /// "trained" or "UNTRAINED, seeded weights", for every log line about the model.
    pub fn describe(&self) -> String {
        model_file::describe(&self.manifest.name, self.manifest.trained, &self.file)
    }
}

/// Seeded weights for `arch`: Xavier-uniform matrices, zero biases, N(0, 0.02²) embeddings,
/// unit LayerNorm. `random_output` also randomises biases, LayerNorm and the final layers
/// (the paper-style init zeroes the final modulation and output projection, so an untrained
/// model outputs zero velocity): golden-vector tests use it to exercise every weight.
pub fn seeded_weights(arch: &FlowArch, seed: u64, random_output: bool) -> TensorWriter {
    let mut rng = daji_msgs::Rng::new(seed);
    let mut w = TensorWriter::default();
    let last_out = format!("dit.out.{}", arch.out_hidden.len());
    for (name, shape) in FlowNet::tensor_shapes(arch) {
        let n: usize = shape.iter().product();
        let zero_final = !random_output
            && (name.starts_with("dit.final_mod.") || name.starts_with(&format!("{last_out}.")));
        let data: Vec<f32> = if zero_final {
            vec![0.0; n]
        } else if name.ends_with(".weight") && shape.len() == 2 {
            let bound = (6.0 / (shape[0] + shape[1]) as f64).sqrt();
            (0..n).map(|_| (rng.symmetric() * bound) as f32).collect()
        } else if name == "e_obs.ln.weight" {
            (0..n)
                .map(|_| {
                    1.0 + if random_output {
                        0.1 * rng.symmetric() as f32
                    } else {
                        0.0
                    }
                })
                .collect()
        } else if name.ends_with(".bias") {
            (0..n)
                .map(|_| {
                    if random_output {
                        0.05 * rng.symmetric() as f32
                    } else {
                        0.0
                    }
                })
                .collect()
        } else {
            (0..n).map(|_| (0.02 * rng.gaussian()) as f32).collect()
        };
        w.add(&name, &shape, &data);
    }
    w
}

/// Writes `dir/manifest.toml` and `dir/weights.safetensors`.
pub fn save(
    manifest: &FlowManifest,
    weights: &TensorWriter,
    dir: &Path,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let mut m = manifest.clone();
    m.weights = "weights.safetensors".into();
    weights.write(&dir.join(&m.weights))?;
    model_file::write_manifest(dir, &m)
}

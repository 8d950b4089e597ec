//! DAJI-Flow's understanding check: how close an instruction is to what the model was trained
//! on. The score is the cosine similarity of the instruction's pooled text feature (mean of its
//! token features) to the nearest training phrasing's; the behaviour of that phrasing is what it
//! is understood as. Below the model's threshold (chosen on the validation phrasings and an
//! out-of-scope validation set by `daji flow scope`) an instruction is not executed.
//!
//! Files beside the model: `scope.toml` (threshold, encoder, each row's behaviour and
//! phrasing) and `scope.safetensors` (`known`: [rows, d_text], unit vectors).

use std::path::{Path, PathBuf};

use candle_core::Tensor;
use daji_control::nn::{TensorWriter, Tensors};
use serde::{Deserialize, Serialize};

pub const SCOPE_FILE: &str = "scope.toml";
/// The behaviour a refused text is still executed as when it is the nearest one: stopping.
pub const STAND: &str = "stand";
const FORMAT: &str = "daji-flow-scope/1";

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScopeManifest {
    pub format: String,
    /// The text encoder the features come from (`TextEncoder::name`).
    pub encoder: String,
    pub threshold: f32,
    pub embeddings: String,
    /// How the threshold was chosen, and what it gave.
    pub provenance: String,
    /// Each row's behaviour and phrasing.
    pub behaviours: Vec<String>,
    pub phrasings: Vec<String>,
}

/// What the check made of one instruction.
#[derive(Debug, Clone, PartialEq)]
pub struct Judgement {
    pub score: f32,
    pub threshold: f32,
    /// The nearest known phrasing's behaviour, and that phrasing.
    pub behaviour: String,
    pub nearest: String,
}

impl Judgement {
    pub fn understood(&self) -> bool {
        self.score >= self.threshold
    }
}

/// The known phrasings' features and the threshold.
#[derive(Debug, Clone)]
pub struct Scope {
    pub manifest: ScopeManifest,
    known: Vec<Vec<f32>>,
}

/// The unit-length mean of token features [L, d]: the sentence feature.
pub fn pooled(tokens: &Tensor) -> anyhow::Result<Vec<f32>> {
    let v = tokens.mean(0)?.to_vec1::<f32>()?;
    Ok(unit(v))
}

fn unit(mut v: Vec<f32>) -> Vec<f32> {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter_mut().for_each(|x| *x /= n);
    v
}

impl Scope {
    /// `dir/scope.toml` and its embeddings; `None` when the model has none.
    pub fn load(dir: &Path, encoder: &str, d_text: usize) -> anyhow::Result<Option<Self>> {
        let file = dir.join(SCOPE_FILE);
        if !file.is_file() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&file)?;
        let m: ScopeManifest =
            toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
        anyhow::ensure!(
            m.format == FORMAT,
            "{}: format {:?}, expected {FORMAT:?}",
            file.display(),
            m.format
        );
        anyhow::ensure!(
            m.encoder == encoder,
            "{}: made with text encoder {}, the model uses {encoder}",
            file.display(),
            m.encoder
        );
        anyhow::ensure!(
            m.threshold.is_finite() && m.behaviours.len() == m.phrasings.len(),
            "{}: a finite threshold and one behaviour per phrasing",
            file.display()
        );
        let rows = m.behaviours.len();
        let mut t = Tensors::load(&dir.join(&m.embeddings))?;
        let flat = t.take("known", &[rows, d_text])?;
        let known = flat.chunks(d_text).map(|r| unit(r.to_vec())).collect();
        Ok(Some(Self { manifest: m, known }))
    }

    /// A scope from known phrasings' features (calibration; `threshold` set later).
    pub fn from_known(
        encoder: &str,
        rows: Vec<(String, String, Vec<f32>)>,
        threshold: f32,
        provenance: String,
    ) -> Self {
        let (mut behaviours, mut phrasings, mut known) = (Vec::new(), Vec::new(), Vec::new());
        for (b, p, f) in rows {
            behaviours.push(b);
            phrasings.push(p);
            known.push(unit(f));
        }
        Self {
            manifest: ScopeManifest {
                format: FORMAT.into(),
                encoder: encoder.into(),
                threshold,
                embeddings: "scope.safetensors".into(),
                provenance,
                behaviours,
                phrasings,
            },
            known,
        }
    }

    /// Judges a pooled feature ([`pooled`]); `skip` leaves one known row out (a training
    /// phrasing judged against the others).
    pub fn judge_except(&self, feature: &[f32], skip: Option<usize>) -> Judgement {
        let mut best = (f32::NEG_INFINITY, 0);
        for (i, k) in self.known.iter().enumerate() {
            if Some(i) == skip {
                continue;
            }
            let s: f32 = k.iter().zip(feature).map(|(a, b)| a * b).sum();
            if s > best.0 {
                best = (s, i);
            }
        }
        Judgement {
            score: best.0,
            threshold: self.manifest.threshold,
            behaviour: self.manifest.behaviours[best.1].clone(),
            nearest: self.manifest.phrasings[best.1].clone(),
        }
    }

    pub fn judge(&self, feature: &[f32]) -> Judgement {
        self.judge_except(feature, None)
    }

    /// Writes `dir/scope.toml` and `dir/scope.safetensors`.
    pub fn save(&self, dir: &Path) -> anyhow::Result<PathBuf> {
        let d = self.known.first().map_or(0, Vec::len);
        let mut w = TensorWriter::default();
        let flat: Vec<f32> = self.known.iter().flatten().copied().collect();
        w.add("known", &[self.known.len(), d], &flat);
        w.write(&dir.join(&self.manifest.embeddings))?;
        let file = dir.join(SCOPE_FILE);
        std::fs::write(&file, toml::to_string(&self.manifest)?)?;
        Ok(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_phrasing_decides_and_round_trips() {
        let rows = vec![
            (
                "walk_forward".into(),
                "walk forward".into(),
                vec![1.0, 0.0, 0.0],
            ),
            ("turn_left".into(), "turn left".into(), vec![0.0, 1.0, 0.0]),
        ];
        let s = Scope::from_known("enc", rows, 0.5, "test".into());
        let j = s.judge(&unit(vec![0.9, 0.2, 0.1]));
        assert_eq!(j.behaviour, "walk_forward");
        assert!(j.understood());
        assert!(!s.judge(&unit(vec![0.1, 0.1, 1.0])).understood());
        assert_eq!(
            s.judge_except(&unit(vec![1.0, 0.0, 0.0]), Some(0))
                .behaviour,
            "turn_left"
        );
        let dir = std::env::temp_dir().join(format!("daji-scope-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        s.save(&dir).unwrap();
        let back = Scope::load(&dir, "enc", 3).unwrap().unwrap();
        assert_eq!(
            back.judge(&unit(vec![0.0, 1.0, 0.0])).behaviour,
            "turn_left"
        );
        assert!(Scope::load(&dir, "other", 3)
            .unwrap_err()
            .to_string()
            .contains("other"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! The latent dataset `daji train extract` writes: sequences of E_ref latents with per-tick
//! behaviour labels, and the windows training draws from them.

use std::path::Path;

use candle_core::Device;

/// The latent dataset: every sequence's latents and per-frame behaviour labels.
pub struct LatentData {
    pub d_z: usize,
    pub behaviours: Vec<String>,
    /// (latents [rows·d_z], labels [rows]) per sequence.
    pub sequences: Vec<(Vec<f32>, Vec<usize>)>,
}

impl LatentData {
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let idx_file = dir.join("index.json");
        let idx: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&idx_file)
                .map_err(|e| anyhow::anyhow!("{}: {e}", idx_file.display()))?,
        )
        .map_err(|e| anyhow::anyhow!("{}: {e}", idx_file.display()))?;
        anyhow::ensure!(
            idx["format"] == "daji-latents/1",
            "{}: format is {}; expected \"daji-latents/1\" (written by `daji train extract`)",
            idx_file.display(),
            idx["format"]
        );
        let d_z = idx["d_z"].as_u64().unwrap_or(0) as usize;
        let behaviours: Vec<String> = idx["behaviours"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default();
        let st_file = dir.join("latents.safetensors");
        let st = candle_core::safetensors::load(&st_file, &Device::Cpu)
            .map_err(|e| anyhow::anyhow!("{}: {e}", st_file.display()))?;
        let get = |k: &str| {
            st.get(k)
                .ok_or_else(|| anyhow::anyhow!("{}: no tensor {k}", st_file.display()))
        };
        let z: Vec<f32> = get("latents")?.flatten_all()?.to_vec1()?;
        let labels: Vec<f32> = get("labels")?.to_vec1()?;
        anyhow::ensure!(
            d_z > 0 && z.len() == labels.len() * d_z,
            "{}: latents and labels disagree with d_z {d_z}",
            st_file.display()
        );
        let mut sequences = Vec::new();
        for s in idx["sequences"].as_array().into_iter().flatten() {
            let (a, n) = (
                s["first_row"].as_u64().unwrap_or(0) as usize,
                s["rows"].as_u64().unwrap_or(0) as usize,
            );
            anyhow::ensure!(
                a + n <= labels.len(),
                "{}: a sequence runs past the data",
                idx_file.display()
            );
            let lab: Vec<usize> = labels[a..a + n].iter().map(|&v| v as usize).collect();
            anyhow::ensure!(
                lab.iter().all(|&l| l < behaviours.len()),
                "{}: a label names no behaviour",
                idx_file.display()
            );
            sequences.push((z[a * d_z..(a + n) * d_z].to_vec(), lab));
        }
        anyhow::ensure!(
            !sequences.is_empty(),
            "{}: no sequences",
            idx_file.display()
        );
        Ok(Self {
            d_z,
            behaviours,
            sequences,
        })
    }
}

impl LatentData {
    /// A window of `len` frames, anywhere in the data, whose last frame is not behaviour
    /// `label`: (sequence, end frame). None after 16 draws that all missed (a dataset with
    /// one behaviour, or sequences shorter than `len`).
    pub fn foreign_window(
        &self,
        rng: &mut daji_msgs::Rng,
        label: usize,
        len: usize,
    ) -> Option<(usize, usize)> {
        let n = self.sequences.len();
        for _ in 0..16 {
            let q = ((rng.uniform() * n as f64) as usize).min(n - 1);
            let lab = &self.sequences[q].1;
            if lab.len() < len {
                continue;
            }
            let end = len
                + ((rng.uniform() * (lab.len() - len + 1) as f64) as usize).min(lab.len() - len);
            if lab[end - 1] != label {
                return Some((q, end));
            }
        }
        None
    }
}

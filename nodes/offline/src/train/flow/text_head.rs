//! The auxiliary text read-out head: a classifier on the pooled text that keeps behaviours
//! apart in the text features while the generator trains.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};

use super::batch::noisy_sums;
use super::batch::pooled_sums;
use super::batch::Item;
use super::batch::TextNoise;
use super::text_cache::TextCache;
use crate::train::derive_seed;
use daji_flow::net::FlowNet;

/// The linear behaviour read-out of the pooled-text embedding (`text_aux_weight`): logits
/// = g·Wᵀ + b. It exists only to shape g during training; the model does not contain it.
/// Saved in the checkpoint so that a resumed run goes on bit for bit.
pub(super) struct TextHead {
    pub(super) w: Var,
    pub(super) b: Var,
}

/// Checkpoint file of [`TextHead`].
pub(super) const TEXT_HEAD: &str = "text_head.safetensors";

impl TextHead {
    /// Xavier-uniform weights from `seed`, zero bias.
    pub(super) fn seeded(classes: usize, width: usize, seed: u64) -> candle_core::Result<Self> {
        let mut rng = daji_msgs::Rng::new(derive_seed(seed, 41, 0));
        let a = (6.0 / (classes + width) as f64).sqrt();
        let w: Vec<f32> = (0..classes * width)
            .map(|_| (a * (2.0 * rng.uniform() - 1.0)) as f32)
            .collect();
        Ok(Self {
            w: Var::from_tensor(&Tensor::from_vec(w, (classes, width), &Device::Cpu)?)?,
            b: Var::zeros(classes, DType::F32, &Device::Cpu)?,
        })
    }

    pub(super) fn vars(&self) -> [(String, Var); 2] {
        [
            ("text_head.weight".into(), self.w.clone()),
            ("text_head.bias".into(), self.b.clone()),
        ]
    }

    pub(super) fn save(&self, path: &Path) -> candle_core::Result<()> {
        let map: HashMap<String, Tensor> = self
            .vars()
            .into_iter()
            .map(|(k, v)| (k, v.as_tensor().clone()))
            .collect();
        candle_core::safetensors::save(&map, path)
    }

    pub(super) fn load(&self, path: &Path) -> anyhow::Result<()> {
        let map = candle_core::safetensors::load(path, &Device::Cpu)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        for (k, v) in self.vars() {
            let t = map
                .get(&k)
                .ok_or_else(|| anyhow::anyhow!("{}: no tensor {k}", path.display()))?;
            v.set(t)?;
        }
        Ok(())
    }

    /// Logits [N, classes] of `texts` (H_text each) through `net`'s pooled-text branch, with
    /// the text noise of training.
    pub(super) fn logits(
        &self,
        net: &FlowNet,
        texts: &[&Tensor],
        noise: Option<TextNoise>,
    ) -> candle_core::Result<Tensor> {
        let (mut sums, lens) = pooled_sums(texts)?;
        if let Some(noise) = noise {
            sums = noisy_sums(&sums, &lens, noise)?;
        }
        let g = net
            .text_embedding(&sums, &lens)?
            .ok_or_else(|| candle_core::Error::Msg("no pooled-text branch".into()))?;
        g.matmul(&self.w.as_tensor().t()?)?
            .broadcast_add(self.b.as_tensor())
    }

    /// Mean cross-entropy of the items that carry a text label; None if none does.
    pub(super) fn loss(
        &self,
        net: &FlowNet,
        items: &[Item],
        noise: Option<TextNoise>,
    ) -> candle_core::Result<Option<Tensor>> {
        let (texts, labels): (Vec<&Tensor>, Vec<u32>) = items
            .iter()
            .filter_map(|i| {
                i.text_label
                    .map(|l| (i.pooled.as_ref().unwrap_or(&i.text), l as u32))
            })
            .unzip();
        if texts.is_empty() {
            return Ok(None);
        }
        let n = labels.len();
        let logits = self.logits(net, &texts, noise)?;
        let target = Tensor::from_vec(labels, n, &Device::Cpu)?;
        candle_nn::loss::cross_entropy(&logits, &target).map(Some)
    }

    /// How many of `cache`'s phrasings the read-out assigns to their own behaviour, of how
    /// many.
    pub(super) fn hits(
        &self,
        net: &FlowNet,
        cache: &TextCache,
    ) -> candle_core::Result<(usize, usize)> {
        let (texts, labels): (Vec<&Tensor>, Vec<u32>) = cache
            .h
            .iter()
            .enumerate()
            .flat_map(|(b, p)| p.iter().map(move |t| (t, b as u32)))
            .unzip();
        let pred: Vec<u32> = self.logits(net, &texts, None)?.argmax(1)?.to_vec1()?;
        Ok((
            pred.iter().zip(&labels).filter(|(a, b)| a == b).count(),
            labels.len(),
        ))
    }
}

//! One training run's state and step: sampling a batch, the flow-matching loss with scheduled
//! self-conditioning, the optimiser step, validation.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};

use super::batch::batch_of;
use super::batch::noisy_sums;
use super::batch::Item;
use super::batch::TextNoise;
use super::config::FlowTrainConfig;
use super::config::SWITCH_WINDOW;
use super::data::LatentData;
use super::text_cache::TextCache;
use super::text_cache::TextDrop;
use super::text_head::TextHead;
use crate::train::adam::Adam;
use crate::train::derive_seed;
use daji_flow::net::{FlowArch, FlowNet};

/// One logged step (or the mean of a logging window).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StepLog {
    pub step: u64,
    pub loss: f64,
    /// Mean later-chunk loss of self-conditioned steps (None without any in the window).
    pub loss_sc: Option<f64>,
    pub p_sc: f64,
    pub lr: f64,
    pub grad_norm: f64,
    /// Held-out-phrasing flow loss and sampled-chunk MSE on a fixed validation set.
    pub val_loss: f64,
    pub val_sample_mse: f64,
    pub elapsed_s: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct RunState {
    pub(super) config: FlowTrainConfig,
    pub(super) done: u64,
    pub(super) log: Vec<StepLog>,
}

pub(super) struct Trainer<'a> {
    pub(super) cfg: &'a FlowTrainConfig,
    pub(super) arch: FlowArch,
    pub(super) data: &'a LatentData,
    pub(super) train_text: &'a TextCache,
    /// H_text of the null text.
    pub(super) null_text: Tensor,
    pub(super) varmap: VarMap,
    pub(super) net: FlowNet,
    pub(super) adam: Adam,
    /// (sequence, frame) of every behaviour switch in the data.
    pub(super) switches: Vec<(usize, usize)>,
    /// The read-out of `text_aux_weight` (None when it is 0).
    pub(super) text_head: Option<TextHead>,
    /// The span `text_noise_off_span` keeps the noise out of.
    pub(super) noise_basis: Option<Tensor>,
}

impl Trainer<'_> {
    /// A chunk start in sequence `q` leaving room for `chunks` chunks.
    pub(super) fn start(&self, rng: &mut daji_msgs::Rng, q: usize, chunks: usize) -> usize {
        let rows = self.data.sequences[q].1.len();
        let room = rows.saturating_sub(chunks * self.arch.chunk_len);
        if rng.uniform() < self.cfg.p_start {
            0
        } else {
            ((rng.uniform() * (room + 1) as f64) as usize).min(room)
        }
    }

    /// A sequence and a start in it for `chunks` chunks: near a switch with probability
    /// `p_switch` (drawn only when it is > 0, so older runs keep their random streams),
    /// else a uniform sequence and [`Self::start`].
    pub(super) fn pick(&self, rng: &mut daji_msgs::Rng, chunks: usize) -> (usize, usize) {
        let n = self.data.sequences.len();
        if self.cfg.p_switch > 0.0 && !self.switches.is_empty() && rng.uniform() < self.cfg.p_switch
        {
            let i = ((rng.uniform() * self.switches.len() as f64) as usize)
                .min(self.switches.len() - 1);
            let (q, sw) = self.switches[i];
            let rows = self.data.sequences[q].1.len();
            let room = rows.saturating_sub(chunks * self.arch.chunk_len);
            let off = (rng.uniform() * SWITCH_WINDOW as f64) as usize;
            return (q, (sw + off).min(room));
        }
        let q = ((rng.uniform() * n as f64) as usize).min(n - 1);
        (q, self.start(rng, q, chunks))
    }

    pub(super) fn frames(&self, q: usize, a: usize, b: usize) -> &[f32] {
        &self.data.sequences[q].0[a * self.arch.d_z..b * self.arch.d_z]
    }

    /// The history of a teacher-forced sample at frame `t` of sequence `q` (behaviour
    /// `label`): its own last `max_obs` frames or, with probability `p_foreign_history`
    /// (drawn only when it is > 0, so older runs keep their random streams), a window of
    /// [`LatentData::foreign_window`].
    pub(super) fn history(
        &self,
        rng: &mut daji_msgs::Rng,
        q: usize,
        t: usize,
        label: usize,
    ) -> Vec<f32> {
        let l = self.arch.max_obs;
        if self.cfg.p_foreign_history > 0.0 && rng.uniform() < self.cfg.p_foreign_history {
            if let Some((q2, end)) = self.data.foreign_window(rng, label, l) {
                return self.frames(q2, end - l, end).to_vec();
            }
        }
        self.frames(q, t.saturating_sub(l), t).to_vec()
    }

    /// The network with the current weights and no gradient tracking (inference's layers
    /// copy them, transposed): self-conditioning rollouts and validation.
    pub(super) fn frozen(&self) -> candle_core::Result<FlowNet> {
        let ts: HashMap<String, Tensor> = self
            .varmap
            .data()
            .lock()
            .expect("varmap")
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
            .collect();
        FlowNet::new(
            self.arch.clone(),
            VarBuilder::from_tensors(ts, DType::F32, &Device::Cpu),
        )
    }

    /// A training forward's text noise; None without it, or when `train` is false
    /// (validation).
    pub(super) fn text_noise<'r>(
        &'r self,
        train: bool,
        rng: &'r mut daji_msgs::Rng,
    ) -> Option<TextNoise<'r>> {
        (train && self.cfg.text_noise > 0.0).then_some(TextNoise {
            sigma: self.cfg.text_noise,
            basis: self.noise_basis.as_ref(),
            rng,
        })
    }

    /// Flow-matching loss of `items` (weighted mean over samples) with fresh noise and times,
    /// and every sample's own loss; `train`: with the text noise of the run.
    pub(super) fn flow_loss(
        &self,
        net: &FlowNet,
        items: &[Item],
        rng: &mut daji_msgs::Rng,
        train: bool,
    ) -> candle_core::Result<(Tensor, Vec<f32>)> {
        let a = &self.arch;
        let mut b = batch_of(items, a)?;
        if let Some(noise) = self.text_noise(train, rng) {
            b.text_sum = noisy_sums(&b.text_sum, &b.text_len, noise)?;
        }
        let n = items.len();
        let per = a.chunk_len * a.d_z;
        let eps: Vec<f32> = (0..n * per).map(|_| rng.gaussian() as f32).collect();
        // s = 0.999·u, u ~ Beta(1.5, 1) (inverse CDF: u = U^(1/1.5)).
        b.s = (0..n)
            .map(|_| 0.999 * rng.uniform().powf(1.0 / 1.5))
            .collect();
        let mut xs = vec![0.0f32; n * per];
        let mut v = vec![0.0f32; n * per];
        for (i, it) in items.iter().enumerate() {
            let s = b.s[i] as f32;
            for j in 0..per {
                let e = eps[i * per + j];
                xs[i * per + j] = (1.0 - s) * e + s * it.target[j];
                v[i * per + j] = it.target[j] - e;
            }
        }
        let dev = Device::Cpu;
        b.x = Tensor::from_vec(xs, (n, a.chunk_len, a.d_z), &dev)?;
        let v = Tensor::from_vec(v, (n, a.chunk_len, a.d_z), &dev)?;
        let w: Vec<f32> = items.iter().map(|i| i.weight).collect();
        let wsum: f32 = w.iter().sum();
        let w = Tensor::from_vec(w, n, &dev)?;
        let per_sample = (net.velocity_batch(&b)? - v)?.sqr()?.mean((1, 2))?;
        let each = per_sample.to_vec1::<f32>()?;
        Ok((
            ((per_sample * w)?.sum_all()? / wsum.max(1e-9) as f64)?,
            each,
        ))
    }

    /// Training phrasing `pick` (mod their count) of behaviour `label`, or the null text;
    /// with the pooled text apart from it when the tokens are dropped.
    /// `word`: which of the phrasing's leave-one-word-out variants to use instead (word
    /// dropout; the whole phrasing when it has none).
    pub(super) fn text_for(
        &self,
        label: usize,
        pick: u64,
        drop: TextDrop,
        word: Option<u64>,
    ) -> (Tensor, Option<Tensor>) {
        let p = &self.train_text.h[label];
        let i = (pick % p.len() as u64) as usize;
        let phrasing = || {
            let v = self.train_text.variants[label]
                .get(i)
                .filter(|v| !v.is_empty());
            match (word, v) {
                (Some(w), Some(v)) => v[(w % v.len() as u64) as usize].clone(),
                _ => p[i].clone(),
            }
        };
        match drop {
            TextDrop::Text => (self.null_text.clone(), None),
            TextDrop::Tokens => (self.null_text.clone(), Some(phrasing())),
            TextDrop::None => (phrasing(), None),
        }
    }

    /// What the next sample drops (draws nothing without text or token dropout, so such
    /// runs keep their random streams).
    pub(super) fn drop_text(&self, rng: &mut daji_msgs::Rng) -> TextDrop {
        if self.cfg.text_dropout > 0.0 && rng.uniform() < self.cfg.text_dropout {
            TextDrop::Text
        } else if self.cfg.token_dropout > 0.0 && rng.uniform() < self.cfg.token_dropout {
            TextDrop::Tokens
        } else {
            TextDrop::None
        }
    }

    /// Whether the next sample's phrasing loses a word, and which (draws nothing without
    /// word dropout, so such runs keep their random streams).
    pub(super) fn drop_word(&self, rng: &mut daji_msgs::Rng) -> Option<u64> {
        (self.cfg.word_dropout > 0.0 && rng.uniform() < self.cfg.word_dropout)
            .then(|| rng.next_u64())
    }

    /// A teacher-forced step. Returns (flow loss, grad norm, the read-out's cross-entropy
    /// when it is trained).
    pub(super) fn step_tf(
        &mut self,
        rng: &mut daji_msgs::Rng,
        lr: f64,
    ) -> anyhow::Result<(f64, f64, Option<f64>)> {
        let l = self.arch.chunk_len;
        let mut items = Vec::with_capacity(self.cfg.batch);
        for _ in 0..self.cfg.batch {
            let (q, t) = self.pick(rng, 1);
            let label = self.data.sequences[q].1[t];
            let pick = rng.next_u64();
            let drop = self.drop_text(rng);
            let word = self.drop_word(rng);
            let (text, pooled) = self.text_for(label, pick, drop, word);
            items.push(Item {
                text,
                pooled,
                text_label: (drop != TextDrop::Text).then_some(label),
                hist: self.history(rng, q, t, label),
                target: self.frames(q, t, t + l).to_vec(),
                weight: 1.0,
            });
        }
        let (loss, _) = self.flow_loss(&self.net, &items, rng, true)?;
        let ce = match &self.text_head {
            Some(h) => h.loss(&self.net, &items, self.text_noise(true, rng))?,
            None => None,
        };
        let total = match &ce {
            Some(ce) => (&loss + (ce * self.cfg.text_aux_weight)?)?,
            None => loss.clone(),
        };
        let grads = total.backward()?;
        let norm = self.adam.apply(&grads, lr, self.cfg.grad_clip)?;
        Ok((
            loss.to_scalar::<f32>()? as f64,
            norm,
            ce.map(|c| c.to_scalar::<f32>().map(f64::from))
                .transpose()?,
        ))
    }

    /// A self-conditioned step. Returns (total loss, later-chunk loss, grad norm).
    pub(super) fn step_sc(
        &mut self,
        rng: &mut daji_msgs::Rng,
        lr: f64,
    ) -> anyhow::Result<(f64, f64, f64)> {
        let (l, k_sc, d_z) = (self.arch.chunk_len, self.cfg.sc_depth.max(2), self.arch.d_z);
        let frozen = self.frozen()?;
        let nb = self.cfg.sc_batch;
        let mut starts = Vec::with_capacity(nb);
        for _ in 0..nb {
            let (q, t) = self.pick(rng, k_sc);
            let pick = rng.next_u64();
            let drop = self.drop_text(rng);
            starts.push((q, t, pick, drop, self.drop_word(rng)));
        }
        // History buffers: ground truth before t, then generated chunks (last max_obs frames).
        let mut hists: Vec<Vec<f32>> = starts
            .iter()
            .map(|&(q, t, _, _, _)| {
                self.frames(q, t.saturating_sub(self.arch.max_obs), t)
                    .to_vec()
            })
            .collect();
        let mut items: Vec<Item> = Vec::with_capacity(nb * k_sc);
        for k in 0..k_sc {
            let chunk_items: Vec<Item> = starts
                .iter()
                .zip(&hists)
                .map(|(&(q, t, pick, drop, word), h)| {
                    let a = t + k * l;
                    let label = self.data.sequences[q].1[a];
                    let (text, pooled) = self.text_for(label, pick, drop, word);
                    Item {
                        text,
                        pooled,
                        text_label: (drop != TextDrop::Text).then_some(label),
                        hist: h.clone(),
                        target: self.frames(q, a, a + l).to_vec(),
                        weight: if k == 0 {
                            1.0
                        } else {
                            (self.cfg.sc_lambda / (k_sc - 1) as f64) as f32
                        },
                    }
                })
                .collect();
            if k + 1 < k_sc {
                let mut b = batch_of(&chunk_items, &self.arch)?;
                let noise: Vec<f32> = (0..nb * l * d_z).map(|_| rng.gaussian() as f32).collect();
                let noise = Tensor::from_vec(noise, (nb, l, d_z), &Device::Cpu)?;
                let gen: Vec<f32> = frozen
                    .sample_batch(&noise, &mut b)?
                    .flatten_all()?
                    .to_vec1()?;
                for (i, h) in hists.iter_mut().enumerate() {
                    h.extend_from_slice(&gen[i * l * d_z..(i + 1) * l * d_z]);
                    let keep = self.arch.max_obs * d_z;
                    if h.len() > keep {
                        h.drain(..h.len() - keep);
                    }
                }
            }
            items.extend(chunk_items);
        }
        let (loss, each) = self.flow_loss(&self.net, &items, rng, true)?;
        let grads = loss.backward()?;
        let norm = self.adam.apply(&grads, lr, self.cfg.grad_clip)?;
        let later = &each[nb..];
        Ok((
            loss.to_scalar::<f32>()? as f64,
            later.iter().map(|&v| v as f64).sum::<f64>() / later.len().max(1) as f64,
            norm,
        ))
    }

    /// Held-out-phrasing validation on fixed items: flow loss, and the MSE of chunks sampled
    /// from ground-truth history (what deployment does, one chunk).
    pub(super) fn validate(&self, held_out: &TextCache, seed: u64) -> anyhow::Result<(f64, f64)> {
        let net = self.frozen()?;
        let mut rng = daji_msgs::Rng::new(derive_seed(seed, 31, 0));
        let l = self.arch.chunk_len;
        let mut items = Vec::new();
        for _ in 0..self.cfg.val_items {
            let q = ((rng.uniform() * self.data.sequences.len() as f64) as usize)
                .min(self.data.sequences.len() - 1);
            let t = self.start(&mut rng, q, 1);
            let label = self.data.sequences[q].1[t];
            let p = &held_out.h[label];
            items.push(Item {
                text: p[(rng.next_u64() % p.len() as u64) as usize].clone(),
                pooled: None,
                text_label: Some(label),
                hist: self
                    .frames(q, t.saturating_sub(self.arch.max_obs), t)
                    .to_vec(),
                target: self.frames(q, t, t + l).to_vec(),
                weight: 1.0,
            });
        }
        let loss = self
            .flow_loss(&net, &items, &mut rng, false)?
            .0
            .to_scalar::<f32>()? as f64;
        let mut b = batch_of(&items, &self.arch)?;
        let n = items.len();
        let noise: Vec<f32> = (0..n * l * self.arch.d_z)
            .map(|_| rng.gaussian() as f32)
            .collect();
        let noise = Tensor::from_vec(noise, (n, l, self.arch.d_z), &Device::Cpu)?;
        let x0 = net.sample_batch(&noise, &mut b)?;
        let target: Vec<f32> = items
            .iter()
            .flat_map(|i| i.target.iter().copied())
            .collect();
        let target = Tensor::from_vec(target, (n, l, self.arch.d_z), &Device::Cpu)?;
        let mse = (x0 - target)?.sqr()?.mean_all()?.to_scalar::<f32>()? as f64;
        Ok((loss, mse))
    }

    /// The weights as `FlowModel::load` reads them, stored as f16 (half the size; training
    /// and every metric of the report use the stored weights).
    pub(super) fn write_weights(&self, path: &Path, dtype: DType) -> anyhow::Result<()> {
        let data = self.varmap.data().lock().expect("varmap");
        let map: HashMap<String, Tensor> = data
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().to_dtype(dtype)?)))
            .collect::<candle_core::Result<_>>()?;
        candle_core::safetensors::save(&map, path)?;
        Ok(())
    }
}

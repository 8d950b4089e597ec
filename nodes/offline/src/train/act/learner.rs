//! Learning: the FIFO buffer of recent rows, the observation statistics and the learner's
//! denoising + KL step with its learning-rate schedule.

use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use daji_msgs::NUM_JOINTS;

use super::config::arch;
use super::config::ActTrainConfig;
use super::config::ROW;
use crate::act_candle::ActNetCandle;
use crate::teacher::REF_DIM;
use crate::train::adam::Adam;
use crate::train::derive_seed;
use daji_control::obs::ACT_OBS_DIM;

/// The episode-seed stream of the prefill collection (apart from every iteration's).
pub(super) const PREFILL_STREAM: u64 = 1 << 20;

/// FIFO of training rows.
pub(super) struct Buffer {
    pub(super) rows: Vec<f32>,
    pub(super) cap: usize,
    /// Next row to overwrite once full.
    pub(super) head: usize,
}

impl Buffer {
    pub(super) fn len(&self) -> usize {
        self.rows.len() / ROW
    }
    pub(super) fn extend(&mut self, new: &[f32]) {
        for r in new.chunks_exact(ROW) {
            if self.len() < self.cap {
                self.rows.extend_from_slice(r);
            } else {
                self.rows[self.head * ROW..(self.head + 1) * ROW].copy_from_slice(r);
                self.head = (self.head + 1) % self.cap;
            }
        }
    }
    pub(super) fn row(&self, i: usize) -> &[f32] {
        &self.rows[i * ROW..(i + 1) * ROW]
    }
}

/// Per-dimension mean and std of the observations in `rows` (std floored at 1e-2; constant
/// inputs such as the compliance flags get 1).
pub(super) fn obs_stats(rows: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let n = (rows.len() / ROW) as f64;
    let mut sum = vec![0.0f64; ACT_OBS_DIM];
    let mut sq = vec![0.0f64; ACT_OBS_DIM];
    for r in rows.chunks_exact(ROW) {
        for i in 0..ACT_OBS_DIM {
            let v = r[i] as f64;
            sum[i] += v;
            sq[i] += v * v;
        }
    }
    let mean: Vec<f32> = sum.iter().map(|s| (s / n) as f32).collect();
    let std = (0..ACT_OBS_DIM)
        .map(|i| {
            let var = (sq[i] / n - (sum[i] / n).powi(2)).max(0.0);
            let s = var.sqrt();
            if s < 1e-6 {
                1.0
            } else {
                s.max(1e-2) as f32
            }
        })
        .collect();
    (mean, std)
}

/// The trainable network and its optimiser.
pub(super) struct Learner {
    pub(super) varmap: VarMap,
    pub(super) net: ActNetCandle,
    pub(super) adam: Adam,
    pub(super) rng: daji_msgs::Rng,
}

impl Learner {
    pub(super) fn new(init_weights: &Path, seed: u64, d_z: usize) -> anyhow::Result<Self> {
        let mut varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = ActNetCandle::new(arch(d_z), vb)?;
        varmap.load(init_weights)?;
        let vars: std::collections::HashMap<String, Var> =
            varmap.data().lock().expect("varmap").clone();
        let adam = Adam::new(&vars)?;
        Ok(Self {
            varmap,
            net,
            adam,
            rng: daji_msgs::Rng::new(derive_seed(seed, 7, 0)),
        })
    }

    pub(super) fn gaussians(&mut self, n: usize) -> Vec<f32> {
        (0..n).map(|_| self.rng.gaussian() as f32).collect()
    }

    /// One gradient step on a random minibatch; returns (mse, kl, grad norm).
    pub(super) fn step(
        &mut self,
        buf: &Buffer,
        batch: usize,
        lr: f64,
        cfg: &ActTrainConfig,
    ) -> anyhow::Result<(f64, f64, f64)> {
        let dev = Device::Cpu;
        let (mut obs, mut oref, mut act) = (
            Vec::with_capacity(batch * ACT_OBS_DIM),
            Vec::with_capacity(batch * REF_DIM),
            Vec::with_capacity(batch * NUM_JOINTS),
        );
        for _ in 0..batch {
            let i = (self.rng.uniform() * buf.len() as f64) as usize;
            let r = buf.row(i.min(buf.len() - 1));
            obs.extend_from_slice(&r[..ACT_OBS_DIM]);
            oref.extend_from_slice(&r[ACT_OBS_DIM..ACT_OBS_DIM + REF_DIM]);
            act.extend_from_slice(&r[ACT_OBS_DIM + REF_DIM..]);
        }
        let obs = Tensor::from_vec(obs, (batch, ACT_OBS_DIM), &dev)?;
        let oref = Tensor::from_vec(oref, (batch, REF_DIM), &dev)?;
        let a = Tensor::from_vec(act, (batch, NUM_JOINTS), &dev)?;
        let d_z = self.net.arch.d_z;
        let (mu, logvar) = self.net.e_ref(&oref)?;
        let (mu, logvar) = if cfg.freeze_encoder {
            (mu.detach(), logvar.detach())
        } else {
            (mu, logvar)
        };
        let logvar = logvar.clamp(-12.0, 6.0)?;
        let eps_z = Tensor::from_vec(self.gaussians(batch * d_z), (batch, d_z), &dev)?;
        let z = (&mu + (logvar.affine(0.5, 0.0)?.exp()? * eps_z)?)?;
        let feat = self.net.e_prop(&obs)?;
        let cond = Tensor::cat(&[&feat, &z], 1)?;
        // Timesteps: half at the two the sampler visits (τ = T, T/2), half uniform in 1..=T.
        let sched = self.net.schedule().clone();
        let t_max = sched.t_max();
        let visit = sched.sampling_steps(self.net.arch.sampling_steps);
        let mut taus = Vec::with_capacity(batch);
        let (mut sa, mut s1a) = (Vec::with_capacity(batch), Vec::with_capacity(batch));
        for _ in 0..batch {
            let tau = if self.rng.uniform() < 0.5 {
                visit[((self.rng.uniform() * visit.len() as f64) as usize).min(visit.len() - 1)]
            } else {
                1 + ((self.rng.uniform() * t_max as f64) as usize).min(t_max - 1)
            };
            let ab = sched.alpha_bar(tau);
            taus.push(tau as f32);
            sa.push(ab.sqrt() as f32);
            s1a.push((1.0 - ab).max(0.0).sqrt() as f32);
        }
        let eps_a = Tensor::from_vec(
            self.gaussians(batch * NUM_JOINTS),
            (batch, NUM_JOINTS),
            &dev,
        )?;
        let sa = Tensor::from_vec(sa, (batch, 1), &dev)?;
        let s1a = Tensor::from_vec(s1a, (batch, 1), &dev)?;
        let x = (a.broadcast_mul(&sa)? + eps_a.broadcast_mul(&s1a)?)?;
        let tau = Tensor::from_vec(taus, batch, &dev)?;
        let x0 = self.net.denoise(&x, &tau, &cond)?;
        let mse = (x0 - &a)?.sqr()?.sum(1)?.mean(0)?;
        let kl = ((mu.sqr()? + logvar.exp()? - &logvar)? - 1.0)?
            .sum(1)?
            .mean(0)?
            .affine(0.5, 0.0)?;
        let loss = (&mse + (&kl * cfg.kl_beta)?)?;
        let grads = loss.backward()?;
        let norm = self.adam.apply(&grads, lr, cfg.grad_clip)?;
        Ok((
            mse.to_scalar::<f32>()? as f64,
            kl.to_scalar::<f32>()? as f64,
            norm,
        ))
    }

    /// The weights as the deployment network reads them (plus the observation normalisation).
    pub(super) fn write_weights(
        &self,
        path: &Path,
        mean: &[f32],
        std: &[f32],
    ) -> anyhow::Result<()> {
        let mut w = daji_control::nn::TensorWriter::default();
        let data = self.varmap.data().lock().expect("varmap");
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        for n in names {
            let t = data[n].as_tensor();
            let v: Vec<f32> = t.flatten_all()?.to_vec1()?;
            w.add(n, t.dims(), &v);
        }
        if !mean.is_empty() {
            w.add("obs_norm.mean", &[ACT_OBS_DIM], mean);
            w.add("obs_norm.std", &[ACT_OBS_DIM], std);
        }
        w.write(path)
    }
}

/// Cosine decay from `lr` to `lr_min`, after a linear warm-up over `warmup_steps` (which
/// lets a fresh Adam's moments settle before full-size steps move a trained model).
pub(super) fn cosine_lr(cfg: &ActTrainConfig, step: u64, total: u64) -> f64 {
    let x = (step as f64 / total.max(1) as f64).min(1.0);
    let lr = cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + (std::f64::consts::PI * x).cos());
    if step < cfg.warmup_steps {
        lr * (step + 1) as f64 / cfg.warmup_steps as f64
    } else {
        lr
    }
}

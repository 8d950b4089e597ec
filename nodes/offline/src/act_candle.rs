//! The DAJI-Act network in candle: batched and differentiable, for training (distillation)
//! and as the framework engine `daji bench act` measures against the native kernels. Same
//! tensor names and formulas as [`daji_control::act::net`] (see its docs); parity is tested.

use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{linear, Linear, VarBuilder};

use daji_control::act::net::ActArch;
use daji_control::ddim::CosineSchedule;

pub struct ActNetCandle {
    pub arch: ActArch,
    e_prop: Vec<Linear>,
    e_ref: Vec<Linear>,
    e_ref_head: Linear,
    x_in: Linear,
    t_mlp: [Linear; 2],
    c_proj: Linear,
    blocks: Vec<[Linear; 3]>,
    final_mod: Linear,
    out: Linear,
    freqs: Tensor,
    schedule: CosineSchedule,
    /// (mean, std) as [1, d_prop], when the model normalises its observation.
    obs_norm: Option<(Tensor, Tensor)>,
}

fn elu_stack(layers: &[Linear], x: &Tensor) -> Result<Tensor> {
    let mut h = x.clone();
    for l in layers {
        h = l.forward(&h)?.elu(1.0)?;
    }
    Ok(h)
}

/// LayerNorm over the last dimension, no affine parameters.
fn layer_norm(x: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    xc.broadcast_div(&(var + eps)?.sqrt()?)
}

impl ActNetCandle {
    /// Builds the layers from `vb` (a safetensors file, or a VarMap when training).
    pub fn new(arch: ActArch, vb: VarBuilder) -> Result<Self> {
        let mut e_prop = Vec::new();
        let mut d = arch.d_prop;
        for (k, &h) in arch.prop_hidden.iter().enumerate() {
            e_prop.push(linear(d, h, vb.pp(format!("e_prop.{k}")))?);
            d = h;
        }
        let mut e_ref = Vec::new();
        let mut d = arch.d_ref;
        for (k, &h) in arch.ref_hidden.iter().enumerate() {
            e_ref.push(linear(d, h, vb.pp(format!("e_ref.{k}")))?);
            d = h;
        }
        let w = arch.width;
        let e_ref_head = linear(d, 2 * arch.d_z, vb.pp("e_ref.head"))?;
        let x_in = linear(arch.d_act, w, vb.pp("den.x_in"))?;
        let t_mlp = [
            linear(arch.time_dim, w, vb.pp("den.t_mlp.0"))?,
            linear(w, w, vb.pp("den.t_mlp.2"))?,
        ];
        let c_proj = linear(arch.d_cond(), w, vb.pp("den.c_proj"))?;
        let mut blocks = Vec::new();
        for b in 0..arch.blocks {
            let p = vb.pp(format!("den.blocks.{b}"));
            blocks.push([
                linear(w, 3 * w, p.pp("mod"))?,
                linear(w, w, p.pp("fc1"))?,
                linear(w, w, p.pp("fc2"))?,
            ]);
        }
        let final_mod = linear(w, 2 * w, vb.pp("den.final_mod"))?;
        let out = linear(w, arch.d_act, vb.pp("den.out"))?;
        let half = arch.time_dim / 2;
        let freqs: Vec<f32> = (0..half)
            .map(|k| (-(10000f64.ln()) * k as f64 / half as f64).exp() as f32)
            .collect();
        let freqs = Tensor::from_vec(freqs, (1, half), vb.device())?;
        let obs_norm = if vb.contains_tensor("obs_norm.mean") {
            Some((
                vb.get(arch.d_prop, "obs_norm.mean")?.unsqueeze(0)?,
                vb.get(arch.d_prop, "obs_norm.std")?.unsqueeze(0)?,
            ))
        } else {
            None
        };
        Ok(Self {
            obs_norm,
            schedule: CosineSchedule::new(arch.diffusion_steps),
            arch,
            e_prop,
            e_ref,
            e_ref_head,
            x_in,
            t_mlp,
            c_proj,
            blocks,
            final_mod,
            out,
            freqs,
        })
    }

    /// Loads a model's weights file onto `device`.
    pub fn load(arch: ActArch, weights: &std::path::Path, device: &Device) -> Result<Self> {
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&[weights], DType::F32, device)? };
        Self::new(arch, vb)
    }

    /// Sets the observation normalisation (training computes it from its first data).
    pub fn set_obs_norm(&mut self, mean: &[f32], std: &[f32]) -> Result<()> {
        let d = self.arch.d_prop;
        let dev = self.freqs.device().clone();
        self.obs_norm = Some((
            Tensor::from_slice(mean, (1, d), &dev)?,
            Tensor::from_slice(std, (1, d), &dev)?,
        ));
        Ok(())
    }

    /// E_prop: [B, d_prop] → [B, d_feat].
    pub fn e_prop(&self, obs: &Tensor) -> Result<Tensor> {
        match &self.obs_norm {
            Some((m, s)) => elu_stack(&self.e_prop, &obs.broadcast_sub(m)?.broadcast_div(s)?),
            None => elu_stack(&self.e_prop, obs),
        }
    }

    /// E_ref: [B, d_ref] → (μ, log σ²), each [B, d_z].
    pub fn e_ref(&self, o_ref: &Tensor) -> Result<(Tensor, Tensor)> {
        let h = self.e_ref_head.forward(&elu_stack(&self.e_ref, o_ref)?)?;
        let d = self.arch.d_z;
        Ok((h.narrow(1, 0, d)?, h.narrow(1, d, d)?))
    }

    /// D(x_τ, τ, c) → x̂₀ for a batch: x [B, d_act], tau [B] (f32), cond [B, d_cond].
    pub fn denoise(&self, x: &Tensor, tau: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let ang = tau.unsqueeze(1)?.broadcast_mul(&self.freqs)?;
        let feats = Tensor::cat(&[ang.cos()?, ang.sin()?], 1)?;
        let t = self.t_mlp[1].forward(&self.t_mlp[0].forward(&feats)?.silu()?)?;
        let s = (t + self.c_proj.forward(cond)?)?.silu()?;
        let w = self.arch.width;
        let eps = self.arch.ln_eps as f64;
        let mut h = self.x_in.forward(x)?;
        for [m, fc1, fc2] in &self.blocks {
            let m = m.forward(&s)?;
            let (shift, scale, gate) = (
                m.narrow(1, 0, w)?,
                m.narrow(1, w, w)?,
                m.narrow(1, 2 * w, w)?,
            );
            let n = (layer_norm(&h, eps)? * (scale + 1.0)?)?.add(&shift)?;
            h = (h + gate.mul(&fc2.forward(&fc1.forward(&n)?.silu()?)?)?)?;
        }
        let m = self.final_mod.forward(&s)?;
        let (shift, scale) = (m.narrow(1, 0, w)?, m.narrow(1, w, w)?);
        let n = (layer_norm(&h, eps)? * (scale + 1.0)?)?.add(&shift)?;
        self.out.forward(&n)
    }

    /// Deterministic DDIM over the sampling steps: feat [B, d_feat], z [B, d_z], noise
    /// [B, d_act] → actions [B, d_act].
    pub fn decode(&self, feat: &Tensor, z: &Tensor, noise: &Tensor) -> Result<Tensor> {
        let cond = Tensor::cat(&[feat, z], 1)?;
        let b = noise.dim(0)?;
        let mut x = noise.clone();
        let steps = self.schedule.sampling_steps(self.arch.sampling_steps);
        for (k, &tau) in steps.iter().enumerate() {
            let next = steps.get(k + 1).copied().unwrap_or(0);
            let t = Tensor::full(tau as f32, b, x.device())?;
            let x0 = self.denoise(&x, &t, &cond)?;
            let (ab, abn) = (self.schedule.alpha_bar(tau), self.schedule.alpha_bar(next));
            let eps = ((&x - (&x0 * ab.sqrt())?)? / (1.0 - ab).sqrt())?;
            x = ((x0 * abn.sqrt())? + (eps * (1.0 - abn).max(0.0).sqrt())?)?;
        }
        Ok(x)
    }

    pub fn schedule(&self) -> &CosineSchedule {
        &self.schedule
    }
}

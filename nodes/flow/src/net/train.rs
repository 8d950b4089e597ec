//! The batched, differentiable forward pass training uses: B samples with padded text and
//! history, per-sample modulation; the same weights and formulas as inference.

use candle_core::{DType, Module, Result, Tensor, D};
use candle_nn::Linear;

use super::ops::{fast, plain_ln};
use super::{Attention, FlowNet};

/// A training batch for [`FlowNet::velocity_batch`]: B samples, text padded to the longest
/// phrase, history left-padded to `max_obs` frames (newest last, as inference places it).
pub struct FlowBatch {
    /// Noisy chunks X_s [B, chunk_len, d_z].
    pub x: Tensor,
    /// Flow time of every sample.
    pub s: Vec<f64>,
    /// H_text [B, L_text, d_text].
    pub text: Tensor,
    /// Token sums of the text that `text_pool` pools [B, d_text]: `text`'s own, or under
    /// token dropout the phrasing whose tokens the cross-attention does not see.
    pub text_sum: Tensor,
    /// Real tokens of that pooled text [B, 1].
    pub text_len: Tensor,
    /// History [B, max_obs, d_z].
    pub hist: Tensor,
    /// Additive cross-attention mask [B, 1, 1, L_text + max_obs]: 0 where a token is real,
    /// −1e9 on padding.
    pub mask: Tensor,
}

/// GELU for training: the fast kernel with its backward (candle's own GELU calls libm's powf
/// and tanh per element and its backward more, a third of a training step).
pub(super) fn gelu_train(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == DType::F32 {
        x.contiguous()?.apply_op1(fast::Op::Gelu)
    } else {
        x.gelu()
    }
}

/// `l` on x [B, N, in] as one [B·N, in] matmul.
fn lin3(l: &Linear, x: &Tensor) -> Result<Tensor> {
    let (b, n, i) = x.dims3()?;
    let y = l.forward(&x.reshape((b * n, i))?)?;
    let o = y.dim(1)?;
    y.reshape((b, n, o))
}

/// Differentiable AdaLN with per-sample modulation: x [B, N, w], shift/scale [B, 1, w].
fn adaln_b(x: &Tensor, shift: &Tensor, scale: &Tensor, eps: f64) -> Result<Tensor> {
    plain_ln(x, eps)?
        .broadcast_mul(&(scale + 1.0)?)?
        .broadcast_add(shift)
}

impl Attention {
    /// [B, N, w] → [B, heads, N, w/heads].
    fn split_b(&self, x: &Tensor) -> Result<Tensor> {
        let (b, n, w) = x.dims3()?;
        x.reshape((b, n, self.heads, w / self.heads))?
            .transpose(1, 2)?
            .contiguous()
    }

    /// Batched multi-head attention of x [B, N, w] over src [B, M, d_kv] with an optional
    /// additive mask [B, 1, 1, M]; candle's own (differentiable) ops.
    fn forward_b(&self, x: &Tensor, src: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
        let (b, n, w) = x.dims3()?;
        let dh = w / self.heads;
        let q = (self.split_b(&lin3(&self.q, x)?)? * (1.0 / (dh as f64).sqrt()))?;
        let k = self.split_b(&lin3(&self.k, src)?)?;
        let v = self.split_b(&lin3(&self.v, src)?)?;
        let mut att = q.matmul(&k.transpose(2, 3)?.contiguous()?)?;
        if let Some(m) = mask {
            att = att.broadcast_add(m)?;
        }
        let att = candle_nn::ops::softmax(&att, D::Minus1)?;
        let y = att
            .matmul(&v)?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b, n, w))?;
        lin3(&self.o, &y)
    }
}

impl FlowNet {
    /// The velocity of a whole batch with candle's differentiable ops (training, and the
    /// self-conditioning rollouts of training): the same network as [`Self::velocity`], which
    /// the parity test checks. Returns [B, chunk_len, d_z].
    pub fn velocity_batch(&self, b: &FlowBatch) -> Result<Tensor> {
        let a = &self.arch;
        let w = a.width;
        let eps = a.ln_eps;
        let (n_b, _, _) = b.x.dims3()?;
        // Flow-time modulation per sample.
        let mut f = vec![0.0f32; n_b * a.time_dim];
        for (i, s) in b.s.iter().enumerate() {
            daji_control::act::net::timestep_features(
                a.time_scale * s,
                a.time_dim,
                &mut f[i * a.time_dim..(i + 1) * a.time_dim],
            );
        }
        let feats = Tensor::from_vec(f, (n_b, a.time_dim), &self.device)?;
        let mut t = self.t_mlp[1].forward(&self.t_mlp[0].forward(&feats)?.silu()?)?;
        if let Some(g) = self.text_embedding(&b.text_sum, &b.text_len)? {
            t = (t + g)?;
        }
        let st = t.silu()?;
        // E_obs on the padded history; padded frames are masked out of the attention.
        let hist = b.hist.narrow(1, b.hist.dim(1)? - a.max_obs, a.max_obs)?;
        let h = lin3(&self.obs_fc2, &gelu_train(&lin3(&self.obs_fc1, &hist)?)?)?;
        let h = h.broadcast_add(&self.obs_pos.unsqueeze(0)?)?;
        let ln_w = self.obs_ln.weight();
        let ln_b = self
            .obs_ln
            .bias()
            .ok_or_else(|| candle_core::Error::Msg("e_obs.ln has no bias".into()))?;
        let h_obs = plain_ln(&h, eps)?
            .broadcast_mul(ln_w)?
            .broadcast_add(ln_b)?;
        let c = Tensor::cat(&[&b.text, &h_obs], 1)?;
        let lat = lin3(&self.x_in, &b.x)?.broadcast_add(&self.lat_pos.unsqueeze(0)?)?;
        let q = self.queries.unsqueeze(0)?.repeat((n_b, 1, 1))?;
        let mut h = Tensor::cat(&[&q, &lat], 1)?;
        for blk in &self.blocks {
            let m = blk.modulation.forward(&st)?.unsqueeze(1)?;
            let part = |i: usize| m.narrow(2, i * w, w);
            let n = adaln_b(&h, &part(0)?, &part(1)?, eps)?;
            h = (&h + part(2)?.broadcast_mul(&blk.self_attn.forward_b(&n, &n, None)?)?)?;
            let n = adaln_b(&h, &part(3)?, &part(4)?, eps)?;
            h = (&h
                + part(5)?.broadcast_mul(&blk.cross_attn.forward_b(&n, &c, Some(&b.mask))?)?)?;
            let n = adaln_b(&h, &part(6)?, &part(7)?, eps)?;
            let y = lin3(&blk.fc2, &gelu_train(&lin3(&blk.fc1, &n)?)?)?;
            h = (&h + part(8)?.broadcast_mul(&y)?)?;
        }
        let m = self.final_mod.forward(&st)?.unsqueeze(1)?;
        let lat = h.narrow(1, a.n_query, a.chunk_len)?;
        let mut y = adaln_b(&lat, &m.narrow(2, 0, w)?, &m.narrow(2, w, w)?, eps)?;
        let last = self.out.len() - 1;
        for (k, l) in self.out.iter().enumerate() {
            y = lin3(l, &y)?;
            if k < last {
                y = gelu_train(&y)?;
            }
        }
        Ok(y)
    }

    /// Euler sampling of a whole batch from `noise` [B, chunk_len, d_z] (the batch's `x` and
    /// `s` are replaced), as [`Self::sample`] does for one chunk.
    pub fn sample_batch(&self, noise: &Tensor, b: &mut FlowBatch) -> Result<Tensor> {
        let m = self.arch.euler_steps;
        let n_b = noise.dim(0)?;
        b.x = noise.clone();
        for k in 0..m {
            b.s = vec![k as f64 / m as f64; n_b];
            let v = self.velocity_batch(b)?;
            b.x = (&b.x + (v * (1.0 / m as f64))?)?;
        }
        Ok(b.x.clone())
    }
}

//! Training batches: items padded into a [`FlowBatch`], and the noise maths on pooled text
//! (sums, span noise, the pooled-text basis).

use candle_core::{DType, Device, Tensor};

use daji_flow::net::{FlowArch, FlowBatch};

/// One chunk to learn: its text, history and target.
pub(super) struct Item {
    pub(super) text: Tensor,
    /// H_text whose mean drives the pooled-text branch when it is not `text`: the phrasing,
    /// while a token-dropped sample's cross-attention sees the null text.
    pub(super) pooled: Option<Tensor>,
    /// The behaviour its text names (None for the null text): the read-out's target.
    pub(super) text_label: Option<usize>,
    pub(super) hist: Vec<f32>,
    pub(super) target: Vec<f32>,
    pub(super) weight: f32,
}

/// Pads and stacks `items` into a batch; `x` and `s` are filled by the caller.
pub(super) fn batch_of(items: &[Item], arch: &FlowArch) -> candle_core::Result<FlowBatch> {
    let dev = Device::Cpu;
    let (d_z, d_t, l_obs) = (arch.d_z, arch.d_text, arch.max_obs);
    let l_text = items
        .iter()
        .map(|i| i.text.dim(0).unwrap_or(1))
        .max()
        .unwrap_or(1);
    let mut texts = Vec::with_capacity(items.len());
    let mut hist = vec![0.0f32; items.len() * l_obs * d_z];
    let mut mask = vec![0.0f32; items.len() * (l_text + l_obs)];
    for (b, it) in items.iter().enumerate() {
        let l = it.text.dim(0)?;
        texts.push(if l < l_text {
            Tensor::cat(
                &[
                    &it.text,
                    &Tensor::zeros((l_text - l, d_t), DType::F32, &dev)?,
                ],
                0,
            )?
        } else {
            it.text.clone()
        });
        let m = &mut mask[b * (l_text + l_obs)..(b + 1) * (l_text + l_obs)];
        m[l..l_text].iter_mut().for_each(|v| *v = -1e9);
        let n = it.hist.len() / d_z;
        m[l_text..l_text + l_obs - n]
            .iter_mut()
            .for_each(|v| *v = -1e9);
        let dst = &mut hist[(b * l_obs + l_obs - n) * d_z..(b + 1) * l_obs * d_z];
        dst.copy_from_slice(&it.hist);
    }
    let nb = items.len();
    let pooled: Vec<&Tensor> = items
        .iter()
        .map(|i| i.pooled.as_ref().unwrap_or(&i.text))
        .collect();
    let (text_sum, text_len) = pooled_sums(&pooled)?;
    Ok(FlowBatch {
        x: Tensor::zeros((nb, arch.chunk_len, d_z), DType::F32, &dev)?,
        s: vec![0.0; nb],
        text: Tensor::stack(&texts, 0)?,
        text_sum,
        text_len,
        hist: Tensor::from_vec(hist, (nb, l_obs, d_z), &dev)?,
        mask: Tensor::from_vec(mask, (nb, 1, 1, l_text + l_obs), &dev)?,
    })
}

/// Token sums [N, d_text] and token counts [N, 1] of `texts` (H_text each): what the
/// pooled-text branch reads.
pub(super) fn pooled_sums(texts: &[&Tensor]) -> candle_core::Result<(Tensor, Tensor)> {
    let sums = texts
        .iter()
        .map(|t| t.sum_keepdim(0))
        .collect::<candle_core::Result<Vec<_>>>()?;
    let lens: Vec<f32> = texts.iter().map(|t| t.dim(0).unwrap_or(1) as f32).collect();
    Ok((
        Tensor::cat(&sums, 0)?,
        Tensor::from_vec(lens, (texts.len(), 1), &Device::Cpu)?,
    ))
}

/// The text noise of a training forward ([`FlowTrainConfig::text_noise`]).
pub(super) struct TextNoise<'a> {
    pub(super) sigma: f64,
    /// Orthonormal rows [k, d_text] whose span the noise is kept out of
    /// (`text_noise_off_span`).
    pub(super) basis: Option<&'a Tensor>,
    pub(super) rng: &'a mut daji_msgs::Rng,
}

/// `sums` (token sums [N, d_text] over `lens` [N, 1] tokens) with Gaussian noise of `sigma` ×
/// the mean's RMS added to their mean, per dimension, less its part in `basis`' span: what
/// the pooled-text branch reads is then the unit-RMS feature plus noise of about `sigma`.
pub(super) fn noisy_sums(
    sums: &Tensor,
    lens: &Tensor,
    noise: TextNoise,
) -> candle_core::Result<Tensor> {
    let (n, d) = sums.dims2()?;
    let rms = sums.broadcast_div(lens)?.sqr()?.mean_keepdim(1)?.sqrt()?;
    let eps: Vec<f32> = (0..n * d)
        .map(|_| (noise.sigma * noise.rng.gaussian()) as f32)
        .collect();
    let mut eps = Tensor::from_vec(eps, (n, d), &Device::Cpu)?;
    if let Some(q) = noise.basis {
        eps = (&eps - eps.matmul(&q.t()?)?.matmul(q)?)?;
    }
    sums + eps.broadcast_mul(&(rms * lens)?)?
}

/// An orthonormal basis [k, d_text] (Gram–Schmidt, in f64) of the span of `texts`' pooled
/// features (H_text each, as the branch reads them: mean over tokens, unit RMS), dropping
/// any that is (nearly) in the span of those before it.
pub(super) fn pooled_span_basis(texts: &[Vec<&Tensor>]) -> candle_core::Result<Tensor> {
    let mut basis: Vec<Vec<f64>> = Vec::new();
    let mut d = 0;
    for group in texts.iter().filter(|g| !g.is_empty()) {
        let (sums, lens) = pooled_sums(group)?;
        let p: Vec<Vec<f32>> = sums.broadcast_div(&lens)?.to_vec2()?;
        d = p[0].len();
        // The group's mean of unit-RMS features.
        let mut v = vec![0.0f64; d];
        for row in &p {
            let rms = (row.iter().map(|x| (*x as f64).powi(2)).sum::<f64>() / d as f64).sqrt();
            for (a, x) in v.iter_mut().zip(row) {
                *a += *x as f64 / rms.max(1e-12) / p.len() as f64;
            }
        }
        let norm0 = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for b in &basis {
            let dot: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
            v.iter_mut().zip(b).for_each(|(x, y)| *x -= dot * y);
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm > 1e-6 * norm0.max(1e-12) {
            basis.push(v.iter().map(|x| x / norm).collect());
        }
    }
    let k = basis.len();
    let flat: Vec<f32> = basis.into_iter().flatten().map(|x| x as f32).collect();
    Tensor::from_vec(flat, (k, d), &Device::Cpu)
}

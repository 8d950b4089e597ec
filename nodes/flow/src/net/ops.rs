//! Inference's elementwise and row operations: GELU, SiLU, softmax, AdaLN and gated adds as
//! fused candle ops.

use candle_core::{Result, Tensor, D};

/// GELU, tanh approximation (as DiT's MLP).
pub(super) fn gelu(x: &Tensor) -> Result<Tensor> {
    if fast_path(x) {
        x.contiguous()?.apply_op1_no_bwd(&fast::Op::Gelu)
    } else {
        x.gelu()
    }
}

pub(super) fn silu(x: &Tensor) -> Result<Tensor> {
    if fast_path(x) {
        x.contiguous()?.apply_op1_no_bwd(&fast::Op::Silu)
    } else {
        x.silu()
    }
}

pub(super) fn softmax(x: &Tensor) -> Result<Tensor> {
    if fast_path(x) {
        x.contiguous()?.apply_op1_no_bwd(&fast::Op::Softmax)
    } else {
        candle_nn::ops::softmax_last_dim(x)
    }
}

/// LayerNorm over the last dimension without affine parameters.
pub(super) fn plain_ln(x: &Tensor, eps: f64) -> Result<Tensor> {
    let mean = x.mean_keepdim(D::Minus1)?;
    let xc = x.broadcast_sub(&mean)?;
    let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
    xc.broadcast_div(&(var + eps)?.sqrt()?)
}

pub(super) fn fast_path(x: &Tensor) -> bool {
    x.device().is_cpu() && !x.track_op()
}

/// x [N, w] modulated by shift, scale [1, w].
pub(super) fn adaln(x: &Tensor, shift: &Tensor, scale: &Tensor, eps: f64) -> Result<Tensor> {
    if fast_path(x) && !shift.track_op() {
        return x.contiguous()?.apply_op3_no_bwd(
            &shift.contiguous()?,
            &scale.contiguous()?,
            &fast::RowOp::AdaLn(eps as f32),
        );
    }
    plain_ln(x, eps)?
        .broadcast_mul(&(scale + 1.0)?)?
        .broadcast_add(shift)
}

/// x + gate ⊙ y, gate [1, w].
pub(super) fn gated_add(x: &Tensor, gate: &Tensor, y: &Tensor) -> Result<Tensor> {
    if fast_path(x) && !y.track_op() && !gate.track_op() {
        return x.contiguous()?.apply_op3_no_bwd(
            &gate.contiguous()?,
            &y.contiguous()?,
            &fast::RowOp::GatedAdd,
        );
    }
    x + gate.broadcast_mul(y)?
}

/// Elementwise kernels as candle ops for inference (candle's CPU GELU, SiLU and softmax call
/// libm per element and cost more than the matmuls here). Training uses candle's own ops
/// (same formulas, differentiable).
pub(super) mod fast {
    use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Result, Shape};

    fn f32s<'a>(name: &str, s: &'a CpuStorage, l: &Layout) -> Result<&'a [f32]> {
        let CpuStorage::F32(v) = s else {
            candle_core::bail!("{name}: f32 only");
        };
        let Some((a, b)) = l.contiguous_offsets() else {
            candle_core::bail!("{name}: contiguous input only");
        };
        Ok(&v[a..b])
    }

    /// Whether the loops below may run as their AVX2 + FMA build.
    fn wide() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        }
        #[cfg(not(target_arch = "x86_64"))]
        false
    }

    /// Fused row ops on x [N, w] with two [1, w] vectors.
    pub enum RowOp {
        /// LN(x)·(1 + scale) + shift; args (x, shift, scale); LN without affine.
        AdaLn(f32),
        /// x + gate ⊙ y; args (x, gate, y), y [N, w].
        GatedAdd,
    }

    impl RowOp {
        /// The rows of x (width `w`) into `out`.
        #[inline(always)]
        fn run(&self, x: &[f32], a: &[f32], b: &[f32], w: usize, out: &mut [f32]) {
            match self {
                RowOp::AdaLn(eps) => {
                    let (shift, scale) = (a, b);
                    for (row, o) in x.chunks_exact(w).zip(out.chunks_exact_mut(w)) {
                        let mean = row.iter().sum::<f32>() / w as f32;
                        let var =
                            row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / w as f32;
                        let inv = 1.0 / (var + eps).sqrt();
                        for j in 0..w {
                            o[j] = (row[j] - mean) * inv * (1.0 + scale[j]) + shift[j];
                        }
                    }
                }
                RowOp::GatedAdd => {
                    let (gate, y) = (a, b);
                    for ((row, yr), o) in x
                        .chunks_exact(w)
                        .zip(y.chunks_exact(w))
                        .zip(out.chunks_exact_mut(w))
                    {
                        for j in 0..w {
                            o[j] = row[j] + gate[j] * yr[j];
                        }
                    }
                }
            }
        }

        /// [`RowOp::run`] built for AVX2 + FMA: 8 lanes instead of 4, the same results (Rust
        /// never fuses a multiply and an add by itself).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn run_avx2(&self, x: &[f32], a: &[f32], b: &[f32], w: usize, out: &mut [f32]) {
            self.run(x, a, b, w, out)
        }
    }

    impl CustomOp3 for RowOp {
        fn name(&self) -> &'static str {
            match self {
                RowOp::AdaLn(_) => "fast-adaln",
                RowOp::GatedAdd => "fast-gated-add",
            }
        }
        fn cpu_fwd(
            &self,
            s1: &CpuStorage,
            l1: &Layout,
            s2: &CpuStorage,
            l2: &Layout,
            s3: &CpuStorage,
            l3: &Layout,
        ) -> Result<(CpuStorage, Shape)> {
            let x = f32s(self.name(), s1, l1)?;
            let a = f32s(self.name(), s2, l2)?;
            let b = f32s(self.name(), s3, l3)?;
            let w = *l1.shape().dims().last().unwrap_or(&1);
            let mut out = vec![0.0f32; x.len()];
            #[cfg(target_arch = "x86_64")]
            if wide() {
                // SAFETY: the CPU has AVX2 and FMA.
                unsafe { self.run_avx2(x, a, b, w, &mut out) };
                return Ok((CpuStorage::F32(out), l1.shape().clone()));
            }
            self.run(x, a, b, w, &mut out);
            Ok((CpuStorage::F32(out), l1.shape().clone()))
        }
    }

    pub enum Op {
        Gelu,
        /// d GELU(x) / dx (the backward of [`Op::Gelu`]).
        GeluGrad,
        Silu,
        /// Softmax over the last dimension.
        Softmax,
    }

    /// d/dx of the tanh-form GELU.
    #[inline(always)]
    fn gelu_grad(x: f32) -> f32 {
        const C: f32 = 0.797_884_6;
        const A: f32 = 0.044_715;
        let u = C * (x + A * x * x * x);
        let t = 1.0 - 2.0 / (daji_control::nn::exp_fast(2.0 * u) + 1.0);
        0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * C * (1.0 + 3.0 * A * x * x)
    }

    impl Op {
        /// In place on `v`, rows of length `n`.
        #[inline(always)]
        fn run(&self, v: &mut [f32], n: usize) {
            match self {
                Op::Gelu => v
                    .iter_mut()
                    .for_each(|x| *x = daji_control::nn::gelu_tanh_fast(*x)),
                Op::GeluGrad => v.iter_mut().for_each(|x| *x = gelu_grad(*x)),
                Op::Silu => v
                    .iter_mut()
                    .for_each(|x| *x = daji_control::nn::silu_fast(*x)),
                Op::Softmax => daji_control::nn::softmax_rows(v, n),
            }
        }

        /// [`Op::run`] built for AVX2 + FMA (as [`RowOp::run_avx2`]).
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn run_avx2(&self, v: &mut [f32], n: usize) {
            self.run(v, n)
        }
    }

    impl CustomOp1 for Op {
        fn name(&self) -> &'static str {
            match self {
                Op::Gelu => "fast-gelu",
                Op::GeluGrad => "fast-gelu-grad",
                Op::Silu => "fast-silu",
                Op::Softmax => "fast-softmax",
            }
        }
        fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
            let mut out = f32s(self.name(), s, l)?.to_vec();
            let n = *l.shape().dims().last().unwrap_or(&1);
            #[cfg(target_arch = "x86_64")]
            if wide() {
                // SAFETY: the CPU has AVX2 and FMA.
                unsafe { self.run_avx2(&mut out, n) };
                return Ok((CpuStorage::F32(out), l.shape().clone()));
            }
            self.run(&mut out, n);
            Ok((CpuStorage::F32(out), l.shape().clone()))
        }

        /// Training backward of GELU (the other ops run forward only).
        fn bwd(
            &self,
            arg: &candle_core::Tensor,
            _res: &candle_core::Tensor,
            grad_res: &candle_core::Tensor,
        ) -> Result<Option<candle_core::Tensor>> {
            match self {
                Op::Gelu => {
                    let d = arg.contiguous()?.apply_op1_no_bwd(&Op::GeluGrad)?;
                    Ok(Some(grad_res.mul(&d)?))
                }
                _ => candle_core::bail!("{}: no backward", self.name()),
            }
        }
    }
}

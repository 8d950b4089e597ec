//! Activations and normalisation on slices: fast approximations where the network tolerates
//! them (checked against libm in the tests).

/// e^x for f32 with relative error < 1e-6, in plain arithmetic that vectorises (libm's
/// `expf` does not: per element it cost more than DAJI-Flow's matmuls). Cody–Waite range
/// reduction and a degree-6 polynomial.
#[inline(always)]
pub fn exp_fast(x: f32) -> f32 {
    let x = x.clamp(-87.3, 88.7);
    // n = round(x / ln 2) by the 1.5·2^23 trick (no rounding instruction needed).
    let magic = 12_582_912.0f32;
    let n = (x * std::f32::consts::LOG2_E + magic) - magic;
    let r = x - n * 0.693_145_75 - n * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (0.166_666_67
                    + r * (0.041_666_668 + r * (0.008_333_457 + r * 0.001_388_89)))));
    let bits = ((n as i32 + 127) << 23) as u32;
    p * f32::from_bits(bits)
}

/// GELU, tanh approximation (DiT's MLP activation): 0.5x(1 + tanh(√(2/π)(x + 0.044715x³))).
#[inline(always)]
pub fn gelu_tanh_fast(x: f32) -> f32 {
    let u = 0.797_884_6 * (x + 0.044_715 * x * x * x);
    // tanh(u) = 1 − 2/(e^{2u} + 1)
    let t = 1.0 - 2.0 / (exp_fast(2.0 * u) + 1.0);
    0.5 * x * (1.0 + t)
}

#[inline(always)]
pub fn silu_fast(x: f32) -> f32 {
    x / (1.0 + exp_fast(-x))
}

/// In-place softmax of each row of length `n`. Maximum and sum in lanes, so that every loop
/// vectorises (a running sum beside the exponentials kept the whole loop scalar).
#[inline(always)]
pub fn softmax_rows(x: &mut [f32], n: usize) {
    for row in x.chunks_exact_mut(n) {
        let mut lanes = [f32::NEG_INFINITY; 8];
        for (i, &v) in row.iter().enumerate() {
            lanes[i % 8] = lanes[i % 8].max(v);
        }
        let m = lanes.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        row.iter_mut().for_each(|v| *v = exp_fast(*v - m));
        let inv = 1.0 / lane_sum(row.iter().copied());
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

/// LayerNorm without affine parameters (AdaLN supplies scale and shift), in place.
#[inline]
pub fn layer_norm(x: &mut [f32], eps: f32) {
    let n = x.len() as f32;
    let mean = lane_sum(x.iter().copied()) / n;
    let var = lane_sum(x.iter().map(|v| (v - mean) * (v - mean))) / n;
    let inv = 1.0 / (var + eps).sqrt();
    x.iter_mut().for_each(|v| *v = (*v - mean) * inv);
}

/// A sum in 8 interleaved partial sums, which the compiler keeps in one vector register
/// (a plain f32 `sum` must add in order, one element at a time).
#[inline(always)]
fn lane_sum(v: impl Iterator<Item = f32>) -> f32 {
    let mut lanes = [0.0f32; 8];
    for (i, x) in v.enumerate() {
        lanes[i % 8] += x;
    }
    lanes.iter().sum()
}

#[inline]
pub fn elu(x: &mut [f32]) {
    x.iter_mut()
        .for_each(|v| *v = if *v > 0.0 { *v } else { v.exp_m1() });
}

/// SiLU in place, on [`exp_fast`] so the loop vectorises (libm's exp is a call per element:
/// a tenth of DAJI-Act's tick).
#[inline]
pub fn silu(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = silu_fast(*v));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_gelu_silu_softmax_match_libm() {
        let mut x = -80.0f32;
        while x < 80.0 {
            let (a, b) = (exp_fast(x), x.exp());
            assert!(((a - b) / b).abs() < 1e-6, "exp({x}): {a} vs {b}");
            let g = 0.5 * x * (1.0 + (0.797_884_6f32 * (x + 0.044_715 * x * x * x)).tanh());
            assert!(
                (gelu_tanh_fast(x) - g).abs() <= 1e-6 * g.abs().max(1.0),
                "gelu({x})"
            );
            let s = x / (1.0 + (-x).exp());
            assert!(
                (silu_fast(x) - s).abs() <= 1e-6 * s.abs().max(1.0),
                "silu({x})"
            );
            x += 0.01;
        }
        let mut r = [1.0f32, 2.0, 3.0, -1000.0];
        softmax_rows(&mut r, 4);
        let e: f32 = [1.0f32, 2.0, 3.0].iter().map(|v| (v - 3.0).exp()).sum();
        assert!((r[2] - 1.0 / e).abs() < 1e-6 && r[3] < 1e-30);
    }

    #[test]
    fn activations_and_layer_norm() {
        let mut x = [-1.0f32, 0.0, 2.0];
        elu(&mut x);
        assert!((x[0] - (-0.632_120_56)).abs() < 1e-6 && x[1] == 0.0 && x[2] == 2.0);
        let mut x = [-1.0f32, 0.0, 2.0];
        silu(&mut x);
        assert!((x[0] - (-0.268_941_43)).abs() < 1e-6 && (x[2] - 1.761_594_2).abs() < 1e-6);
        let mut x = [1.0f32, 2.0, 3.0, 4.0];
        layer_norm(&mut x, 0.0);
        let s = 1.0 / 1.25f32.sqrt();
        assert!((x[0] + 1.5 * s).abs() < 1e-6 && (x[3] - 1.5 * s).abs() < 1e-6);
    }
}

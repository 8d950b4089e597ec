//! A fully connected layer and the kernels that run it, chosen once per process from what
//! the CPU supports (AVX-512, AVX2+FMA(+F16C), portable).

use std::sync::OnceLock;

use super::half::f32_to_f16;

/// Outputs computed together: 64 f32 accumulators per input vector (4 AVX-512 registers).
const TILE: usize = 64;

/// A fully connected layer y = W x + b.
///
/// Weights are packed tile-major: for each tile of 64 outputs, `d_in` rows of 64 weights,
/// contiguous, so a matvec streams memory strictly sequentially (the layers of DAJI-Act do
/// not fit in L2, and strided reads across pages halved the bandwidth). Outputs are padded
/// to a whole tile with zero weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Linear {
    pub d_in: usize,
    pub d_out: usize,
    /// `[tiles][d_in][TILE]`.
    packed: Vec<f32>,
    /// `[tiles · TILE]`, zero-padded.
    b: Vec<f32>,
    /// The same weights as IEEE half, when [`Linear::use_f16`] turned them on: half the
    /// memory traffic; accumulation stays f32.
    half: Option<Vec<u16>>,
}

impl Linear {
    fn tiles(d_out: usize) -> usize {
        d_out.div_ceil(TILE)
    }

    /// From PyTorch layout: `w` is `[d_out][d_in]`.
    pub fn from_torch(w: &[f32], b: &[f32], d_out: usize, d_in: usize) -> Self {
        assert_eq!(w.len(), d_out * d_in);
        assert_eq!(b.len(), d_out);
        let tiles = Self::tiles(d_out);
        let mut packed = vec![0.0; tiles * d_in * TILE];
        for o in 0..d_out {
            let (t, j) = (o / TILE, o % TILE);
            for i in 0..d_in {
                packed[(t * d_in + i) * TILE + j] = w[o * d_in + i];
            }
        }
        let mut bias = vec![0.0; tiles * TILE];
        bias[..d_out].copy_from_slice(b);
        Self {
            d_in,
            d_out,
            packed,
            b: bias,
            half: None,
        }
    }

    /// Runs this layer with half-precision weights (f32 activations and accumulation) where
    /// the CPU has a kernel for it (AVX-512, or AVX2 with F16C); returns whether it does.
    pub fn use_f16(&mut self, on: bool) -> bool {
        if on && kernels().matvec_f16.is_some() {
            self.half = Some(self.packed.iter().map(|&v| f32_to_f16(v)).collect());
            true
        } else {
            self.half = None;
            false
        }
    }

    pub fn is_f16(&self) -> bool {
        self.half.is_some()
    }

    /// Reads one value per cache line of the weights and biases the kernels use, so the next
    /// forward pass finds them in cache (a node idle for a control period finds its caches
    /// cold otherwise, on a VM most of all). Returns a value that depends on every read.
    pub fn touch(&self) -> f32 {
        let lines = |n: usize, per_line: usize| (0..n).step_by(per_line);
        let mut acc = 0.0f32;
        match &self.half {
            Some(h) => lines(h.len(), 32).for_each(|i| acc += h[i] as f32),
            None => lines(self.packed.len(), 16).for_each(|i| acc += self.packed[i]),
        }
        lines(self.b.len(), 16).for_each(|i| acc += self.b[i]);
        std::hint::black_box(acc)
    }

    /// The weight in PyTorch layout `[d_out][d_in]`.
    pub fn weight_torch(&self) -> Vec<f32> {
        let mut w = vec![0.0; self.d_in * self.d_out];
        for o in 0..self.d_out {
            let (t, j) = (o / TILE, o % TILE);
            for i in 0..self.d_in {
                w[o * self.d_in + i] = self.packed[(t * self.d_in + i) * TILE + j];
            }
        }
        w
    }

    pub fn bias(&self) -> &[f32] {
        &self.b[..self.d_out]
    }

    /// Xavier-uniform weight (bound √(6/(in+out))), zero bias; `gain` 0 gives a zero layer.
    pub fn xavier(d_out: usize, d_in: usize, gain: f64, rng: &mut daji_msgs::Rng) -> Self {
        let bound = gain * (6.0 / (d_in + d_out) as f64).sqrt();
        let w: Vec<f32> = (0..d_in * d_out)
            .map(|_| (rng.symmetric() * bound) as f32)
            .collect();
        Self::from_torch(&w, &vec![0.0; d_out], d_out, d_in)
    }

    /// y = W x + b.
    pub fn forward(&self, x: &[f32], y: &mut [f32]) {
        assert!(x.len() >= self.d_in && y.len() >= self.d_out);
        match (&self.half, kernels().matvec_f16) {
            (Some(h), Some(k)) => k.0(self, h, x, y),
            _ => (kernels().matvec1)(self, x, y),
        }
    }

    /// ya = W xa + b and yb = W xb + b, reading W once.
    pub fn forward2(&self, xa: &[f32], xb: &[f32], ya: &mut [f32], yb: &mut [f32]) {
        assert!(xa.len() >= self.d_in && xb.len() >= self.d_in);
        assert!(ya.len() >= self.d_out && yb.len() >= self.d_out);
        match (&self.half, kernels().matvec_f16) {
            (Some(h), Some(k)) => k.1(self, h, [xa, xb], [ya, yb]),
            _ => (kernels().matvec2)(self, [xa, xb], [ya, yb]),
        }
    }
}

type Matvec1 = fn(&Linear, &[f32], &mut [f32]);
type Matvec2 = fn(&Linear, [&[f32]; 2], [&mut [f32]; 2]);

type MatvecF16 = (
    fn(&Linear, &[u16], &[f32], &mut [f32]),
    fn(&Linear, &[u16], [&[f32]; 2], [&mut [f32]; 2]),
);

struct Kernels {
    name: &'static str,
    matvec1: Matvec1,
    matvec2: Matvec2,
    matvec_f16: Option<MatvecF16>,
}

/// Every kernel set this CPU can run, widest first; the portable one is always last.
fn supported() -> Vec<Kernels> {
    let mut out = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") {
            out.push(Kernels {
                name: "avx512",
                matvec1: |l, x, y| unsafe { x86::mv_avx512::<1>(l, [x], [y]) },
                matvec2: |l, x, y| unsafe { x86::mv_avx512::<2>(l, x, y) },
                matvec_f16: Some((
                    |l, h, x, y| unsafe { x86::mv_avx512_f16::<1>(l, h, [x], [y]) },
                    |l, h, x, y| unsafe { x86::mv_avx512_f16::<2>(l, h, x, y) },
                )),
            });
        }
        if has!("avx2") && has!("fma") && has!("f16c") {
            out.push(Kernels {
                name: "avx2+fma+f16c",
                matvec1: |l, x, y| unsafe { x86::mv_avx2::<1, 8>(l, [x], [y]) },
                matvec2: |l, x, y| unsafe { x86::mv_avx2::<2, 4>(l, x, y) },
                matvec_f16: Some((
                    |l, h, x, y| unsafe { x86::mv_avx2_f16::<1, 8>(l, h, [x], [y]) },
                    |l, h, x, y| unsafe { x86::mv_avx2_f16::<2, 4>(l, h, x, y) },
                )),
            });
        } else if has!("avx2") && has!("fma") {
            out.push(Kernels {
                name: "avx2+fma",
                matvec1: |l, x, y| unsafe { x86::mv_avx2_auto(l, [x], [y]) },
                matvec2: |l, x, y| unsafe { x86::mv_avx2_auto(l, x, y) },
                matvec_f16: None,
            });
        }
    }
    out.push(Kernels {
        name: "portable",
        matvec1: |l, x, y| matvec::<1, false>(l, [x], [y]),
        matvec2: |l, x, y| matvec::<2, false>(l, x, y),
        matvec_f16: None,
    });
    out
}

/// Names of the kernel sets this CPU can run, widest first.
pub fn supported_kernels() -> Vec<&'static str> {
    supported().iter().map(|k| k.name).collect()
}

/// The kernel set in use, picked once: the widest this CPU has, or the one named by
/// `$DAJI_KERNELS` (one of [`supported_kernels`], to compare them on one machine).
fn kernels() -> &'static Kernels {
    static K: OnceLock<Kernels> = OnceLock::new();
    K.get_or_init(|| {
        let mut all = supported();
        if let Ok(want) = std::env::var("DAJI_KERNELS") {
            match all.iter().position(|k| k.name == want) {
                Some(i) => return all.swap_remove(i),
                None => log::warn!(
                    "DAJI_KERNELS={want} is not a kernel set this CPU runs ({}); using {}",
                    supported_kernels().join(", "),
                    all[0].name
                ),
            }
        }
        all.swap_remove(0)
    })
}

/// Which kernel set runs here ("avx512", "avx2+fma+f16c", "avx2+fma" or "portable").
pub fn kernel_name() -> &'static str {
    kernels().name
}

#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA {
        a.mul_add(b, c)
    } else {
        a * b + c
    }
}

/// B vectors through one layer, on the packed layout. `FMA` only where the instruction
/// exists (else `mul_add` is a libm call).
#[inline(always)]
fn matvec<const B: usize, const FMA: bool>(l: &Linear, xs: [&[f32]; B], ys: [&mut [f32]; B]) {
    let d_in = l.d_in;
    for t in 0..Linear::tiles(l.d_out) {
        let mut acc = [[0.0f32; TILE]; B];
        for a in acc.iter_mut() {
            a.copy_from_slice(&l.b[t * TILE..(t + 1) * TILE]);
        }
        let block = &l.packed[t * d_in * TILE..(t + 1) * d_in * TILE];
        for (i, row) in block.chunks_exact(TILE).enumerate() {
            for b in 0..B {
                let xv = xs[b][i];
                for j in 0..TILE {
                    acc[b][j] = madd::<FMA>(xv, row[j], acc[b][j]);
                }
            }
        }
        let o0 = t * TILE;
        let n = TILE.min(l.d_out - o0);
        for b in 0..B {
            ys[b][o0..o0 + n].copy_from_slice(&acc[b][..n]);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{matvec, Linear, TILE};
    use std::arch::x86_64::*;

    /// f32 weights.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn mv_avx512<const B: usize>(l: &Linear, xs: [&[f32]; B], ys: [&mut [f32]; B]) {
        kernel::<B, false>(l, l.packed.as_ptr() as *const u8, xs, ys)
    }

    /// Half-precision weights, converted to f32 on the fly.
    #[target_feature(enable = "avx512f")]
    pub unsafe fn mv_avx512_f16<const B: usize>(
        l: &Linear,
        half: &[u16],
        xs: [&[f32]; B],
        ys: [&mut [f32]; B],
    ) {
        kernel::<B, true>(l, half.as_ptr() as *const u8, xs, ys)
    }

    /// 4 zmm accumulators per vector (B = 2 gives 8 independent FMA chains); `weights` is
    /// the packed layout in f32, or in f16 when `HALF`.
    #[target_feature(enable = "avx512f")]
    unsafe fn kernel<const B: usize, const HALF: bool>(
        l: &Linear,
        weights: *const u8,
        xs: [&[f32]; B],
        ys: [&mut [f32]; B],
    ) {
        let d_in = l.d_in;
        for t in 0..Linear::tiles(l.d_out) {
            let bp = l.b.as_ptr().add(t * TILE);
            let mut acc = [[_mm512_setzero_ps(); 4]; B];
            for a in acc.iter_mut() {
                for (k, r) in a.iter_mut().enumerate() {
                    *r = _mm512_loadu_ps(bp.add(16 * k));
                }
            }
            // Element offset of the tile's first row.
            let mut off = t * d_in * TILE;
            for i in 0..d_in {
                let r = if HALF {
                    let w = (weights as *const u16).add(off);
                    [0, 16, 32, 48]
                        .map(|k| _mm512_cvtph_ps(_mm256_loadu_si256(w.add(k) as *const __m256i)))
                } else {
                    let w = (weights as *const f32).add(off);
                    [0, 16, 32, 48].map(|k| _mm512_loadu_ps(w.add(k)))
                };
                for b in 0..B {
                    let xv = _mm512_set1_ps(*xs[b].get_unchecked(i));
                    for k in 0..4 {
                        acc[b][k] = _mm512_fmadd_ps(xv, r[k], acc[b][k]);
                    }
                }
                off += TILE;
            }
            let o0 = t * TILE;
            let n = TILE.min(l.d_out - o0);
            for b in 0..B {
                let mut tmp = [0.0f32; TILE];
                for (k, r) in acc[b].iter().enumerate() {
                    _mm512_storeu_ps(tmp.as_mut_ptr().add(16 * k), *r);
                }
                ys[b][o0..o0 + n].copy_from_slice(&tmp[..n]);
            }
        }
    }

    /// AVX2 without F16C (rare): the compiler's vectorisation of the portable loop.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn mv_avx2_auto<const B: usize>(l: &Linear, xs: [&[f32]; B], ys: [&mut [f32]; B]) {
        matvec::<B, true>(l, xs, ys)
    }

    /// f32 weights on AVX2 + FMA.
    #[target_feature(enable = "avx2,fma,f16c")]
    pub unsafe fn mv_avx2<const B: usize, const N: usize>(
        l: &Linear,
        xs: [&[f32]; B],
        ys: [&mut [f32]; B],
    ) {
        kernel_avx2::<B, N, false>(l, l.packed.as_ptr() as *const u8, xs, ys)
    }

    /// Half-precision weights on AVX2 + FMA, widened by F16C's `vcvtph2ps` (x86-64-v3).
    #[target_feature(enable = "avx2,fma,f16c")]
    pub unsafe fn mv_avx2_f16<const B: usize, const N: usize>(
        l: &Linear,
        half: &[u16],
        xs: [&[f32]; B],
        ys: [&mut [f32]; B],
    ) {
        kernel_avx2::<B, N, true>(l, half.as_ptr() as *const u8, xs, ys)
    }

    /// A 64-output tile in `8 / N` passes of `N` ymm accumulators per vector; B·N ≤ 8
    /// accumulators fit the 16 ymm registers with the weights and broadcasts. Each output
    /// sums its inputs in the same order whatever N is, so N changes speed only. One vector
    /// needs N = 8: an FMA's result is an input of the next one on that accumulator 4 cycles
    /// later, and with 4 chains the loop waits on them. On a Zen 3 EPYC (AVX2 only), f16
    /// weights of a 2 MB layer: 26 G multiply-adds/s at N = 8 against 18 at N = 4 (one
    /// `vcvtph2ps` per 8 weights, about one per cycle, is then the limit).
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn kernel_avx2<const B: usize, const N: usize, const HALF: bool>(
        l: &Linear,
        weights: *const u8,
        xs: [&[f32]; B],
        ys: [&mut [f32]; B],
    ) {
        let d_in = l.d_in;
        let width = 8 * N;
        for t in 0..Linear::tiles(l.d_out) {
            let mut tmp = [[0.0f32; TILE]; B];
            for pass in 0..TILE / width {
                let col = pass * width;
                let bp = l.b.as_ptr().add(t * TILE + col);
                let mut acc = [[_mm256_setzero_ps(); N]; B];
                for a in acc.iter_mut() {
                    for (k, r) in a.iter_mut().enumerate() {
                        *r = _mm256_loadu_ps(bp.add(8 * k));
                    }
                }
                let mut off = t * d_in * TILE + col;
                for i in 0..d_in {
                    let mut r = [_mm256_setzero_ps(); N];
                    for (k, rk) in r.iter_mut().enumerate() {
                        *rk = if HALF {
                            let w = (weights as *const u16).add(off + 8 * k);
                            _mm256_cvtph_ps(_mm_loadu_si128(w as *const __m128i))
                        } else {
                            _mm256_loadu_ps((weights as *const f32).add(off + 8 * k))
                        };
                    }
                    for b in 0..B {
                        let xv = _mm256_set1_ps(*xs[b].get_unchecked(i));
                        for k in 0..N {
                            acc[b][k] = _mm256_fmadd_ps(xv, r[k], acc[b][k]);
                        }
                    }
                    off += TILE;
                }
                for b in 0..B {
                    for (k, r) in acc[b].iter().enumerate() {
                        _mm256_storeu_ps(tmp[b].as_mut_ptr().add(col + 8 * k), *r);
                    }
                }
            }
            let o0 = t * TILE;
            let n = TILE.min(l.d_out - o0);
            for b in 0..B {
                ys[b][o0..o0 + n].copy_from_slice(&tmp[b][..n]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::half::f16_to_f32;

    fn naive(w: &[f32], b: &[f32], x: &[f32], d_out: usize, d_in: usize) -> Vec<f32> {
        (0..d_out)
            .map(|o| b[o] + (0..d_in).map(|i| w[o * d_in + i] * x[i]).sum::<f32>())
            .collect()
    }

    /// Each kernel set on layer `l` (weights `w` as f32, or rounded to f16 when `half`).
    fn check_kernel(k: &Kernels, w: &[f32], b: &[f32], d_out: usize, d_in: usize, seed: u64) {
        let mut rng = daji_msgs::Rng::new(seed);
        let xa: Vec<f32> = (0..d_in).map(|_| rng.symmetric() as f32).collect();
        let xb: Vec<f32> = (0..d_in).map(|_| rng.symmetric() as f32).collect();
        let l = Linear::from_torch(w, b, d_out, d_in);
        let half: Vec<u16> = l.packed.iter().map(|&v| f32_to_f16(v)).collect();
        let wr: Vec<f32> = w.iter().map(|&v| f16_to_f32(f32_to_f16(v))).collect();
        let mut precisions = vec![(false, w.to_vec())];
        if k.matvec_f16.is_some() {
            precisions.push((true, wr));
        }
        for (is_half, weights) in precisions {
            let (want_a, want_b) = (
                naive(&weights, b, &xa, d_out, d_in),
                naive(&weights, b, &xb, d_out, d_in),
            );
            let (mut y1, mut ya, mut yb) = (vec![0.0; d_out], vec![0.0; d_out], vec![0.0; d_out]);
            match (is_half, k.matvec_f16) {
                (true, Some(f)) => {
                    f.0(&l, &half, &xa, &mut y1);
                    f.1(&l, &half, [&xa, &xb], [&mut ya, &mut yb]);
                }
                _ => {
                    (k.matvec1)(&l, &xa, &mut y1);
                    (k.matvec2)(&l, [&xa, &xb], [&mut ya, &mut yb]);
                }
            }
            for o in 0..d_out {
                let tol = 1e-4 * (1.0 + want_a[o].abs().max(want_b[o].abs()));
                let what = format!("{} f16={is_half} {d_out}x{d_in} [{o}]", k.name);
                assert!(
                    (y1[o] - want_a[o]).abs() < tol,
                    "{what}: {} vs {}",
                    y1[o],
                    want_a[o]
                );
                assert!((ya[o] - want_a[o]).abs() < tol, "{what} (pair a)");
                assert!((yb[o] - want_b[o]).abs() < tol, "{what} (pair b)");
            }
        }
    }

    #[test]
    fn every_kernel_this_cpu_runs_matches_a_naive_matvec_in_f32_and_f16() {
        let all = supported();
        assert_eq!(all.last().map(|k| k.name), Some("portable"));
        assert_eq!(
            supported_kernels()[0],
            kernel_name(),
            "the widest set is the default"
        );
        let mut rng = daji_msgs::Rng::new(3);
        for (d_out, d_in) in [
            (29, 256),
            (256, 29),
            (768, 256),
            (130, 7),
            (64, 1),
            (130, 77),
        ] {
            let w: Vec<f32> = (0..d_out * d_in).map(|_| rng.symmetric() as f32).collect();
            let b: Vec<f32> = (0..d_out).map(|_| rng.symmetric() as f32).collect();
            assert_eq!(Linear::from_torch(&w, &b, d_out, d_in).weight_torch(), w);
            for k in &all {
                check_kernel(k, &w, &b, d_out, d_in, d_in as u64);
            }
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("f16c") {
            assert!(
                all.iter().filter(|k| k.matvec_f16.is_some()).count() >= 1,
                "a CPU with F16C has a half-precision kernel"
            );
        }
    }

    #[test]
    fn half_precision_conversion_and_the_default_layer_path() {
        for (v, h) in [
            (1.0f32, 0x3c00u16),
            (-2.0, 0xc000),
            (65504.0, 0x7bff),
            (1e6, 0x7c00),
            (6.0e-8, 0x0001),
            (0.1, 0x2e66),
            (0.0, 0),
        ] {
            assert_eq!(f32_to_f16(v), h, "{v}");
        }
        let mut rng = daji_msgs::Rng::new(9);
        for _ in 0..10_000 {
            let v = rng.symmetric() as f32 * 4.0;
            let r = f16_to_f32(f32_to_f16(v));
            assert!((r - v).abs() <= v.abs() * 4.9e-4 + 1e-7, "{v} → {r}");
        }
        let (d_out, d_in) = (130, 77);
        let w: Vec<f32> = (0..d_out * d_in).map(|_| rng.symmetric() as f32).collect();
        let b: Vec<f32> = (0..d_out).map(|_| rng.symmetric() as f32).collect();
        let x: Vec<f32> = (0..d_in).map(|_| rng.symmetric() as f32).collect();
        let mut l = Linear::from_torch(&w, &b, d_out, d_in);
        let half = l.use_f16(true);
        assert_eq!(half, kernels().matvec_f16.is_some());
        assert_eq!(l.is_f16(), half);
        let wr: Vec<f32> = if half {
            w.iter().map(|&v| f16_to_f32(f32_to_f16(v))).collect()
        } else {
            w.clone()
        };
        let want = naive(&wr, &b, &x, d_out, d_in);
        let (mut y, mut y1, mut y2) = (vec![0.0; d_out], vec![0.0; d_out], vec![0.0; d_out]);
        l.forward(&x, &mut y);
        l.forward2(&x, &x, &mut y1, &mut y2);
        for o in 0..d_out {
            assert!((y[o] - want[o]).abs() < 1e-4 && (y2[o] - want[o]).abs() < 1e-4);
        }
        assert!(!l.use_f16(false) && !l.is_f16());
    }
}

//! The DDPM cosine noise schedule and the deterministic DDIM reverse step of DAJI-Act (paper
//! Appendix "Cosine Noise Schedule", "DDIM Reverse Step"), shared by deployment and training.
//!
//! ᾱ_τ = f(τ)/f(0), f(τ) = cos²(((τ/T) + 0.008)/1.008 · π/2), T = 50. Sampling with `n` steps
//! visits τ = T, T·(n−1)/n, …, T/n (rounded) and ends at τ = 0 (ᾱ = 1), where the sample is
//! the last x̂₀. For DAJI-Act's 2 steps: τ = 50 → 25 → 0.

/// ᾱ for τ = 0..=T.
#[derive(Debug, Clone)]
pub struct CosineSchedule {
    alpha_bar: Vec<f64>,
}

impl CosineSchedule {
    pub fn new(t_max: usize) -> Self {
        assert!(t_max > 0);
        let f = |tau: f64| {
            let c = ((tau / t_max as f64 + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos();
            c * c
        };
        let f0 = f(0.0);
        Self {
            alpha_bar: (0..=t_max).map(|t| f(t as f64) / f0).collect(),
        }
    }

    pub fn t_max(&self) -> usize {
        self.alpha_bar.len() - 1
    }

    pub fn alpha_bar(&self, tau: usize) -> f64 {
        self.alpha_bar[tau]
    }

    /// The timesteps an `n`-step sampler visits, from T down (the final target τ = 0 excluded).
    pub fn sampling_steps(&self, n: usize) -> Vec<usize> {
        assert!(n > 0 && n <= self.t_max());
        let t = self.t_max();
        (0..n)
            .map(|k| ((t * (n - k)) as f64 / n as f64).round() as usize)
            .collect()
    }
}

/// One deterministic DDIM step (η = 0) from τ (ᾱ = `ab`) to τ' (ᾱ = `ab_next`) given the
/// predicted clean sample x̂₀: ε̂ = (x_τ − √ᾱ x̂₀)/√(1−ᾱ), x_τ' = √ᾱ' x̂₀ + √(1−ᾱ') ε̂.
pub fn ddim_step(x_tau: &[f32], x0_hat: &[f32], ab: f64, ab_next: f64, out: &mut [f32]) {
    let (sa, s1a) = (ab.sqrt(), (1.0 - ab).max(0.0).sqrt());
    let (sn, s1n) = (ab_next.sqrt(), (1.0 - ab_next).max(0.0).sqrt());
    for ((o, &x), &x0) in out.iter_mut().zip(x_tau).zip(x0_hat) {
        let eps = if s1a > 0.0 {
            (x as f64 - sa * x0 as f64) / s1a
        } else {
            0.0
        };
        *o = (sn * x0 as f64 + s1n * eps) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cosine_schedule_values() {
        let s = CosineSchedule::new(50);
        assert_eq!(s.alpha_bar(0), 1.0);
        assert!(
            s.alpha_bar(50) < 1e-30,
            "ᾱ_T is (numerically) zero: {}",
            s.alpha_bar(50)
        );
        assert!(
            (1..=50).all(|t| s.alpha_bar(t) < s.alpha_bar(t - 1)),
            "monotone"
        );
        // τ = 25: cos²((0.5 + 0.008)/1.008 · π/2) / cos²(0.008/1.008 · π/2), by hand.
        let f = |x: f64| (x * std::f64::consts::FRAC_PI_2).cos().powi(2);
        let expected = f(0.508 / 1.008) / f(0.008 / 1.008);
        assert!((s.alpha_bar(25) - expected).abs() < 1e-15);
        assert!(
            (s.alpha_bar(25) - 0.4937).abs() < 1e-3,
            "{}",
            s.alpha_bar(25)
        );
        assert_eq!(s.sampling_steps(2), vec![50, 25]);
        assert_eq!(s.sampling_steps(4), vec![50, 38, 25, 13]);
    }

    #[test]
    fn ddim_step_recovers_the_forward_process() {
        let s = CosineSchedule::new(50);
        let x0 = [0.3f32, -1.2, 2.0];
        let eps = [0.5f32, 0.1, -0.7];
        let ab = s.alpha_bar(25);
        let x_tau: Vec<f32> = x0
            .iter()
            .zip(&eps)
            .map(|(a, e)| (ab.sqrt() * *a as f64 + (1.0 - ab).sqrt() * *e as f64) as f32)
            .collect();
        // With the true x̂₀, stepping to ᾱ' keeps the same noise: x_τ' = √ᾱ' x₀ + √(1−ᾱ') ε.
        let ab2 = s.alpha_bar(10);
        let mut out = [0.0f32; 3];
        ddim_step(&x_tau, &x0, ab, ab2, &mut out);
        for i in 0..3 {
            let want = ab2.sqrt() * x0[i] as f64 + (1.0 - ab2).sqrt() * eps[i] as f64;
            assert!((out[i] as f64 - want).abs() < 1e-6);
        }
        // Stepping to τ' = 0 (ᾱ = 1) returns x̂₀ itself.
        ddim_step(&x_tau, &x0, ab, 1.0, &mut out);
        assert_eq!(out, x0);
    }
}

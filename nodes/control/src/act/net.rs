//! The DAJI-Act network (paper Sec. 3.2, Appendix B "DAJI-Act"), one implementation for
//! deployment, evaluation, training and golden-vector tests.
//!
//! - E_prop: 812 → [128, 128] ELU → feature (128).
//! - E_ref (training only): d_ref → [128, 128] ELU → Linear → (μ, log σ²) ∈ R^{2·d_z}.
//! - Denoiser D(x_τ, τ, c), c = [E_prop(o); z] (192), x̂₀-parameterised:
//!   `emb = t_mlp(sinusoid(τ)) + c_proj(c)`, `s = SiLU(emb)`, `h = x_in(x_τ)`;
//!   4 blocks: `(shift, scale, gate) = mod_i(s)`, `h += gate ⊙ fc2(SiLU(fc1(LN(h)(1+scale)+shift)))`;
//!   final: `(shift, scale) = final_mod(s)`, `x̂₀ = out(LN(h)(1+scale)+shift)`.
//!   sinusoid(τ) = [cos(τ fₖ), sin(τ fₖ)], fₖ = 10000^(−k/half) (DiT's timestep embedding).
//! - Sampling: deterministic DDIM (η = 0) over [`CosineSchedule::sampling_steps`].
//!
//! Tensor names (PyTorch layout) are listed by [`ActNet::tensor_names`]; the numpy reference
//! in `nodes/reference/daji_act_ref.py` implements the same formulas independently.
//!
//! Speed: the time embeddings of the sampling steps depend only on the weights (computed at
//! load), c_proj(c) is shared by both steps, and the modulations of all blocks and both steps
//! are one fused layer applied to two vectors (the weights are read once per tick).

use serde::{Deserialize, Serialize};

use crate::ddim::{ddim_step, CosineSchedule};
use crate::nn::{elu, layer_norm, silu, Linear, TensorWriter, Tensors, WeightsError};

/// Architecture sizes, from the model manifest. Defaults are the paper preset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActArch {
    pub d_prop: usize,
    pub d_ref: usize,
    pub d_z: usize,
    pub d_act: usize,
    pub prop_hidden: Vec<usize>,
    pub ref_hidden: Vec<usize>,
    pub width: usize,
    pub blocks: usize,
    /// Size of the sinusoidal timestep features.
    pub time_dim: usize,
    /// DDPM steps T of the cosine schedule.
    pub diffusion_steps: usize,
    /// DDIM sampling steps at inference.
    pub sampling_steps: usize,
    pub ln_eps: f32,
}

impl Default for ActArch {
    fn default() -> Self {
        Self {
            d_prop: 812,
            d_ref: 778,
            d_z: 64,
            d_act: 29,
            prop_hidden: vec![128, 128],
            ref_hidden: vec![128, 128],
            width: 256,
            blocks: 4,
            time_dim: 256,
            diffusion_steps: 50,
            sampling_steps: 2,
            ln_eps: 1e-6,
        }
    }
}

impl ActArch {
    /// Size of E_prop's feature.
    pub fn d_feat(&self) -> usize {
        *self.prop_hidden.last().unwrap_or(&self.d_prop)
    }
    /// Size of the control context c = [E_prop(o); z] (192 in the paper).
    pub fn d_cond(&self) -> usize {
        self.d_feat() + self.d_z
    }
    /// Per-block modulation width (shift, scale, gate).
    fn d_mod(&self) -> usize {
        3 * self.width * self.blocks + 2 * self.width
    }

    pub fn check(&self) -> Result<(), String> {
        let pos = [
            ("d_prop", self.d_prop),
            ("d_ref", self.d_ref),
            ("d_z", self.d_z),
            ("d_act", self.d_act),
            ("width", self.width),
            ("blocks", self.blocks),
            ("time_dim", self.time_dim),
            ("diffusion_steps", self.diffusion_steps),
            ("sampling_steps", self.sampling_steps),
        ];
        if let Some((k, _)) = pos.iter().find(|(_, v)| *v == 0) {
            return Err(format!("arch.{k} must be positive"));
        }
        if self.prop_hidden.is_empty() || self.ref_hidden.is_empty() {
            return Err("arch.prop_hidden and arch.ref_hidden need at least one layer".into());
        }
        if self
            .prop_hidden
            .iter()
            .chain(&self.ref_hidden)
            .any(|&h| h == 0)
        {
            return Err("arch hidden sizes must be positive".into());
        }
        if !self.time_dim.is_multiple_of(2) {
            return Err(format!(
                "arch.time_dim must be even, found {}",
                self.time_dim
            ));
        }
        if self.sampling_steps > self.diffusion_steps {
            return Err(format!(
                "arch.sampling_steps ({}) exceeds arch.diffusion_steps ({})",
                self.sampling_steps, self.diffusion_steps
            ));
        }
        if !(self.ln_eps.is_finite() && self.ln_eps > 0.0) {
            return Err(format!("arch.ln_eps must be > 0, found {}", self.ln_eps));
        }
        Ok(())
    }
}

/// An MLP with ELU after every layer (E_prop, and E_ref's trunk).
#[derive(Debug, Clone)]
struct EluMlp {
    layers: Vec<Linear>,
}

impl EluMlp {
    fn forward(&self, x: &[f32], bufs: &mut [Vec<f32>; 2]) -> usize {
        let mut cur = 0;
        for (k, l) in self.layers.iter().enumerate() {
            let (a, b) = bufs.split_at_mut(1);
            let (src, dst): (&[f32], &mut Vec<f32>) = if k == 0 {
                (x, &mut a[0])
            } else if cur == 0 {
                (&a[0], &mut b[0])
            } else {
                (&b[0], &mut a[0])
            };
            l.forward(src, dst);
            elu(&mut dst[..l.d_out]);
            cur = if k == 0 { 0 } else { 1 - cur };
        }
        cur
    }
}

/// Reusable buffers, so a control tick never allocates.
#[derive(Debug, Clone)]
struct Scratch {
    normed: Vec<f32>,
    mlp: [Vec<f32>; 2],
    cond: Vec<f32>,
    cproj: Vec<f32>,
    emb: [Vec<f32>; 2],
    modv: [Vec<f32>; 2],
    h: Vec<f32>,
    n: Vec<f32>,
    u: Vec<f32>,
    v: Vec<f32>,
    x: Vec<f32>,
    xn: Vec<f32>,
    x0: Vec<f32>,
}

/// DAJI-Act's weights and the precomputed parts of sampling.
#[derive(Debug, Clone)]
pub struct ActNet {
    pub arch: ActArch,
    e_prop: EluMlp,
    e_ref: EluMlp,
    e_ref_head: Linear,
    x_in: Linear,
    t_mlp: [Linear; 2],
    c_proj: Linear,
    /// All block modulations then the final one, rows in that order (one fused layer).
    modulation: Linear,
    fc: Vec<[Linear; 2]>,
    out: Linear,
    schedule: CosineSchedule,
    /// τ of each sampling step, and t_mlp(sinusoid(τ)) for it.
    steps: Vec<(usize, Vec<f32>)>,
    /// Optional observation normalisation o' = (o − mean) / std (tensors `obs_norm.mean`,
    /// `obs_norm.std`, shape [d_prop]), applied before E_prop.
    obs_norm: Option<(Vec<f32>, Vec<f32>)>,
    scratch: Scratch,
}

fn mlp_dims(d_in: usize, hidden: &[usize]) -> Vec<(usize, usize)> {
    let mut dims = Vec::new();
    let mut d = d_in;
    for &h in hidden {
        dims.push((h, d));
        d = h;
    }
    dims
}

/// AdaLN: x ← x·(1 + scale) + shift.
fn modulate(x: &mut [f32], scale: &[f32], shift: &[f32]) {
    for ((v, sc), sh) in x.iter_mut().zip(scale).zip(shift) {
        *v = *v * (1.0 + sc) + sh;
    }
}

/// DiT's sinusoidal timestep features: [cos(τ fₖ)…, sin(τ fₖ)…], fₖ = exp(−ln(10⁴)·k/half).
pub fn timestep_features(tau: f64, dim: usize, out: &mut [f32]) {
    let half = dim / 2;
    for k in 0..half {
        let f = (-(10000f64.ln()) * k as f64 / half as f64).exp();
        out[k] = (tau * f).cos() as f32;
        out[half + k] = (tau * f).sin() as f32;
    }
}

impl ActNet {
    /// Every tensor `(name, [out, in])` with its bias `(name, [out])`, in file order.
    pub fn tensor_names(arch: &ActArch) -> Vec<(String, usize, usize)> {
        let mut v = Vec::new();
        for (k, (o, i)) in mlp_dims(arch.d_prop, &arch.prop_hidden)
            .into_iter()
            .enumerate()
        {
            v.push((format!("e_prop.{k}"), o, i));
        }
        for (k, (o, i)) in mlp_dims(arch.d_ref, &arch.ref_hidden)
            .into_iter()
            .enumerate()
        {
            v.push((format!("e_ref.{k}"), o, i));
        }
        let w = arch.width;
        v.push((
            "e_ref.head".into(),
            2 * arch.d_z,
            *arch.ref_hidden.last().unwrap(),
        ));
        v.push(("den.x_in".into(), w, arch.d_act));
        v.push(("den.t_mlp.0".into(), w, arch.time_dim));
        v.push(("den.t_mlp.2".into(), w, w));
        v.push(("den.c_proj".into(), w, arch.d_cond()));
        for b in 0..arch.blocks {
            v.push((format!("den.blocks.{b}.mod"), 3 * w, w));
            v.push((format!("den.blocks.{b}.fc1"), w, w));
            v.push((format!("den.blocks.{b}.fc2"), w, w));
        }
        v.push(("den.final_mod".into(), 2 * w, w));
        v.push(("den.out".into(), arch.d_act, w));
        v
    }

    /// Builds from named layers (any source: a file, or an initialiser).
    fn from_layers(
        arch: ActArch,
        mut get: impl FnMut(&str, usize, usize) -> Result<Linear, WeightsError>,
    ) -> Result<Self, WeightsError> {
        let names = Self::tensor_names(&arch);
        let mut layers = std::collections::HashMap::new();
        for (n, o, i) in &names {
            layers.insert(n.clone(), get(n, *o, *i)?);
        }
        let mut take = |n: &str| layers.remove(n).unwrap();
        let np = arch.prop_hidden.len();
        let nr = arch.ref_hidden.len();
        let e_prop = EluMlp {
            layers: (0..np).map(|k| take(&format!("e_prop.{k}"))).collect(),
        };
        let e_ref = EluMlp {
            layers: (0..nr).map(|k| take(&format!("e_ref.{k}"))).collect(),
        };
        let e_ref_head = take("e_ref.head");
        let x_in = take("den.x_in");
        let t_mlp = [take("den.t_mlp.0"), take("den.t_mlp.2")];
        let c_proj = take("den.c_proj");
        let w = arch.width;
        let mut fused_w = Vec::with_capacity(arch.d_mod() * w);
        let mut fused_b = Vec::with_capacity(arch.d_mod());
        let mut fc = Vec::new();
        for b in 0..arch.blocks {
            let m = take(&format!("den.blocks.{b}.mod"));
            fused_w.extend(m.weight_torch());
            fused_b.extend_from_slice(m.bias());
            fc.push([
                take(&format!("den.blocks.{b}.fc1")),
                take(&format!("den.blocks.{b}.fc2")),
            ]);
        }
        let fm = take("den.final_mod");
        fused_w.extend(fm.weight_torch());
        fused_b.extend_from_slice(fm.bias());
        let modulation = Linear::from_torch(&fused_w, &fused_b, arch.d_mod(), w);
        let out = take("den.out");
        let schedule = CosineSchedule::new(arch.diffusion_steps);
        let big = arch.d_prop.max(arch.d_ref).max(w);
        let scratch = Scratch {
            normed: vec![0.0; arch.d_prop],
            mlp: [vec![0.0; big], vec![0.0; big]],
            cond: vec![0.0; arch.d_cond()],
            cproj: vec![0.0; w],
            emb: [vec![0.0; w], vec![0.0; w]],
            modv: [vec![0.0; arch.d_mod()], vec![0.0; arch.d_mod()]],
            h: vec![0.0; w],
            n: vec![0.0; w],
            u: vec![0.0; w],
            v: vec![0.0; w],
            x: vec![0.0; arch.d_act],
            xn: vec![0.0; arch.d_act],
            x0: vec![0.0; arch.d_act],
        };
        let mut net = Self {
            e_prop,
            e_ref,
            e_ref_head,
            x_in,
            t_mlp,
            c_proj,
            modulation,
            fc,
            out,
            schedule,
            steps: Vec::new(),
            obs_norm: None,
            scratch,
            arch,
        };
        net.steps = net
            .schedule
            .sampling_steps(net.arch.sampling_steps)
            .into_iter()
            .map(|tau| {
                let mut e = vec![0.0; w];
                net.time_embedding(tau as f64, &mut e);
                (tau, e)
            })
            .collect();
        Ok(net)
    }

    /// Loads and shape-checks weights against `arch`; extra tensors are an error too.
    pub fn from_tensors(arch: ActArch, mut t: Tensors) -> Result<Self, WeightsError> {
        let d = arch.d_prop;
        let mut net = Self::from_layers(arch, |n, o, i| t.linear(n, o, i))?;
        if t.has("obs_norm.mean") || t.has("obs_norm.std") {
            let mean = t.take("obs_norm.mean", &[d])?;
            let std = t.take("obs_norm.std", &[d])?;
            net.set_obs_norm(mean, std).map_err(|m| WeightsError {
                file: String::new(),
                message: m,
            })?;
        }
        t.finish()?;
        Ok(net)
    }

    /// Sets the observation normalisation; every std must be > 0.
    pub fn set_obs_norm(&mut self, mean: Vec<f32>, std: Vec<f32>) -> Result<(), String> {
        assert_eq!(mean.len(), self.arch.d_prop);
        assert_eq!(std.len(), self.arch.d_prop);
        if let Some(i) = std.iter().position(|v| *v <= 0.0) {
            return Err(format!("obs_norm.std[{i}] is {}; expected > 0", std[i]));
        }
        self.obs_norm = Some((mean, std));
        Ok(())
    }

    pub fn obs_norm(&self) -> Option<&(Vec<f32>, Vec<f32>)> {
        self.obs_norm.as_ref()
    }

    /// Xavier-uniform weights and zero biases from `seed`. With `zero_final` (the paper's
    /// initialisation) the final modulation and output projection are zero, so x̂₀ = 0.
    pub fn seeded(arch: ActArch, seed: u64, zero_final: bool) -> Self {
        let mut rng = daji_msgs::Rng::new(seed);
        Self::from_layers(arch, |n, o, i| {
            let gain = if zero_final && (n == "den.final_mod" || n == "den.out") {
                0.0
            } else {
                1.0
            };
            Ok(Linear::xavier(o, i, gain, &mut rng))
        })
        .expect("initialiser cannot fail")
    }

    /// All weights, PyTorch layout, for a safetensors file.
    pub fn to_tensors(&self) -> TensorWriter {
        let mut w = TensorWriter::default();
        if let Some((m, sd)) = &self.obs_norm {
            w.add("obs_norm.mean", &[m.len()], m);
            w.add("obs_norm.std", &[sd.len()], sd);
        }
        for (k, l) in self.e_prop.layers.iter().enumerate() {
            w.add_linear(&format!("e_prop.{k}"), l);
        }
        for (k, l) in self.e_ref.layers.iter().enumerate() {
            w.add_linear(&format!("e_ref.{k}"), l);
        }
        w.add_linear("e_ref.head", &self.e_ref_head);
        w.add_linear("den.x_in", &self.x_in);
        w.add_linear("den.t_mlp.0", &self.t_mlp[0]);
        w.add_linear("den.t_mlp.2", &self.t_mlp[1]);
        w.add_linear("den.c_proj", &self.c_proj);
        let wd = self.arch.width;
        let fw = self.modulation.weight_torch();
        let fb = self.modulation.bias();
        let rows = |r0: usize, n: usize| {
            Linear::from_torch(&fw[r0 * wd..(r0 + n) * wd], &fb[r0..r0 + n], n, wd)
        };
        for b in 0..self.arch.blocks {
            w.add_linear(&format!("den.blocks.{b}.mod"), &rows(3 * wd * b, 3 * wd));
            w.add_linear(&format!("den.blocks.{b}.fc1"), &self.fc[b][0]);
            w.add_linear(&format!("den.blocks.{b}.fc2"), &self.fc[b][1]);
        }
        w.add_linear("den.final_mod", &rows(3 * wd * self.arch.blocks, 2 * wd));
        w.add_linear("den.out", &self.out);
        w
    }

    /// Half-precision weights for the deployment path (E_prop and the denoiser; f32
    /// activations and accumulation): half the memory traffic of a tick, at a relative weight
    /// error ≤ 4.9e-4. Returns whether this CPU runs it (AVX-512, or AVX2 + F16C); otherwise stays f32. The
    /// time embeddings of the sampling steps keep their f32 values.
    pub fn use_f16(&mut self, on: bool) -> bool {
        let mut ok = true;
        let layers = self
            .e_prop
            .layers
            .iter_mut()
            .chain([
                &mut self.x_in,
                &mut self.c_proj,
                &mut self.modulation,
                &mut self.out,
            ])
            .chain(self.fc.iter_mut().flatten());
        for l in layers {
            ok &= l.use_f16(on);
        }
        on && ok
    }

    /// Brings the deployment path's weights (E_prop and the denoiser) into cache: see
    /// [`Linear::touch`].
    pub fn touch(&self) -> f32 {
        self.e_prop
            .layers
            .iter()
            .chain([&self.x_in, &self.c_proj, &self.modulation, &self.out])
            .chain(self.fc.iter().flatten())
            .map(Linear::touch)
            .sum()
    }

    pub fn is_f16(&self) -> bool {
        self.modulation.is_f16()
    }

    pub fn schedule(&self) -> &CosineSchedule {
        &self.schedule
    }

    /// t_mlp(sinusoid(τ)) into `out` (width).
    fn time_embedding(&self, tau: f64, out: &mut [f32]) {
        let mut f = vec![0.0; self.arch.time_dim];
        timestep_features(tau, self.arch.time_dim, &mut f);
        let mut h = vec![0.0; self.arch.width];
        self.t_mlp[0].forward(&f, &mut h);
        silu(&mut h);
        self.t_mlp[1].forward(&h, out);
    }

    /// E_prop(obs) into `feat` (d_feat).
    pub fn e_prop(&mut self, obs: &[f32], feat: &mut [f32]) {
        assert_eq!(obs.len(), self.arch.d_prop);
        let i = match &self.obs_norm {
            Some((mean, std)) => {
                let mut o = std::mem::take(&mut self.scratch.normed);
                for (k, v) in o.iter_mut().enumerate() {
                    *v = (obs[k] - mean[k]) / std[k];
                }
                let i = self.e_prop.forward(&o, &mut self.scratch.mlp);
                self.scratch.normed = o;
                i
            }
            None => self.e_prop.forward(obs, &mut self.scratch.mlp),
        };
        let d = self.arch.d_feat();
        feat[..d].copy_from_slice(&self.scratch.mlp[i][..d]);
    }

    /// E_ref(o_ref) → (μ, log σ²), each d_z.
    pub fn e_ref(&mut self, o_ref: &[f32], mu: &mut [f32], logvar: &mut [f32]) {
        assert_eq!(o_ref.len(), self.arch.d_ref);
        let i = self.e_ref.forward(o_ref, &mut self.scratch.mlp);
        let mut out = vec![0.0; 2 * self.arch.d_z];
        self.e_ref_head.forward(&self.scratch.mlp[i], &mut out);
        let d = self.arch.d_z;
        mu[..d].copy_from_slice(&out[..d]);
        logvar[..d].copy_from_slice(&out[d..]);
    }

    /// The denoiser's body given the modulation vector `m` (d_mod): x̂₀ of `x_tau`.
    fn denoise_modulated(&mut self, m_idx: usize, x_tau: &[f32], x0: &mut [f32]) {
        let w = self.arch.width;
        let eps = self.arch.ln_eps;
        let s = &mut self.scratch;
        self.x_in.forward(x_tau, &mut s.h);
        for (b, [fc1, fc2]) in self.fc.iter().enumerate() {
            let m = &s.modv[m_idx][3 * w * b..3 * w * (b + 1)];
            let (shift, rest) = m.split_at(w);
            let (scale, gate) = rest.split_at(w);
            s.n.copy_from_slice(&s.h);
            layer_norm(&mut s.n, eps);
            modulate(&mut s.n, scale, shift);
            fc1.forward(&s.n, &mut s.u);
            silu(&mut s.u);
            fc2.forward(&s.u, &mut s.v);
            for ((h, g), v) in s.h.iter_mut().zip(gate).zip(&s.v) {
                *h += g * v;
            }
        }
        let m = &s.modv[m_idx][3 * w * self.arch.blocks..];
        let (shift, scale) = m.split_at(w);
        s.n.copy_from_slice(&s.h);
        layer_norm(&mut s.n, eps);
        modulate(&mut s.n, scale, shift);
        self.out.forward(&s.n, x0);
    }

    /// One denoiser call D(x_τ, τ, c) → x̂₀ at any τ (training, tests).
    pub fn denoise(&mut self, x_tau: &[f32], tau: f64, cond: &[f32], x0: &mut [f32]) {
        assert_eq!(cond.len(), self.arch.d_cond());
        let mut e = vec![0.0; self.arch.width];
        self.time_embedding(tau, &mut e);
        let s = &mut self.scratch;
        self.c_proj.forward(cond, &mut s.cproj);
        for ((o, a), b) in s.emb[0].iter_mut().zip(&e).zip(&s.cproj) {
            *o = a + b;
        }
        silu(&mut s.emb[0]);
        self.modulation.forward(&s.emb[0], &mut s.modv[0]);
        self.denoise_modulated(0, x_tau, x0);
    }

    /// The full DDIM decode: from noise x_T, conditioned on c = [feat; z], to the action.
    pub fn decode(&mut self, feat: &[f32], z: &[f32], noise: &[f32], action: &mut [f32]) {
        let (df, dz, w) = (self.arch.d_feat(), self.arch.d_z, self.arch.width);
        self.scratch.cond[..df].copy_from_slice(&feat[..df]);
        self.scratch.cond[df..].copy_from_slice(&z[..dz]);
        self.c_proj
            .forward(&self.scratch.cond, &mut self.scratch.cproj);
        self.scratch.x.copy_from_slice(&noise[..self.arch.d_act]);
        let n = self.steps.len();
        let mut k = 0;
        while k < n {
            // Modulations of two consecutive steps at once (they do not depend on x).
            let count = if k + 1 < n { 2 } else { 1 };
            for slot in 0..count {
                let s = &mut self.scratch;
                for j in 0..w {
                    s.emb[slot][j] = self.steps[k + slot].1[j] + s.cproj[j];
                }
                silu(&mut s.emb[slot]);
            }
            let Scratch { emb, modv, .. } = &mut self.scratch;
            if count == 2 {
                let (m0, m1) = modv.split_at_mut(1);
                self.modulation
                    .forward2(&emb[0], &emb[1], &mut m0[0], &mut m1[0]);
            } else {
                self.modulation.forward(&emb[0], &mut modv[0]);
            }
            for slot in 0..count {
                let tau = self.steps[k + slot].0;
                let tau_next = self.steps.get(k + slot + 1).map_or(0, |s| s.0);
                let x = std::mem::take(&mut self.scratch.x);
                let mut x0 = std::mem::take(&mut self.scratch.x0);
                self.denoise_modulated(slot, &x, &mut x0);
                let s = &mut self.scratch;
                ddim_step(
                    &x,
                    &x0,
                    self.schedule.alpha_bar(tau),
                    self.schedule.alpha_bar(tau_next),
                    &mut s.xn,
                );
                s.x = x;
                s.x0 = x0;
                std::mem::swap(&mut s.x, &mut s.xn);
            }
            k += count;
        }
        action[..self.arch.d_act].copy_from_slice(&self.scratch.x);
    }
}

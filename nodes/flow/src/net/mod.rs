//! The DAJI-Flow generator (paper Sec. 3.3, Appendix B "DAJI-Flow"), in candle: the same code
//! runs inference, training and the golden-vector tests.
//!
//! - E_obs: history Z [L ≤ 120, d_z] → Linear(d_z→obs_hidden) → GELU → Linear(→d_text),
//!   plus learned positions (the newest frame always at position 119), then LayerNorm:
//!   H_obs [L, d_text]. Conditioning C = [H_text; H_obs].
//! - DiT head: tokens = [32 learned queries; x_in(X_s) + learned latent positions (15)];
//!   t = t_mlp(sinusoid(1000·s)) (+ text_mlp(pooled H_text) with `text_pool`); per block,
//!   (shift, scale, gate) × 3 = mod(SiLU(t)):
//!   `h += g₁ ⊙ SelfAttn(AdaLN₁(h))`, `h += g₂ ⊙ CrossAttn(AdaLN₂(h), C)`,
//!   `h += g₃ ⊙ MLP(AdaLN₃(h))` (MLP w → 4w → w, GELU), AdaLN(h) = LN(h)(1+scale)+shift
//!   (LN without affine). Final AdaLN on the 15 latent tokens, then the output MLP
//!   (`out_hidden`, GELU) → d_z: the velocity v(X_s, s, C).
//! - Sampling: X ← ε; X ← X + v(X, k/M, C)/M for k = 0..M (M = 4 Euler steps), giving X₀.
//!   The path is X_s = (1 − s)ε + sX₀, so v = X₀ − ε.
//!
//! Cross-attention keys and values depend only on C: [`FlowNet::prepare`] computes them once
//! per chunk (every block's in one matmul) and the 4 Euler steps reuse them. Only the latent
//! tokens reach the output, so the last block drops the queries' rows after its
//! self-attention. GELU is the tanh form (as DiT's MLP).

mod arch;
mod ops;
mod train;

pub use arch::FlowArch;
pub use train::FlowBatch;

use candle_core::{DType, Device, Module, Result, Tensor, D};
use candle_nn::{layer_norm, LayerNorm, LayerNormConfig, Linear, VarBuilder};

use ops::{adaln, gated_add, gelu, silu, softmax};

struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    fn new(width: usize, d_kv: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            q: linear(width, width, vb.pp("q"))?,
            k: linear(d_kv, width, vb.pp("k"))?,
            v: linear(d_kv, width, vb.pp("v"))?,
            o: linear(width, width, vb.pp("o"))?,
            heads,
        })
    }

    /// [N, w] → [heads, N, w/heads].
    fn split(&self, x: &Tensor) -> Result<Tensor> {
        let (n, w) = x.dims2()?;
        x.reshape((n, self.heads, w / self.heads))?
            .transpose(0, 1)?
            .contiguous()
    }

    /// Multi-head attention of the projected queries q [N, w] over prepared (K, V)
    /// [heads, M, dh]: the heads' outputs [N, w], before the output projection `o` (which
    /// the caller runs once over every branch's rows).
    fn mix(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
        let (n, w) = q.dims2()?;
        let dh = w / self.heads;
        let q = (self.split(q)? * (1.0 / (dh as f64).sqrt()))?;
        let att = softmax(&q.matmul(&k.t()?)?)?;
        att.matmul(v)?.transpose(0, 1)?.reshape((n, w))
    }
}

struct Block {
    modulation: Linear,
    self_attn: Attention,
    /// q, k, v of the self-attention as one layer (w → 3w): one matmul instead of three.
    self_qkv: Linear,
    cross_attn: Attention,
    fc1: Linear,
    fc2: Linear,
}

pub struct FlowNet {
    pub arch: FlowArch,
    obs_fc1: Linear,
    obs_fc2: Linear,
    obs_pos: Tensor,
    obs_ln: LayerNorm,
    queries: Tensor,
    lat_pos: Tensor,
    x_in: Linear,
    t_mlp: [Linear; 2],
    /// Pooled-text MLP (`text_pool`).
    text_mlp: Option<[Linear; 2]>,
    blocks: Vec<Block>,
    /// Every block's cross-attention keys and values as one layer (d_text → blocks · 2w, rows
    /// block by block, keys then values): C is projected in one matmul per chunk.
    cross_kv: Linear,
    final_mod: Linear,
    out: Vec<Linear>,
    device: Device,
    /// Per Euler step k (s = k/M): every block's modulation and the final one. They depend
    /// on s only, so they are computed once at load.
    step_mods: Vec<(Vec<Tensor>, Tensor)>,
}

/// Cross-attention keys/values of one conditioning sequence, per block, and (with
/// `text_pool`) the text embedding with its modulations at every Euler step.
pub struct Prepared {
    kv: Vec<(Tensor, Tensor)>,
    text: Option<(Tensor, Vec<Modulations>)>,
}

/// The history's share of C: its cross-attention keys and values per block
/// ([`FlowNet::prepare_history`]).
pub struct PreparedHistory {
    kv: Vec<(Tensor, Tensor)>,
}

/// Every block's modulation vector and the final AdaLN's, at one flow time.
type Modulations = (Vec<Tensor>, Tensor);

/// The mean of H_text over its real tokens (from their sum [B, d] and count [B, 1]), scaled
/// to unit RMS: the pooled text feature of `text_pool`.
fn pooled_text(sum: &Tensor, len: &Tensor) -> Result<Tensor> {
    let mean = sum.broadcast_div(len)?;
    let rms = (mean.sqr()?.mean_keepdim(D::Minus1)? + 1e-12)?.sqrt()?;
    mean.broadcast_div(&rms)
}

/// A frozen layer with its weight held as Wᵀ in contiguous memory (seen through a transposed
/// view, so the layer computes the same x Wᵀ + b): gemm then reads the weight as it lies. The
/// row-major W of the file is repacked by gemm on every call, a fifth of a chunk's time on an
/// AVX2 CPU. Trained layers (whose weights carry gradients) are left as they are.
fn inference_layout(l: Linear) -> Result<Linear> {
    if l.weight().track_op() {
        return Ok(l);
    }
    let w = l.weight().t()?.contiguous()?.t()?;
    Ok(Linear::new(w, l.bias().cloned()))
}

/// Layers on the same input stacked along their outputs, in order: one matmul computes them all.
fn stacked<'a>(layers: impl IntoIterator<Item = &'a Linear>) -> Result<Linear> {
    let (ws, bs): (Vec<Tensor>, Vec<Tensor>) = layers
        .into_iter()
        .map(|l| (l.weight().clone(), l.bias().unwrap().clone()))
        .unzip();
    inference_layout(Linear::new(
        Tensor::cat(&ws, 0)?,
        Some(Tensor::cat(&bs, 0)?),
    ))
}

/// candle's `linear`, in [`inference_layout`].
fn linear(d_in: usize, d_out: usize, vb: VarBuilder) -> Result<Linear> {
    inference_layout(candle_nn::linear(d_in, d_out, vb)?)
}

impl FlowNet {
    /// Every tensor name with its shape, in file order (the manifest's contract).
    pub fn tensor_shapes(a: &FlowArch) -> Vec<(String, Vec<usize>)> {
        let mut v: Vec<(String, Vec<usize>)> = Vec::new();
        let mut lin = |n: &str, o: usize, i: usize| {
            v.push((format!("{n}.weight"), vec![o, i]));
            v.push((format!("{n}.bias"), vec![o]));
        };
        let w = a.width;
        lin("e_obs.fc1", a.obs_hidden, a.d_z);
        lin("e_obs.fc2", a.d_text, a.obs_hidden);
        lin("dit.x_in", w, a.d_z);
        lin("dit.t_mlp.0", w, a.time_dim);
        lin("dit.t_mlp.2", w, w);
        for b in 0..a.blocks {
            let p = format!("dit.blocks.{b}");
            lin(&format!("{p}.mod"), 9 * w, w);
            for (att, kv) in [("self_attn", w), ("cross_attn", a.d_text)] {
                lin(&format!("{p}.{att}.q"), w, w);
                lin(&format!("{p}.{att}.k"), w, kv);
                lin(&format!("{p}.{att}.v"), w, kv);
                lin(&format!("{p}.{att}.o"), w, w);
            }
            lin(&format!("{p}.fc1"), a.mlp_ratio * w, w);
            lin(&format!("{p}.fc2"), w, a.mlp_ratio * w);
        }
        lin("dit.final_mod", 2 * w, w);
        let mut d = w;
        for (k, &h) in a.out_hidden.iter().enumerate() {
            lin(&format!("dit.out.{k}"), h, d);
            d = h;
        }
        lin(&format!("dit.out.{}", a.out_hidden.len()), a.d_z, d);
        v.push(("e_obs.pos".into(), vec![a.max_obs, a.d_text]));
        v.push(("e_obs.ln.weight".into(), vec![a.d_text]));
        v.push(("e_obs.ln.bias".into(), vec![a.d_text]));
        v.push(("dit.queries".into(), vec![a.n_query, w]));
        v.push(("dit.lat_pos".into(), vec![a.chunk_len, w]));
        if a.text_pool {
            // Last, so that older files keep the order (and seeded weights their values).
            let mut lin = |n: &str, o: usize, i: usize| {
                v.push((format!("{n}.weight"), vec![o, i]));
                v.push((format!("{n}.bias"), vec![o]));
            };
            lin("dit.text_mlp.0", w, a.d_text);
            lin("dit.text_mlp.2", w, w);
        }
        v
    }

    pub fn new(arch: FlowArch, vb: VarBuilder) -> Result<Self> {
        let a = &arch;
        let w = a.width;
        let mut blocks = Vec::new();
        for b in 0..a.blocks {
            let p = vb.pp(format!("dit.blocks.{b}"));
            let self_attn = Attention::new(w, w, a.heads, p.pp("self_attn"))?;
            let self_qkv = stacked([&self_attn.q, &self_attn.k, &self_attn.v])?;
            blocks.push(Block {
                modulation: linear(w, 9 * w, p.pp("mod"))?,
                self_attn,
                self_qkv,
                cross_attn: Attention::new(w, a.d_text, a.heads, p.pp("cross_attn"))?,
                fc1: linear(w, a.mlp_ratio * w, p.pp("fc1"))?,
                fc2: linear(a.mlp_ratio * w, w, p.pp("fc2"))?,
            });
        }
        let cross_kv = stacked(
            blocks
                .iter()
                .flat_map(|b| [&b.cross_attn.k, &b.cross_attn.v]),
        )?;
        let mut out = Vec::new();
        let mut d = w;
        for (k, &h) in a.out_hidden.iter().enumerate() {
            out.push(linear(d, h, vb.pp(format!("dit.out.{k}")))?);
            d = h;
        }
        out.push(linear(
            d,
            a.d_z,
            vb.pp(format!("dit.out.{}", a.out_hidden.len())),
        )?);
        let ln_cfg = LayerNormConfig {
            eps: a.ln_eps,
            ..Default::default()
        };
        Ok(Self {
            obs_fc1: linear(a.d_z, a.obs_hidden, vb.pp("e_obs.fc1"))?,
            obs_fc2: linear(a.obs_hidden, a.d_text, vb.pp("e_obs.fc2"))?,
            obs_pos: vb.get((a.max_obs, a.d_text), "e_obs.pos")?,
            obs_ln: layer_norm(a.d_text, ln_cfg, vb.pp("e_obs.ln"))?,
            queries: vb.get((a.n_query, w), "dit.queries")?,
            lat_pos: vb.get((a.chunk_len, w), "dit.lat_pos")?,
            x_in: linear(a.d_z, w, vb.pp("dit.x_in"))?,
            t_mlp: [
                linear(a.time_dim, w, vb.pp("dit.t_mlp.0"))?,
                linear(w, w, vb.pp("dit.t_mlp.2"))?,
            ],
            text_mlp: if a.text_pool {
                Some([
                    linear(a.d_text, w, vb.pp("dit.text_mlp.0"))?,
                    linear(w, w, vb.pp("dit.text_mlp.2"))?,
                ])
            } else {
                None
            },
            blocks,
            cross_kv,
            final_mod: linear(w, 2 * w, vb.pp("dit.final_mod"))?,
            out,
            device: vb.device().clone(),
            step_mods: Vec::new(),
            arch,
        })
        .and_then(|mut net: Self| {
            let m = net.arch.euler_steps;
            net.step_mods = (0..m)
                .map(|k| net.modulations(k as f64 / m as f64, None))
                .collect::<Result<_>>()?;
            Ok(net)
        })
    }

    /// The modulation vectors of every block and of the final AdaLN at flow time s, with the
    /// text embedding `g` [1, w] of `text_pool` added to the time embedding.
    fn modulations(&self, s: f64, g: Option<&Tensor>) -> Result<Modulations> {
        let a = &self.arch;
        // Time features in f64 on the host (angles reach 1000 rad: f32 would lose 1e-4).
        let mut f = vec![0.0f32; a.time_dim];
        daji_control::act::net::timestep_features(a.time_scale * s, a.time_dim, &mut f);
        let feats = Tensor::from_vec(f, (1, a.time_dim), &self.device)?;
        let mut t = self.t_mlp[1].forward(&silu(&self.t_mlp[0].forward(&feats)?)?)?;
        if let Some(g) = g {
            t = (t + g)?;
        }
        let st = silu(&t)?;
        let blocks = self
            .blocks
            .iter()
            .map(|b| b.modulation.forward(&st))
            .collect::<Result<_>>()?;
        Ok((blocks, self.final_mod.forward(&st)?))
    }

    /// Loads weights (safetensors) onto `device`.
    pub fn load(arch: FlowArch, weights: &std::path::Path, device: &Device) -> Result<Self> {
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&[weights], DType::F32, device)? };
        Self::new(arch, vb)
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// E_obs: history [L, d_z] (oldest first, L ≤ max_obs) → H_obs [L, d_text].
    pub fn e_obs(&self, hist: &Tensor) -> Result<Tensor> {
        let (l, _) = hist.dims2()?;
        let l = l.min(self.arch.max_obs);
        let hist = hist.narrow(0, hist.dim(0)? - l, l)?;
        let h = self
            .obs_fc2
            .forward(&gelu(&self.obs_fc1.forward(&hist)?)?)?;
        let pos = self.obs_pos.narrow(0, self.arch.max_obs - l, l)?;
        self.obs_ln.forward(&(h + pos)?)
    }

    /// The text embedding of `text_pool` [B, w] from the token sums of H_text [B, d_text]
    /// and the token counts [B, 1]; None without `text_pool`.
    pub fn text_embedding(&self, sum: &Tensor, len: &Tensor) -> Result<Option<Tensor>> {
        match &self.text_mlp {
            Some([l0, l2]) => {
                let p = pooled_text(sum, len)?;
                Ok(Some(l2.forward(&l0.forward(&p)?.silu()?)?))
            }
            None => Ok(None),
        }
    }

    /// C = [H_text; H_obs], with the cross-attention keys and values of every block.
    pub fn prepare(&self, h_text: &Tensor, hist: Option<&Tensor>) -> Result<Prepared> {
        self.prepare_split(h_text, h_text, hist)
    }

    /// [`Self::prepare`] with the cross-attention on `h_text` and the pooled text of
    /// `text_pool` from `h_pooled` (sentence-only sampling: `h_text` is the null text's).
    pub fn prepare_split(
        &self,
        h_text: &Tensor,
        h_pooled: &Tensor,
        hist: Option<&Tensor>,
    ) -> Result<Prepared> {
        let history = self.prepare_history(hist)?;
        self.prepare_with_history(h_text, h_pooled, history.as_ref())
    }

    /// H_obs of the history and its cross-attention keys and values in every block: the part
    /// of C that both branches of a guided chunk share. None for an empty history.
    pub fn prepare_history(&self, hist: Option<&Tensor>) -> Result<Option<PreparedHistory>> {
        match hist {
            Some(z) if z.dim(0)? > 0 => {
                let kv = self.cross_keys_values(&self.e_obs(z)?)?;
                Ok(Some(PreparedHistory { kv }))
            }
            _ => Ok(None),
        }
    }

    /// The cross-attention keys and values [heads, L, dh] of conditioning rows `c` [L, d_text]
    /// in every block.
    fn cross_keys_values(&self, c: &Tensor) -> Result<Vec<(Tensor, Tensor)>> {
        let w = self.arch.width;
        let kv = self.cross_kv.forward(c)?;
        self.blocks
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let split = |k: usize| b.cross_attn.split(&kv.narrow(1, (2 * i + k) * w, w)?);
                Ok((split(0)?, split(1)?))
            })
            .collect()
    }

    /// [`Self::prepare_split`] on a history prepared once for several texts: the keys and
    /// values of C = [H_text; H_obs] are the text's and the history's, stacked (the
    /// projections act row by row).
    pub fn prepare_with_history(
        &self,
        h_text: &Tensor,
        h_pooled: &Tensor,
        history: Option<&PreparedHistory>,
    ) -> Result<Prepared> {
        let kv = self
            .cross_keys_values(h_text)?
            .into_iter()
            .enumerate()
            .map(|(i, (k, v))| match history {
                Some(h) => {
                    let (hk, hv) = &h.kv[i];
                    Ok((Tensor::cat(&[&k, hk], 1)?, Tensor::cat(&[&v, hv], 1)?))
                }
                None => Ok((k, v)),
            })
            .collect::<Result<_>>()?;
        let n_tok = Tensor::new(&[h_pooled.dim(0)? as f32], &self.device)?;
        let text = match self.text_embedding(&h_pooled.sum_keepdim(0)?, &n_tok)? {
            Some(g) => {
                let m = self.arch.euler_steps;
                let mods = (0..m)
                    .map(|k| self.modulations(k as f64 / m as f64, Some(&g)))
                    .collect::<Result<_>>()?;
                Some((g, mods))
            }
            None => None,
        };
        Ok(Prepared { kv, text })
    }

    /// v(X_s, s, C): x [chunk_len, d_z] → velocity [chunk_len, d_z].
    pub fn velocity(&self, x: &Tensor, s: f64, c: &Prepared) -> Result<Tensor> {
        Ok(self.velocity_branches(x, s, &[c])?.remove(0))
    }

    /// The modulations of conditioning `c` at flow time s: cached for the Euler steps,
    /// computed for any other s.
    fn modulations_for(&self, s: f64, c: &Prepared) -> Result<Modulations> {
        let m_steps = self.arch.euler_steps as f64;
        let (cached, g) = match &c.text {
            Some((g, mods)) => (mods, Some(g)),
            None => (&self.step_mods, None),
        };
        match cached
            .iter()
            .enumerate()
            .find(|(k, _)| *k as f64 / m_steps == s)
        {
            Some((_, m)) => Ok(m.clone()),
            None => self.modulations(s, g),
        }
    }

    /// v(X_s, s, C) for every conditioning in `branches` in one pass: one velocity
    /// [chunk_len, d_z] per branch. The branches' token rows are stacked, so each linear
    /// layer runs once over all of them (classifier-free guidance's two branches cost one
    /// pass of matmuls); AdaLN, gates and attention stay per branch.
    pub fn velocity_branches(
        &self,
        x: &Tensor,
        s: f64,
        branches: &[&Prepared],
    ) -> Result<Vec<Tensor>> {
        let a = &self.arch;
        let (w, eps, nb) = (a.width, a.ln_eps, branches.len());
        let mods = branches
            .iter()
            .map(|c| self.modulations_for(s, c))
            .collect::<Result<Vec<_>>>()?;
        let lat = (self.x_in.forward(x)? + &self.lat_pos)?;
        let h0 = Tensor::cat(&[&self.queries, &lat], 0)?;
        // Rows per branch in h: every token, until the last block drops the queries.
        let mut n = h0.dim(0)?;
        // f on each branch's rows (i·n .. (i+1)·n), the results stacked again.
        let per_branch = |t: &Tensor,
                          n: usize,
                          f: &dyn Fn(&Tensor, usize) -> Result<Tensor>|
         -> Result<Tensor> {
            if nb == 1 {
                return f(t, 0);
            }
            let parts = (0..nb)
                .map(|i| f(&t.narrow(0, i * n, n)?, i))
                .collect::<Result<Vec<_>>>()?;
            Tensor::cat(&parts, 0)
        };
        let mut h = if nb == 1 {
            h0
        } else {
            Tensor::cat(&vec![&h0; nb], 0)?
        };
        let n_blocks = self.blocks.len();
        for (bi, b) in self.blocks.iter().enumerate() {
            let part = |i: usize, k: usize| mods[i].0[bi].narrow(1, k * w, w);
            let norm = |h: &Tensor, k: usize, n: usize| {
                per_branch(h, n, &|r, i| adaln(r, &part(i, k)?, &part(i, k + 1)?, eps))
            };
            let gate = |h: &Tensor, y: &Tensor, k: usize, n: usize| {
                per_branch(h, n, &|r, i| {
                    gated_add(r, &part(i, k)?, &y.narrow(0, i * n, n)?)
                })
            };
            let qkv = b.self_qkv.forward(&norm(&h, 0, n)?)?;
            // Only the latent tokens reach the output: after the last self-attention (whose
            // keys and values still include the queries) the queries' rows are dropped.
            let (first, rows) = if bi + 1 == n_blocks {
                (a.n_query, a.chunk_len)
            } else {
                (0, n)
            };
            let sa = per_branch(&qkv, n, &|r, _| {
                b.self_attn.mix(
                    &r.narrow(0, first, rows)?.narrow(1, 0, w)?,
                    &b.self_attn.split(&r.narrow(1, w, w)?)?,
                    &b.self_attn.split(&r.narrow(1, 2 * w, w)?)?,
                )
            })?;
            if rows != n {
                h = per_branch(&h, n, &|r, _| r.narrow(0, first, rows))?;
                n = rows;
            }
            h = gate(&h, &b.self_attn.o.forward(&sa)?, 2, n)?;
            let q = b.cross_attn.q.forward(&norm(&h, 3, n)?)?;
            let ca = per_branch(&q, n, &|r, i| {
                let (k, v) = &branches[i].kv[bi];
                b.cross_attn.mix(r, k, v)
            })?;
            h = gate(&h, &b.cross_attn.o.forward(&ca)?, 5, n)?;
            let y = b.fc2.forward(&gelu(&b.fc1.forward(&norm(&h, 6, n)?)?)?)?;
            h = gate(&h, &y, 8, n)?;
        }
        // The latent tokens' rows (the last block kept only those).
        let lat = per_branch(&h, n, &|r, i| {
            let m = &mods[i].1;
            let r = r.narrow(0, r.dim(0)? - a.chunk_len, a.chunk_len)?;
            adaln(&r, &m.narrow(1, 0, w)?, &m.narrow(1, w, w)?, eps)
        })?;
        let mut y = lat;
        let last = self.out.len() - 1;
        for (k, l) in self.out.iter().enumerate() {
            y = l.forward(&y)?;
            if k < last {
                y = gelu(&y)?;
            }
        }
        (0..nb)
            .map(|i| y.narrow(0, i * a.chunk_len, a.chunk_len))
            .collect()
    }

    /// A chunk X₀ [chunk_len, d_z] by Euler integration from `noise`.
    pub fn sample(&self, noise: &Tensor, c: &Prepared) -> Result<Tensor> {
        self.sample_guided(noise, c, None)
    }

    /// [`Self::sample`] with classifier-free guidance: `guide` = (C with the null text, w),
    /// v = v(∅) + w·(v(C) − v(∅)) at every Euler step (w = 1 is plain sampling), both
    /// branches in one pass ([`Self::velocity_branches`]).
    pub fn sample_guided(
        &self,
        noise: &Tensor,
        c: &Prepared,
        guide: Option<(&Prepared, f64)>,
    ) -> Result<Tensor> {
        let x = self.sample_guided_unless(noise, c, guide, &|| false)?;
        Ok(x.expect("never stopped"))
    }

    /// [`Self::sample_guided`] that gives up (None) when `stop` says so between Euler steps
    /// (a new instruction replaces the chunk being made).
    pub fn sample_guided_unless(
        &self,
        noise: &Tensor,
        c: &Prepared,
        guide: Option<(&Prepared, f64)>,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<Tensor>> {
        let m = self.arch.euler_steps;
        let mut x = noise.clone();
        for k in 0..m {
            if k > 0 && stop() {
                return Ok(None);
            }
            let s = k as f64 / m as f64;
            let v = match guide {
                Some((u, w)) if w != 1.0 => {
                    let mut v = self.velocity_branches(&x, s, &[c, u])?;
                    let (vu, vc) = (v.remove(1), v.remove(0));
                    ((vc * w)? + (vu * (1.0 - w))?)?
                }
                _ => self.velocity(&x, s, c)?,
            };
            x = (x + (v * (1.0 / m as f64))?)?;
        }
        Ok(Some(x))
    }
}

#[cfg(test)]
mod tests {
    use super::train::gelu_train;
    use super::*;

    /// The batched training path and the fused inference path are one network: same
    /// velocity for the same input, with text and history padding masked out.
    /// A small network with seeded weights (every layer random, outputs non-zero).
    fn tiny_net(seed: u64) -> (FlowArch, FlowNet) {
        tiny_net_with(seed, false)
    }

    fn tiny_net_with(seed: u64, text_pool: bool) -> (FlowArch, FlowNet) {
        let arch = FlowArch {
            text_pool,
            blocks: 2,
            width: 64,
            heads: 4,
            d_text: 48,
            obs_hidden: 32,
            time_dim: 32,
            out_hidden: vec![40],
            ..FlowArch::small()
        };
        let file = std::env::temp_dir().join(format!(
            "daji-flow-{seed}-{text_pool}-{}.st",
            std::process::id()
        ));
        super::super::model::seeded_weights(&arch, seed, true)
            .write(&file)
            .unwrap();
        let net = FlowNet::load(arch.clone(), &file, &Device::Cpu).unwrap();
        std::fs::remove_file(&file).ok();
        (arch, net)
    }

    /// A standard-normal tensor.
    fn randn(rng: &mut daji_msgs::Rng, shape: &[usize]) -> Tensor {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.gaussian() as f32).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    #[test]
    fn batched_training_forward_matches_the_inference_path() {
        batched_matches_inference(false);
    }

    /// The same with the pooled text in the AdaLN conditioning (`text_pool`).
    #[test]
    fn batched_training_forward_matches_the_inference_path_with_pooled_text() {
        batched_matches_inference(true);
    }

    fn batched_matches_inference(text_pool: bool) {
        let (arch, net) = tiny_net_with(3, text_pool);
        let dev = Device::Cpu;
        let mut rng = daji_msgs::Rng::new(5);
        let mut randn = |shape: &[usize]| randn(&mut rng, shape);
        // Two samples: (text tokens, history frames, flow time, tokens of a separate pooled
        // text as token dropout gives it, 0 for none).
        let cases = [(5usize, 37usize, 0.25, 0usize), (3, 0, 0.6, 4)];
        let (l_text, l_obs) = (5, arch.max_obs);
        let mut want = Vec::new();
        let (mut xs, mut texts, mut hists, mut mask) = (vec![], vec![], vec![], vec![]);
        let (mut sums, mut lens) = (vec![], vec![]);
        for &(lt, lh, s, lp) in &cases {
            let x = randn(&[arch.chunk_len, arch.d_z]);
            let text = randn(&[lt, arch.d_text]);
            let hist = randn(&[lh.max(1), arch.d_z]);
            let pooled = if lp > 0 {
                randn(&[lp, arch.d_text])
            } else {
                text.clone()
            };
            let prep = net
                .prepare_split(&text, &pooled, (lh > 0).then_some(&hist))
                .unwrap();
            if lp == 0 {
                let same = net.prepare(&text, (lh > 0).then_some(&hist)).unwrap();
                let d = (net.velocity(&x, s, &same).unwrap() - net.velocity(&x, s, &prep).unwrap())
                    .unwrap();
                assert_eq!(
                    d.abs()
                        .unwrap()
                        .max_all()
                        .unwrap()
                        .to_scalar::<f32>()
                        .unwrap(),
                    0.0
                );
            }
            sums.push(pooled.sum_keepdim(0).unwrap());
            lens.push(pooled.dim(0).unwrap() as f32);
            want.push(net.velocity(&x, s, &prep).unwrap());
            xs.push(x);
            let pad_t = Tensor::zeros((l_text - lt, arch.d_text), DType::F32, &dev).unwrap();
            texts.push(Tensor::cat(&[&text, &pad_t], 0).unwrap());
            let mut h = Tensor::zeros((l_obs - lh, arch.d_z), DType::F32, &dev).unwrap();
            if lh > 0 {
                h = Tensor::cat(&[&h, &hist], 0).unwrap();
            }
            hists.push(h);
            let mut m = vec![0.0f32; l_text + l_obs];
            m[lt..l_text].iter_mut().for_each(|v| *v = -1e9);
            m[l_text..l_text + l_obs - lh]
                .iter_mut()
                .for_each(|v| *v = -1e9);
            mask.extend(m);
        }
        let b = FlowBatch {
            x: Tensor::stack(&xs, 0).unwrap(),
            s: cases.iter().map(|c| c.2).collect(),
            text: Tensor::stack(&texts, 0).unwrap(),
            text_sum: Tensor::cat(&sums, 0).unwrap(),
            text_len: Tensor::from_vec(lens, (2, 1), &dev).unwrap(),
            hist: Tensor::stack(&hists, 0).unwrap(),
            mask: Tensor::from_vec(mask, (2, 1, 1, l_text + l_obs), &dev).unwrap(),
        };
        let got = net.velocity_batch(&b).unwrap();
        for (i, w) in want.iter().enumerate() {
            let g = got.get(i).unwrap();
            let diff = (g - w).unwrap().abs().unwrap().max_all().unwrap();
            let diff = diff.to_scalar::<f32>().unwrap();
            let scale = w
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(scale > 1e-2, "the test network outputs something");
            assert!(diff < 1e-4 * scale.max(1.0), "sample {i}: max |Δv| {diff}");
        }
    }

    /// Guided sampling: w = 1 is plain sampling with the text, w = 0 plain sampling with the
    /// null text, and w = 2 follows 2·v(text) − v(∅) at every Euler step.
    #[test]
    fn guided_sampling_extrapolates_from_the_null_text() {
        let (arch, net) = tiny_net(4);
        let mut rng = daji_msgs::Rng::new(9);
        let mut randn = |shape: &[usize]| randn(&mut rng, shape);
        let hist = randn(&[20, arch.d_z]);
        let c = net.prepare(&randn(&[4, arch.d_text]), Some(&hist)).unwrap();
        let u = net.prepare(&randn(&[2, arch.d_text]), Some(&hist)).unwrap();
        let noise = randn(&[arch.chunk_len, arch.d_z]);
        let max_diff = |a: &Tensor, b: &Tensor| {
            (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let plain = net.sample(&noise, &c).unwrap();
        let w1 = net.sample_guided(&noise, &c, Some((&u, 1.0))).unwrap();
        assert_eq!(max_diff(&plain, &w1), 0.0);
        let w0 = net.sample_guided(&noise, &c, Some((&u, 0.0))).unwrap();
        assert!(max_diff(&w0, &net.sample(&noise, &u).unwrap()) < 1e-5);
        let m = arch.euler_steps;
        let mut x = noise.clone();
        for k in 0..m {
            let s = k as f64 / m as f64;
            let vc = net.velocity(&x, s, &c).unwrap();
            let vu = net.velocity(&x, s, &u).unwrap();
            let v = ((vc * 2.0).unwrap() - vu).unwrap();
            x = (x + (v / m as f64).unwrap()).unwrap();
        }
        let w2 = net.sample_guided(&noise, &c, Some((&u, 2.0))).unwrap();
        assert!(max_diff(&w2, &x) < 1e-4, "{}", max_diff(&w2, &x));
        // The one-pass branches are the two single passes.
        for s in [0.0, 0.25, 0.4] {
            let pair = net.velocity_branches(&noise, s, &[&c, &u]).unwrap();
            let d_c = max_diff(&pair[0], &net.velocity(&noise, s, &c).unwrap());
            let d_u = max_diff(&pair[1], &net.velocity(&noise, s, &u).unwrap());
            assert!(d_c < 1e-5 && d_u < 1e-5, "s = {s}: {d_c} {d_u}");
        }
        assert!(max_diff(&w2, &plain) > 1e-3, "guidance changes the chunk");
    }

    #[test]
    fn fast_gelu_backward_matches_candles_gelu() {
        let dev = Device::Cpu;
        let v: Vec<f32> = (0..200).map(|i| (i as f32 - 100.0) / 20.0).collect();
        let x = candle_core::Var::from_vec(v, 200, &dev).unwrap();
        let g_fast = gelu_train(x.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g_ref = x
            .as_tensor()
            .gelu()
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let a = g_fast.get(x.as_tensor()).unwrap();
        let b = g_ref.get(x.as_tensor()).unwrap();
        let d = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(d < 1e-4, "max |Δ grad| {d}");
    }
}

//! # daji-flow: DAJI-Flow, the low-rate generator (paper Sec. 3.3)
//!
//! Instruction text + executed intent history → the next intent chunk, on the robot clock Act
//! reports: the `flow` node ([`FLOW`], [`FlowGenerator`]), the DiT ([`net`]), model files
//! ([`model`]) and the frozen text encoders ([`text`], [`bert`]). It may run on another host
//! than Act (a GPU box); chunks reach Act over iceoryx2 or ROS 2.
//!
//! May depend on: `daji-msgs`, `daji-runtime`, `daji-control` (intent schedule, kernels,
//! timestep features), candle (inference), tokenizers.

pub mod bert;
pub mod model;
pub mod net;
mod node;
pub mod plan;
pub mod resume;
pub mod scope;
pub mod text;

pub use node::FLOW;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::Tensor;
use daji_msgs::{ExecutedIntent, Instruction, IntentChunk, Message, CHUNK_LEN, LATENT_DIM};
use serde::Deserialize;

use daji_control::intent::{ChunkDue, IntentSource};
use model::FlowModel;
use text::TextEncoder;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowParams {
    /// The model's manifest (or its folder), relative to the graph file.
    pub model: PathBuf,
    /// Generated for until the first instruction arrives.
    #[serde(default = "stand_still")]
    pub default_instruction: String,
    /// Seed of the flow's start noise (drawn per chunk from the seed and the chunk's robot
    /// time, so a lockstep run is reproducible).
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "one")]
    pub lead_chunks: u64,
    #[serde(default = "fifty")]
    pub control_hz: f64,
    /// Classifier-free guidance weight; the model's own (its manifest's `guidance`) if absent.
    #[serde(default)]
    pub guidance: Option<f64>,
    /// Sentence-only sampling: the cross-attention sees the null text's tokens and the
    /// instruction enters through the pooled text alone (models with `text_pool` and a null
    /// text, trained with token dropout).
    #[serde(default)]
    pub sentence_only: bool,
    /// How a new instruction takes over: `immediate` (at the earliest frame Flow can still
    /// reach) or `boundary` (at the next chunk boundary).
    #[serde(default)]
    pub switch: plan::Switch,
    /// An immediate switch fades the new chunk in over this many latents of the plan it
    /// replaces (0: none).
    #[serde(default)]
    pub switch_blend: usize,
    /// Refuse instructions the model does not understand (its `scope.toml`; a model without
    /// one takes every text). false: execute every text as the nearest thing it knows.
    #[serde(default = "yes")]
    pub understanding_check: bool,
}

fn yes() -> bool {
    true
}
fn stand_still() -> String {
    "stand still".into()
}
fn one() -> u64 {
    1
}
fn fifty() -> f64 {
    50.0
}

/// Instruction text as DAJI-Flow accepts it: valid UTF-8, trimmed, non-empty, at most
/// [`daji_msgs::MAX_INSTRUCTION_BYTES`], no control characters except newline and tab.
/// Anything else is refused whole (never cut or repaired) and the current instruction stays.
pub fn accept_instruction(i: &Instruction) -> Result<String, daji_msgs::InstructionError> {
    let t = i.text()?;
    Instruction::new(i.id, t, 0, 0).map(|v| v.text().unwrap_or_default().to_string())
}

/// The generator with its text cache and latent timeline; one per node, also driven in
/// process by benchmarks and tests.
pub struct FlowGenerator {
    pub model: FlowModel,
    pub text: Box<dyn TextEncoder>,
    seed: u64,
    dt_ns: u64,
    instruction: (u64, String, Tensor),
    /// The instruction before any is given (`default_instruction`), encoded.
    default: (String, Tensor),
    /// Guidance weight and H_text of the model's null text (None: unguided sampling).
    guide: Option<(f64, Tensor)>,
    /// H_text of the null text for the cross-attention under sentence-only sampling.
    sentence_only: Option<Tensor>,
    /// Frame index (robot time / dt) → latent; executed latents overwrite planned ones.
    frames: BTreeMap<u64, [f32; LATENT_DIM]>,
    /// The chunk that starts at this frame fades in over these latents of the plan it
    /// replaces ([`Self::blend_next`]).
    blend: Option<(u64, Vec<[f32; LATENT_DIM]>)>,
    /// The understanding check (`scope.toml` beside the model); None: every text is taken.
    pub scope: Option<scope::Scope>,
}

/// What [`FlowGenerator::offer_instruction`] did with a text.
#[derive(Debug, Clone)]
pub struct Offer {
    /// It is the instruction now.
    pub accepted: bool,
    /// Refused, but nearest to stopping: the nearest known stop phrasing is the instruction
    /// now (misheard or not, a "stop" stops the robot; walking on is never the safe guess).
    pub stands_instead: bool,
    /// The understanding check's verdict (None: the model has no check).
    pub judgement: Option<scope::Judgement>,
}

impl FlowGenerator {
    pub fn new(
        model: FlowModel,
        mut text: Box<dyn TextEncoder>,
        default_instruction: &str,
        seed: u64,
        control_hz: f64,
    ) -> anyhow::Result<Self> {
        anyhow::ensure!(
            text.d_text() == model.manifest.arch.d_text,
            "text encoder {} gives {}-d tokens; the model needs {}",
            text.name(),
            text.d_text(),
            model.manifest.arch.d_text
        );
        let h = text.encode(default_instruction)?;
        let mut g = Self {
            model,
            text,
            seed,
            dt_ns: (1e9 / control_hz).round() as u64,
            instruction: (0, default_instruction.to_string(), h.clone()),
            default: (default_instruction.to_string(), h),
            guide: None,
            sentence_only: None,
            frames: BTreeMap::new(),
            blend: None,
            scope: None,
        };
        g.set_guidance(g.model.manifest.guidance)?;
        Ok(g)
    }

    pub fn load(p: &FlowParams, base: &Path) -> anyhow::Result<Self> {
        let model = FlowModel::load(&base.join(&p.model))?;
        let dir = model.file.parent().unwrap_or(Path::new(".")).to_path_buf();
        let text = text::load(&model.manifest.text, &dir)?;
        let scope = if p.understanding_check {
            scope::Scope::load(&dir, &text.name(), model.manifest.arch.d_text)?
        } else {
            None
        };
        let mut g = Self::new(model, text, &p.default_instruction, p.seed, p.control_hz)?;
        g.scope = scope;
        if let Some(w) = p.guidance {
            g.set_guidance(w)?;
        }
        g.set_sentence_only(p.sentence_only)?;
        Ok(g)
    }

    /// Sentence-only sampling on or off (see [`FlowParams::sentence_only`]).
    pub fn set_sentence_only(&mut self, on: bool) -> anyhow::Result<()> {
        self.sentence_only = None;
        if on {
            let m = &self.model.manifest;
            model::check_sentence_only(m)
                .map_err(|e| anyhow::anyhow!("{}: {e}", self.model.file.display()))?;
            let null = m.null_text.clone().unwrap_or_default();
            self.sentence_only = Some(self.text.encode(&null)?);
        }
        Ok(())
    }

    /// Classifier-free guidance weight from now on (1: unguided, one network pass per Euler
    /// step; otherwise two).
    pub fn set_guidance(&mut self, w: f64) -> anyhow::Result<()> {
        let null = self.model.manifest.null_text.clone();
        model::check_guidance(w, null.as_deref())
            .map_err(|e| anyhow::anyhow!("{}: {e}", self.model.file.display()))?;
        self.guide = match null {
            Some(t) if w != 1.0 => Some((w, self.text.encode(&t)?)),
            _ => None,
        };
        Ok(())
    }

    pub fn guidance(&self) -> f64 {
        self.guide.as_ref().map_or(1.0, |g| g.0)
    }

    pub fn dt_ns(&self) -> u64 {
        self.dt_ns
    }

    /// Seed of the start noise from now on (a new evaluation episode).
    pub fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
    }

    pub fn instruction(&self) -> (u64, &str) {
        (self.instruction.0, &self.instruction.1)
    }

    /// Back to the instruction before any was given (a new evaluation episode).
    pub fn reset_instruction(&mut self) {
        self.instruction = (0, self.default.0.clone(), self.default.1.clone());
    }

    /// Encodes `text` and judges it with the understanding check; makes it the instruction
    /// unless the check says it is not understood.
    pub fn offer_instruction(&mut self, id: u64, text: &str) -> anyhow::Result<Offer> {
        let h = self.text.encode(text)?;
        let judgement = match &self.scope {
            Some(s) => Some(s.judge(&scope::pooled(&h)?)),
            None => None,
        };
        let accepted = judgement.as_ref().is_none_or(|j| j.understood());
        let mut stands_instead = false;
        if accepted {
            self.instruction = (id, text.to_string(), h);
        } else if let Some(j) = judgement.as_ref().filter(|j| j.behaviour == scope::STAND) {
            let stop = j.nearest.clone();
            self.set_instruction(id, &stop)?;
            stands_instead = true;
        }
        Ok(Offer {
            accepted,
            stands_instead,
            judgement,
        })
    }

    /// Encodes and caches a new instruction.
    pub fn set_instruction(&mut self, id: u64, text: &str) -> anyhow::Result<()> {
        let h = self.text.encode(text)?;
        self.instruction = (id, text.to_string(), h);
        Ok(())
    }

    /// Records what Act executed (chunk or held latents; nothing for the other sources).
    pub fn observe(&mut self, e: &ExecutedIntent) {
        if matches!(
            IntentSource::from_u32(e.source),
            Some(IntentSource::Chunk | IntentSource::Held)
        ) {
            self.frames.insert(e.robot_time_ns / self.dt_ns, e.latent);
        }
    }

    /// Forgets the timeline (the robot was reset).
    pub fn clear_history(&mut self) {
        self.frames.clear();
        self.blend = None;
    }

    /// Generates the chunk `due` with the current instruction and the history before it.
    pub fn generate(&mut self, due: ChunkDue) -> anyhow::Result<IntentChunk> {
        let c = self.generate_unless(due, &|| false)?;
        Ok(c.expect("never stopped"))
    }

    /// [`Self::generate`] that gives up (None, nothing changed) when `stop` says so between
    /// Euler steps.
    pub fn generate_unless(
        &mut self,
        due: ChunkDue,
        stop: &dyn Fn() -> bool,
    ) -> anyhow::Result<Option<IntentChunk>> {
        let a = &self.model.manifest.arch;
        let first = due.first_frame_ns / self.dt_ns;
        let lo = first.saturating_sub(a.max_obs as u64);
        let hist: Vec<f32> = self
            .frames
            .range(lo..first)
            .flat_map(|(_, z)| z.iter().copied())
            .collect();
        let dev = self.model.net.device().clone();
        let hist_t = (!hist.is_empty())
            .then(|| Tensor::from_vec(hist.clone(), (hist.len() / a.d_z, a.d_z), &dev))
            .transpose()?;
        let net = &self.model.net;
        // The history's part of the conditioning once, for the text and the null text.
        let history = net.prepare_history(hist_t.as_ref())?;
        let text = &self.instruction.2;
        let prep = match &self.sentence_only {
            Some(null) => net.prepare_with_history(null, text, history.as_ref())?,
            None => net.prepare_with_history(text, text, history.as_ref())?,
        };
        let null = match &self.guide {
            Some((w, h)) => Some((net.prepare_with_history(h, h, history.as_ref())?, *w)),
            None => None,
        };
        let mut rng = daji_msgs::Rng::new(self.seed ^ first.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let noise: Vec<f32> = (0..a.chunk_len * a.d_z)
            .map(|_| rng.gaussian() as f32)
            .collect();
        let noise = Tensor::from_vec(noise, (a.chunk_len, a.d_z), &dev)?;
        let Some(x0) =
            net.sample_guided_unless(&noise, &prep, null.as_ref().map(|(u, w)| (u, *w)), stop)?
        else {
            return Ok(None);
        };
        let x0 = x0.to_vec2::<f32>()?;
        let mut c = IntentChunk::zeroed();
        c.chunk_index = due.chunk_index;
        c.first_frame_ns = due.first_frame_ns;
        c.instruction_id = self.instruction.0;
        let blend = match self.blend.take() {
            Some((f, old)) if f == first => old,
            other => {
                self.blend = other;
                Vec::new()
            }
        };
        for (k, row) in x0.iter().enumerate().take(CHUNK_LEN) {
            c.latents[k].copy_from_slice(&row[..LATENT_DIM]);
            if let Some(old) = blend.get(k) {
                let a = (k + 1) as f32 / (blend.len() + 1) as f32;
                for (z, o) in c.latents[k].iter_mut().zip(old) {
                    *z = (1.0 - a) * o + a * *z;
                }
            }
            // Planned until Act reports them executed.
            self.frames.entry(first + k as u64).or_insert(c.latents[k]);
        }
        anyhow::ensure!(c.is_finite(), "generated a non-finite chunk");
        // Keep what a future history can use.
        let keep_from = first.saturating_sub(2 * a.max_obs as u64);
        self.frames = self.frames.split_off(&keep_from);
        Ok(Some(c))
    }

    /// The chunk generated next from `first_frame_ns` fades in over the `frames` planned
    /// latents it replaces: latent k is (1 − a)·planned + a·new with a = (k + 1)/(frames + 1),
    /// so an instruction switch mid-chunk does not jump in latent space. Call before
    /// [`Self::forget_planned_from`].
    pub fn blend_next(&mut self, first_frame_ns: u64, frames: usize) {
        let first = first_frame_ns / self.dt_ns;
        let old: Vec<_> = (first..first + frames as u64)
            .map_while(|k| self.frames.get(&k).copied())
            .collect();
        self.blend = (!old.is_empty()).then_some((first, old));
    }

    /// Drops planned frames from `first` on (a chunk about to be regenerated).
    pub fn forget_planned_from(&mut self, first_frame_ns: u64) {
        let _ = self.frames.split_off(&(first_frame_ns / self.dt_ns));
    }
}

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
pub mod resume;
pub mod text;

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Duration;

use candle_core::Tensor;
use daji_msgs::{
    ExecutedIntent, Instruction, IntentChunk, Message, NodeHealth, CHUNK_LEN, LATENT_DIM,
};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};
use serde::Deserialize;

use daji_control::intent::{ChunkDue, ChunkSchedule, IntentSource};
use daji_runtime::kind::NodeKind;
use model::FlowModel;
use text::TextEncoder;

pub const FLOW: NodeKind = NodeKind {
    name: "flow",
    about: "DAJI-Flow: Instruction + ExecutedIntent → IntentChunk, one chunk ahead of the robot",
    check,
    run,
};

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
    /// Guidance weight and H_text of the model's null text (None: unguided sampling).
    guide: Option<(f64, Tensor)>,
    /// H_text of the null text for the cross-attention under sentence-only sampling.
    sentence_only: Option<Tensor>,
    /// Frame index (robot time / dt) → latent; executed latents overwrite planned ones.
    frames: BTreeMap<u64, [f32; LATENT_DIM]>,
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
            instruction: (0, default_instruction.to_string(), h),
            guide: None,
            sentence_only: None,
            frames: BTreeMap::new(),
        };
        g.set_guidance(g.model.manifest.guidance)?;
        Ok(g)
    }

    pub fn load(p: &FlowParams, base: &Path) -> anyhow::Result<Self> {
        let model = FlowModel::load(&base.join(&p.model))?;
        let dir = model.file.parent().unwrap_or(Path::new(".")).to_path_buf();
        let text = text::load(&model.manifest.text, &dir)?;
        let mut g = Self::new(model, text, &p.default_instruction, p.seed, p.control_hz)?;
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
    }

    /// Generates the chunk `due` with the current instruction and the history before it.
    pub fn generate(&mut self, due: ChunkDue) -> anyhow::Result<IntentChunk> {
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
        let x0 = net
            .sample_guided(&noise, &prep, null.as_ref().map(|(u, w)| (u, *w)))?
            .to_vec2::<f32>()?;
        let mut c = IntentChunk::zeroed();
        c.chunk_index = due.chunk_index;
        c.first_frame_ns = due.first_frame_ns;
        c.instruction_id = self.instruction.0;
        for (k, row) in x0.iter().enumerate().take(CHUNK_LEN) {
            c.latents[k].copy_from_slice(&row[..LATENT_DIM]);
            // Planned until Act reports them executed.
            self.frames.entry(first + k as u64).or_insert(c.latents[k]);
        }
        anyhow::ensure!(c.is_finite(), "generated a non-finite chunk");
        // Keep what a future history can use.
        let keep_from = first.saturating_sub(2 * a.max_obs as u64);
        self.frames = self.frames.split_off(&keep_from);
        Ok(c)
    }

    /// Drops planned frames from `first` on (a chunk about to be regenerated).
    pub fn forget_planned_from(&mut self, first_frame_ns: u64) {
        let _ = self.frames.split_off(&(first_frame_ns / self.dt_ns));
    }
}

fn check(file: &Path, index: usize, params: &toml::Table) -> Result<(), ConfigError> {
    let p: FlowParams = parse_params(file, index, params)?;
    let err = |key: &str, message: String| ConfigError {
        file: file.to_path_buf(),
        key: format!("node[{index}].params.{key}"),
        position: None,
        message,
    };
    if let Err(e) = Instruction::new(0, &p.default_instruction, 0, 0) {
        return Err(err("default_instruction", e.to_string()));
    }
    if !(p.control_hz.is_finite() && p.control_hz > 0.0) {
        return Err(err(
            "control_hz",
            format!("expected > 0, found {}", p.control_hz),
        ));
    }
    let m = FlowModel::load(&daji_runtime::kind::graph_dir(file).join(&p.model))
        .map_err(|e| err("model", e.to_string()))?;
    if let Some(w) = p.guidance {
        model::check_guidance(w, m.manifest.null_text.as_deref())
            .map_err(|e| err("guidance", format!("{e} ({})", m.file.display())))?;
    }
    if p.sentence_only {
        model::check_sentence_only(&m.manifest)
            .map_err(|e| err("sentence_only", format!("{e} ({})", m.file.display())))?;
    }
    Ok(())
}

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: FlowParams = ctx.params()?;
    let mut gen = FlowGenerator::load(&p, daji_runtime::kind::graph_dir(&ctx.graph.file))?;
    if gen.model.manifest.trained {
        log::info!("model {}", gen.model.describe());
    } else {
        log::warn!("model {} — it has not been trained", gen.model.describe());
    }
    log::info!(
        "text encoder {}; default instruction {:?}; guidance {}",
        gen.text.name(),
        p.default_instruction,
        gen.guidance()
    );
    let instructions = ctx
        .transport
        .subscriber::<Instruction>(topics::INSTRUCTION)?;
    let executed = ctx
        .transport
        .subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)?;
    let out = ctx
        .transport
        .publisher::<IntentChunk>(topics::INTENT_CHUNK)?;
    let keeper = resume::InstructionKeeper::new(ctx.graph.name(), &ctx.config.name);
    // Instructions with this id or older are replays (publishers' history) of what was
    // resumed or replaced before this process started.
    let mut resumed_id = 0u64;
    if let Some((id, text)) = keeper.resume(ctx.restarts) {
        match gen.set_instruction(id, &text) {
            Ok(()) => {
                log::warn!("restarted: resuming instruction {id} {text:?}");
                resumed_id = id;
            }
            Err(e) => log::error!("restarted: cannot resume instruction {id}: {e}"),
        }
    }
    ctx.ready();
    let mut schedule = ChunkSchedule::new(gen.dt_ns(), p.lead_chunks);
    // Published chunks that have not started yet (regenerated on an instruction switch).
    let mut unstarted: Vec<ChunkDue> = Vec::new();
    let mut switch_at: Option<u64> = None;
    let mut failure = None;
    // Instructions that a newer one replaced before they were encoded (a flood coalesces),
    // counting those the full queue overwrote (gaps in each publisher's sequence numbers).
    let mut superseded = 0u64;
    let mut last_seq: std::collections::HashMap<daji_runtime::transport::PublisherId, u64> =
        std::collections::HashMap::new();
    let mut superseded_log = daji_runtime::logging::RateLimited::new(Duration::from_secs(1));
    // Chunks published after their first frame was due, and the robot time of the last one.
    let (mut late, mut last_late_ns) = (0u64, None::<u64>);
    // What the health line says now: (late recently, late, superseded); rewritten on change only.
    let mut shown: Option<(bool, u64, u64)> = None;
    let publish = |gen: &mut FlowGenerator,
                   due: ChunkDue,
                   tel: &mut daji_runtime::telemetry::Telemetry|
     -> anyhow::Result<()> {
        let t0 = monotonic_ns();
        let c = gen.generate(due)?;
        out.publish(&c)?;
        tel.record_compute(monotonic_ns() - t0);
        Ok(())
    };
    event_loop(
        &[instructions.listener(), executed.listener()],
        Duration::from_millis(50),
        |_| {
            // Drain the queue first: the newest valid instruction wins and is encoded once, so
            // no number of messages can keep the loop from the chunks the robot needs.
            let mut newest: Option<(u64, String)> = None;
            while let Ok(Some(i)) = instructions.receive() {
                let seq = i.header.seq;
                if let Some(prev) = last_seq.insert(i.publisher(), seq) {
                    superseded += seq.saturating_sub(prev + 1);
                }
                if resumed_id > 0 && i.id <= resumed_id {
                    continue;
                }
                match accept_instruction(&i) {
                    Ok(text) => {
                        superseded += newest.is_some() as u64;
                        newest = Some((i.id, text));
                    }
                    Err(e) => log::error!(
                        "instruction {} rejected: {e}; still generating for {:?}",
                        i.id,
                        gen.instruction().1
                    ),
                }
            }
            if superseded > 0 && superseded_log.allow(monotonic_ns()).is_some() {
                log::warn!("{superseded} instructions superseded by newer ones before they were encoded (the newest wins)");
            }
            if let Some((id, text)) = newest
                .filter(|(id, text)| *id != gen.instruction().0 || *text != gen.instruction().1)
            {
                let t0 = monotonic_ns();
                match gen.set_instruction(id, &text) {
                    Ok(()) => {
                        log::info!(
                            "instruction {id} {text:?} (encoded in {:.1} ms)",
                            (monotonic_ns() - t0) as f64 / 1e6
                        );
                        switch_at = Some(t0);
                        if let Err(e) = keeper.keep(id, &text) {
                            log::warn!("cannot keep the instruction for a restart: {e}");
                        }
                    }
                    Err(e) => log::error!("instruction {id}: cannot encode: {e}"),
                }
            }
            while let Ok(Some(e)) = executed.receive() {
                if schedule.observe(e.robot_time_ns) {
                    log::info!("robot clock went back: new timeline");
                    gen.clear_history();
                    unstarted.clear();
                }
                gen.observe(&e);
            }
            let Some(t) = schedule.now() else {
                return ctx.keep_running();
            };
            unstarted.retain(|d| d.first_frame_ns > t);
            if let Some(at) = switch_at.take() {
                // The new text goes into every chunk that has not started, at once.
                if let Some(first) = unstarted.first().map(|d| d.first_frame_ns) {
                    gen.forget_planned_from(first);
                }
                for d in unstarted.clone() {
                    if let Err(e) = publish(&mut gen, d, &mut ctx.telemetry) {
                        failure = Some(e);
                        return ControlFlow::Break(());
                    }
                }
                if !unstarted.is_empty() {
                    log::info!(
                        "switched: first chunk with the new instruction {:.1} ms after it arrived",
                        (monotonic_ns() - at) as f64 / 1e6
                    );
                } else {
                    switch_at = Some(at);
                }
            }
            while let Some(due) = schedule.due(t) {
                if let Err(e) = publish(&mut gen, due, &mut ctx.telemetry) {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
                if due.first_frame_ns > t {
                    unstarted.push(due);
                } else {
                    late += 1;
                    last_late_ns = Some(t);
                }
                if let Some(at) = switch_at.take() {
                    log::info!(
                        "switched: first chunk with the new instruction {:.1} ms after it arrived",
                        (monotonic_ns() - at) as f64 / 1e6
                    );
                }
            }
            // Degraded while chunks arrive late (within the last second of robot time).
            let recent = last_late_ns.is_some_and(|l| t.saturating_sub(l) < 1_000_000_000);
            let now = (recent, late, superseded);
            if shown != Some(now) {
                shown = Some(now);
                match now {
                    (true, ..) => ctx.telemetry.set_health(
                        NodeHealth::Warn,
                        &format!("{late} chunks published after their first frame was due"),
                    ),
                    (false, _, 1..) => ctx.telemetry.set_health(
                        NodeHealth::Ok,
                        &format!("generating ({superseded} instructions superseded)"),
                    ),
                    _ => ctx.telemetry.set_health(NodeHealth::Ok, "generating"),
                }
            }
            ctx.keep_running()
        },
    )?;
    match failure {
        Some(e) => Err(e),
        None => {
            keeper.forget();
            Ok(())
        }
    }
}

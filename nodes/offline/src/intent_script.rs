//! `intent-script`: a scripted intent stream, the stand-in for DAJI-Flow where a test or
//! benchmark needs latents without a generator. It speaks Flow's protocol exactly: it follows
//! the robot clock in `ExecutedIntent` and keeps `lead_chunks` chunks ahead
//! ([`ChunkSchedule`]), so Act's buffer never runs dry.
//!
//! Patterns: `gaussian` — a seeded AR(1) sequence z_t = ρ z_{t−1} + √(1−ρ²)·σ·ε (smooth,
//! stationary with std σ); `zeros`; `reference` — the ground-truth latents of a distilled
//! DAJI-Act model: E_ref's mean over the composite teacher's reference of `behaviours` (each
//! `segment_s` long, then the last one holds), what Flow is trained to generate. Latent k is
//! for robot time k·dt.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use daji_msgs::{ExecutedIntent, IntentChunk, Message, LATENT_DIM};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Publisher, Subscriber};
use serde::Deserialize;

use daji_control::intent::{ChunkDue, ChunkSchedule};
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::wiring::Port;

pub const INTENT_SCRIPT: NodeKind = node_kind::<ScriptNode>(
    "intent-script",
    "scripted IntentChunk stream on the robot clock (a stand-in for DAJI-Flow)",
);

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    Gaussian,
    Zeros,
    Reference,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptParams {
    #[serde(default = "gaussian")]
    pub pattern: Pattern,
    #[serde(default)]
    pub seed: u64,
    /// AR(1) coefficient ρ per frame, 0 ≤ ρ < 1.
    #[serde(default = "rho")]
    pub smoothing: f64,
    /// Stationary standard deviation σ.
    #[serde(default = "one")]
    pub scale: f64,
    #[serde(default = "lead")]
    pub lead_chunks: u64,
    #[serde(default = "rate")]
    pub control_hz: f64,
    /// Stamped into every chunk.
    #[serde(default)]
    pub instruction_id: u64,
    /// `reference`: the distilled DAJI-Act model whose E_ref encodes the references
    /// (relative to the graph file).
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// `reference`: the walker policy config (its gait clock and default pose).
    #[serde(default = "walker")]
    pub walker: PathBuf,
    /// `reference`: behaviour names (`daji train behaviours`), in order.
    #[serde(default)]
    pub behaviours: Vec<String>,
    #[serde(default = "ten")]
    pub segment_s: f64,
}

fn walker() -> PathBuf {
    "policies/holosoma_g1_walk.toml".into()
}
fn ten() -> f64 {
    10.0
}

/// Ticks of reference latents precomputed (10 min; after it the last one holds).
const REFERENCE_TICKS: usize = 30_000;

/// The `reference` pattern's latents, one per control tick from robot time 0.
pub fn reference_latents(
    p: &ScriptParams,
    base: &Path,
) -> anyhow::Result<Option<Arc<Vec<[f32; LATENT_DIM]>>>> {
    if p.pattern != Pattern::Reference {
        return Ok(None);
    }
    let model = p
        .model
        .as_ref()
        .ok_or_else(|| anyhow::anyhow!("pattern = \"reference\" needs params.model"))?;
    let mut m = daji_control::act::ActModel::load(&base.join(model))?;
    let spec = daji_control::policy::PolicySpec::load(&base.join(&p.walker))?;
    let mut segments = Vec::new();
    for (i, name) in p.behaviours.iter().enumerate() {
        let b = crate::teacher::behaviour(name)
            .ok_or_else(|| anyhow::anyhow!("params.behaviours[{i}]: unknown behaviour {name:?}"))?;
        segments.push((i as f64 * p.segment_s, b));
    }
    anyhow::ensure!(!segments.is_empty(), "params.behaviours is empty");
    let r = crate::teacher::reference_from_spec(
        &spec,
        crate::teacher::Script { segments },
        REFERENCE_TICKS,
    );
    Ok(Some(Arc::new(crate::teacher::encode_reference(
        &mut m, &r,
    )?)))
}

fn gaussian() -> Pattern {
    Pattern::Gaussian
}
fn rho() -> f64 {
    0.9
}
fn one() -> f64 {
    1.0
}
fn lead() -> u64 {
    1
}
fn rate() -> f64 {
    50.0
}

fn check(p: &ScriptParams, base: &Path) -> Result<(), ParamError> {
    let bad = |k: &str, m: String| ParamError::new(k, m);
    if !(0.0..1.0).contains(&p.smoothing) {
        return Err(bad(
            "smoothing",
            format!("expected 0 ≤ ρ < 1, found {}", p.smoothing),
        ));
    }
    if !(p.scale.is_finite() && p.scale >= 0.0) {
        return Err(bad("scale", format!("expected ≥ 0, found {}", p.scale)));
    }
    if !(p.control_hz.is_finite() && p.control_hz > 0.0) {
        return Err(bad(
            "control_hz",
            format!("expected > 0, found {}", p.control_hz),
        ));
    }
    if p.pattern == Pattern::Reference {
        if !(p.segment_s.is_finite() && p.segment_s > 0.0) {
            return Err(bad(
                "segment_s",
                format!("expected > 0, found {}", p.segment_s),
            ));
        }
        if p.behaviours.is_empty() {
            return Err(bad(
                "behaviours",
                "pattern = \"reference\" needs at least one behaviour".into(),
            ));
        }
        for (i, n) in p.behaviours.iter().enumerate() {
            if crate::teacher::behaviour(n).is_none() {
                return Err(bad(
                    &format!("behaviours[{i}]"),
                    format!(
                        "unknown behaviour {n:?}; expected one of {}",
                        crate::teacher::BEHAVIOURS
                            .iter()
                            .map(|b| b.name)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
        let Some(m) = &p.model else {
            return Err(bad(
                "model",
                "pattern = \"reference\" needs a distilled DAJI-Act model".into(),
            ));
        };
        match daji_control::act::ActModel::load(&base.join(m)) {
            Ok(model) if model.manifest.arch.d_ref == crate::teacher::REF_DIM => {}
            Ok(model) => {
                return Err(bad(
                    "model",
                    format!(
                        "{}: arch.d_ref is {}, not the composite teacher's o_ref ({})",
                        model.file.display(),
                        model.manifest.arch.d_ref,
                        crate::teacher::REF_DIM
                    ),
                ))
            }
            Err(e) => return Err(bad("model", e.to_string())),
        }
        if let Err(e) = daji_control::policy::PolicySpec::load(&base.join(&p.walker)) {
            return Err(bad("walker", e.to_string()));
        }
    }
    Ok(())
}

/// The latent sequence of a pattern.
pub struct Script {
    p: ScriptParams,
    rng: daji_msgs::Rng,
    z: [f32; LATENT_DIM],
    reference: Option<Arc<Vec<[f32; LATENT_DIM]>>>,
}

impl Script {
    pub fn new(p: ScriptParams) -> Self {
        let mut s = Self {
            rng: daji_msgs::Rng::new(p.seed),
            z: [0.0; LATENT_DIM],
            p,
            reference: None,
        };
        if s.p.pattern == Pattern::Gaussian {
            let sigma = s.p.scale;
            for v in &mut s.z {
                *v = (s.rng.gaussian() * sigma) as f32;
            }
        }
        s
    }

    /// Uses precomputed reference latents ([`reference_latents`]).
    pub fn with_reference(mut self, r: Option<Arc<Vec<[f32; LATENT_DIM]>>>) -> Self {
        self.reference = r;
        self
    }

    /// The chunk `due`: the next CHUNK_LEN latents of the sequence.
    pub fn chunk(&mut self, due: ChunkDue) -> IntentChunk {
        let mut c = IntentChunk::zeroed();
        c.chunk_index = due.chunk_index;
        c.first_frame_ns = due.first_frame_ns;
        c.instruction_id = self.p.instruction_id;
        if let Some(r) = &self.reference {
            let dt = (1e9 / self.p.control_hz).round() as u64;
            let k0 = ((due.first_frame_ns + dt / 2) / dt) as usize;
            for (j, row) in c.latents.iter_mut().enumerate() {
                *row = r[(k0 + j).min(r.len() - 1)];
            }
            return c;
        }
        for row in &mut c.latents {
            *row = self.next_latent();
        }
        c
    }

    /// The next latent.
    pub fn next_latent(&mut self) -> [f32; LATENT_DIM] {
        if self.p.pattern == Pattern::Gaussian {
            let (rho, sigma) = (self.p.smoothing, self.p.scale);
            let k = (1.0 - rho * rho).sqrt() * sigma;
            for v in &mut self.z {
                *v = (rho * *v as f64 + k * self.rng.gaussian()) as f32;
            }
        }
        self.z
    }
}

/// The `intent-script` node: a chunk for every chunk slot the robot clock (`ExecutedIntent`)
/// makes due.
pub struct ScriptNode {
    script: Script,
    schedule: ChunkSchedule,
    published: u64,
}

pub struct ScriptPorts {
    executed: Subscriber<ExecutedIntent>,
    out: Publisher<IntentChunk>,
}

impl Node for ScriptNode {
    type Params = ScriptParams;
    type Ports = ScriptPorts;

    fn ports(_: &ScriptParams) -> Vec<Port> {
        vec![
            Port::input::<ExecutedIntent>("executed", topics::EXECUTED_INTENT),
            Port::output::<IntentChunk>("chunks", topics::INTENT_CHUNK),
        ]
    }

    fn check(p: &ScriptParams, graph_dir: &Path) -> Result<(), ParamError> {
        check(p, graph_dir)
    }

    fn setup(p: ScriptParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, ScriptPorts)> {
        let dt_ns = (1e9 / p.control_hz).round() as u64;
        let schedule = ChunkSchedule::new(dt_ns, p.lead_chunks);
        let reference = reference_latents(&p, daji_runtime::kind::graph_dir(&ctx.graph.file))?;
        let script = Script::new(p).with_reference(reference);
        let ports = ScriptPorts {
            executed: ctx.input("executed")?,
            out: ctx.output("chunks")?,
        };
        let node = ScriptNode {
            script,
            schedule,
            published: 0,
        };
        Ok((node, ports))
    }

    fn trigger<'p>(&self, ports: &'p ScriptPorts) -> Trigger<'p> {
        Trigger::on(vec![&ports.executed])
    }

    fn step(&mut self, ports: &ScriptPorts, _: &mut Step) -> anyhow::Result<()> {
        while let Ok(Some(e)) = ports.executed.receive() {
            let t = e.robot_time_ns;
            if self.schedule.observe(t) {
                log::info!("robot clock went back: new timeline");
            }
            while let Some(due) = self.schedule.due(t) {
                ports.out.publish(&self.script.chunk(due))?;
                self.published += 1;
            }
        }
        Ok(())
    }

    fn stop(&mut self, _: &ScriptPorts, _: &mut NodeContext) -> anyhow::Result<()> {
        log::info!("published {} chunks", self.published);
        Ok(())
    }
}

/// DAJI-Act fed in process by a scripted intent stream, as the `act` + `intent-script` nodes
/// of a graph do over iceoryx2 (same schedule, same latents): what `daji eval` drives.
pub struct ScriptedAct {
    pub act: daji_control::act::ActController,
    params: ScriptParams,
    script: Script,
    schedule: ChunkSchedule,
    reference: Option<Arc<Vec<[f32; LATENT_DIM]>>>,
}

impl ScriptedAct {
    /// `base`: the graph file's folder (the `reference` pattern's paths).
    pub fn new(
        act: daji_control::act::ActController,
        params: ScriptParams,
        base: &Path,
    ) -> anyhow::Result<Self> {
        let dt = act.dt_ns();
        let reference = reference_latents(&params, base)?;
        Ok(Self {
            act,
            script: Script::new(params.clone()).with_reference(reference.clone()),
            schedule: ChunkSchedule::new(dt, params.lead_chunks),
            params,
            reference,
        })
    }
}

impl daji_control::controller::Controller for ScriptedAct {
    fn name(&self) -> String {
        format!(
            "{} with scripted intents ({:?}, seed {})",
            daji_control::controller::Controller::name(&self.act),
            self.params.pattern,
            self.params.seed
        )
    }
    fn reset(&mut self) {
        self.act.reset_episode();
        self.script = Script::new(self.params.clone()).with_reference(self.reference.clone());
        self.schedule.reset();
    }
    fn step(&mut self, state: &daji_msgs::RobotState) -> Result<daji_msgs::JointCommand, String> {
        self.schedule.observe(state.robot_time_ns);
        while let Some(due) = self.schedule.due(state.robot_time_ns) {
            self.act.push_chunk(&self.script.chunk(due))?;
        }
        Ok(self.act.tick(state).command)
    }
}

impl crate::evaluated::Evaluated for ScriptedAct {}

//! The `flow` node: drains instructions (the newest valid one wins, a flood coalesces), follows
//! the robot clock in `ExecutedIntent`, keeps `lead_chunks` chunks ahead, hands a new
//! instruction over at the earliest frame it can reach (or the next boundary, [`Switch`]), and
//! resumes the instruction after a restart.

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use daji_msgs::{
    ExecutedIntent, Instruction, InstructionState, InstructionStatus, IntentChunk, NodeHealth,
};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::logging::RateLimited;
use daji_runtime::node::NodeContext;
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::telemetry::Telemetry;
use daji_runtime::transport::{topics, Publisher, PublisherId, Subscriber};
use daji_runtime::wiring::Port;

use crate::model::{self, FlowModel};
use crate::plan::{ChunkPlan, GenerationLatency, Switch};
use crate::resume::InstructionKeeper;
use crate::{accept_instruction, FlowGenerator, FlowParams};

/// Added to the measured generation latency where an immediate switch hands over: the
/// transport and Act's wake-up.
const SWITCH_MARGIN_NS: u64 = 10_000_000;

pub const FLOW: NodeKind = node_kind::<FlowNode>(
    "flow",
    "DAJI-Flow: Instruction + ExecutedIntent → IntentChunk, one chunk ahead of the robot",
);

pub struct FlowNode {
    gen: FlowGenerator,
    keeper: InstructionKeeper,
    /// Instructions with this id or older are replays (publishers' history) of what was
    /// resumed or replaced before this process started.
    resumed_id: u64,
    /// When the chunks are made and how a new instruction takes over.
    plan: ChunkPlan,
    /// Robot time one chunk takes to reach Act (where an immediate switch hands over).
    latency: GenerationLatency,
    /// Latents an immediate switch fades in over (`switch_blend`).
    blend: usize,
    /// The newest report: (robot time, when Act sent it).
    heard: Option<(u64, u64)>,
    /// A new instruction that the plan has not switched to yet.
    switch_pending: bool,
    /// The instruction that the next chunk is the first for, and when it was taken (for its
    /// "in effect" status and the log).
    switch_at: Option<(u64, u64)>,
    /// Sequence number of the next instruction status.
    status_seq: u64,
    /// Instructions that a newer one replaced before they were encoded (a flood coalesces),
    /// counting those the full queue overwrote (gaps in each publisher's sequence numbers).
    superseded: u64,
    last_seq: HashMap<PublisherId, u64>,
    superseded_log: RateLimited,
    /// Chunks published after their first frame was due, and the robot time of the last one.
    late: u64,
    last_late_ns: Option<u64>,
    /// What the health line says now: (late recently, late, superseded); rewritten on change.
    shown: Option<(bool, u64, u64)>,
    failed: bool,
}

pub struct FlowPorts {
    instructions: Subscriber<Instruction>,
    executed: Subscriber<ExecutedIntent>,
    out: Publisher<IntentChunk>,
    status: Publisher<InstructionStatus>,
}

impl Node for FlowNode {
    type Params = FlowParams;
    type Ports = FlowPorts;
    /// Compute is the time to generate and publish one chunk.
    const TIMES_ITSELF: bool = true;

    /// Instructions come from outside the graph (`daji say`, ROS 2 through the bridge).
    fn ports(_: &FlowParams) -> Vec<Port> {
        vec![
            Port::input::<Instruction>("instruction", topics::INSTRUCTION).external(),
            Port::input::<ExecutedIntent>("executed", topics::EXECUTED_INTENT),
            Port::output::<IntentChunk>("chunks", topics::INTENT_CHUNK),
            Port::output::<InstructionStatus>("status", topics::INSTRUCTION_STATUS),
        ]
    }

    fn check(p: &FlowParams, graph_dir: &Path) -> Result<(), ParamError> {
        if let Err(e) = Instruction::new(0, &p.default_instruction, 0, 0) {
            return Err(ParamError::new("default_instruction", e.to_string()));
        }
        if !(p.control_hz.is_finite() && p.control_hz > 0.0) {
            let found = format!("expected > 0, found {}", p.control_hz);
            return Err(ParamError::new("control_hz", found));
        }
        let m = FlowModel::load(&graph_dir.join(&p.model))
            .map_err(|e| ParamError::new("model", e.to_string()))?;
        if let Some(w) = p.guidance {
            model::check_guidance(w, m.manifest.null_text.as_deref())
                .map_err(|e| ParamError::new("guidance", format!("{e} ({})", m.file.display())))?;
        }
        if p.sentence_only {
            model::check_sentence_only(&m.manifest).map_err(|e| {
                ParamError::new("sentence_only", format!("{e} ({})", m.file.display()))
            })?;
        }
        Ok(())
    }

    fn setup(p: FlowParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, FlowPorts)> {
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
        match &gen.scope {
            Some(s) => log::info!(
                "understanding check: instructions below confidence {:.2} are refused ({} known phrasings)",
                s.manifest.threshold,
                s.manifest.phrasings.len()
            ),
            None if p.understanding_check => log::warn!(
                "the model has no understanding check (no scope.toml): every text is executed as the nearest thing it knows"
            ),
            None => log::info!("understanding check off: every text is executed"),
        }
        let ports = FlowPorts {
            instructions: ctx.input("instruction")?,
            executed: ctx.input("executed")?,
            out: ctx.output("chunks")?,
            status: ctx.output("status")?,
        };
        let keeper = InstructionKeeper::new(ctx.graph.name(), &ctx.config.name);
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
        let plan = ChunkPlan::new(gen.dt_ns(), p.lead_chunks, p.switch);
        let latency = GenerationLatency::new(SWITCH_MARGIN_NS);
        let node = FlowNode {
            gen,
            keeper,
            resumed_id,
            plan,
            latency,
            blend: p.switch_blend,
            heard: None,
            switch_pending: false,
            switch_at: None,
            status_seq: 0,
            superseded: 0,
            last_seq: HashMap::new(),
            superseded_log: RateLimited::new(Duration::from_secs(1)),
            late: 0,
            last_late_ns: None,
            shown: None,
            failed: false,
        };
        Ok((node, ports))
    }

    fn trigger<'p>(&self, ports: &'p FlowPorts) -> Trigger<'p> {
        Trigger::Ports {
            inputs: vec![&ports.instructions, &ports.executed],
            idle: Duration::from_millis(50),
            stale_after: None,
        }
    }

    fn step(&mut self, ports: &FlowPorts, step: &mut Step) -> anyhow::Result<()> {
        let r = self.generate(ports, step.telemetry);
        self.failed |= r.is_err();
        r
    }

    /// A clean stop forgets the kept instruction (the next start is a fresh one).
    fn stop(&mut self, _: &FlowPorts, _: &mut NodeContext) -> anyhow::Result<()> {
        if !self.failed {
            self.keeper.forget();
        }
        Ok(())
    }
}

impl FlowNode {
    fn generate(&mut self, ports: &FlowPorts, tel: &mut Telemetry) -> anyhow::Result<()> {
        self.take_instructions(ports);
        self.follow_clock(ports);
        let Some(t) = self.plan.now() else {
            return Ok(());
        };
        let mut handover = None;
        if self.switch_pending {
            self.switch_pending = false;
            let reach = self.robot_now(t) + self.latency.estimate_ns();
            handover = self.plan.switch(t, reach);
            if let Some(from) = handover {
                if self.plan.switch_mode() == Switch::Immediate && self.blend > 0 {
                    self.gen.blend_next(from, self.blend);
                }
                self.gen.forget_planned_from(from);
            }
        }
        let immediate = self.plan.switch_mode() == Switch::Immediate;
        while let Some(due) = self.plan.due(t) {
            // A chunk that a switch would replace anyway gives way to a new instruction; a
            // switch's own first chunk never does (a flood of instructions still gets chunks).
            let t_now = self.robot_now(t);
            let may_yield = immediate
                && handover != Some(due.first_frame_ns)
                && due.first_frame_ns > t_now + self.latency.estimate_ns();
            let t0 = monotonic_ns();
            let made = if may_yield {
                self.gen
                    .generate_unless(due, &|| ports.instructions.pending())?
            } else {
                Some(self.gen.generate(due)?)
            };
            let Some(chunk) = made else {
                self.plan.not_made(due);
                log::debug!("chunk {} gave way to a new instruction", due.chunk_index);
                break;
            };
            ports.out.publish(&chunk)?;
            self.plan.made(due);
            tel.record_compute(monotonic_ns() - t0);
            self.follow_clock(ports);
            let t1 = self.robot_now(t_now);
            self.latency.record(t1.saturating_sub(t_now));
            let ahead_ms = (due.first_frame_ns as f64 - t1 as f64) / 1e6;
            if ahead_ms < -(self.gen.dt_ns() as f64 / 2e6) {
                self.late += 1;
                self.last_late_ns = Some(t1);
            }
            if let Some((at, id)) = self.switch_at.take() {
                let after = monotonic_ns() - at;
                log::info!(
                    "switched ({}): first chunk with the new instruction (chunk {} from robot time {:.2} s) {:.1} ms after it arrived, its first frame {ahead_ms:.0} ms ahead of the robot",
                    self.plan.switch_mode().label(),
                    due.chunk_index,
                    due.first_frame_ns as f64 / 1e9,
                    after as f64 / 1e6
                );
                let text = self.gen.instruction().1.to_string();
                let mut st = InstructionStatus::new(
                    id,
                    &text,
                    InstructionState::InEffect,
                    "",
                    None,
                    None,
                    "",
                    daji_msgs::now_ns(),
                );
                st.took_effect_robot_ns = due.first_frame_ns;
                st.after_ns = after;
                self.send_status(ports, st);
            }
        }
        self.report(t, tel);
        Ok(())
    }

    /// The robot's clock now: the newest report's robot time plus the time since Act sent it
    /// (at most one tick: a robot that stopped, or a clock on another host, is not run ahead);
    /// `t` before any report.
    fn robot_now(&self, t: u64) -> u64 {
        self.heard.map_or(t, |(robot, stamp)| {
            robot
                + daji_msgs::now_ns()
                    .saturating_sub(stamp)
                    .min(self.gen.dt_ns())
        })
    }

    /// Follows the robot clock and the executed history in Act's reports.
    fn follow_clock(&mut self, ports: &FlowPorts) {
        while let Ok(Some(e)) = ports.executed.receive() {
            self.heard = Some((e.robot_time_ns, e.header.stamp_ns));
            if self.plan.observe(e.robot_time_ns) {
                log::info!("robot clock went back: new timeline");
                self.gen.clear_history();
            }
            self.gen.observe(&e);
        }
    }

    /// Drains the queue first: the newest valid instruction wins and is encoded once, so no
    /// number of messages can keep the node from the chunks the robot needs.
    fn take_instructions(&mut self, ports: &FlowPorts) {
        let mut newest: Option<(u64, String)> = None;
        while let Ok(Some(i)) = ports.instructions.receive() {
            let seq = i.header.seq;
            if let Some(prev) = self.last_seq.insert(i.publisher(), seq) {
                self.superseded += seq.saturating_sub(prev + 1);
            }
            if self.resumed_id > 0 && i.id <= self.resumed_id {
                continue;
            }
            match accept_instruction(&i) {
                Ok(text) => {
                    self.superseded += newest.is_some() as u64;
                    newest = Some((i.id, text));
                }
                Err(e) => {
                    let current = self.gen.instruction().1.to_string();
                    log::error!(
                        "instruction {} rejected: {e}; still generating for {current:?}",
                        i.id
                    );
                    let reason = format!("{e}; still doing {current:?}");
                    let text = String::from_utf8_lossy(&i.text[..(i.len as usize).min(256)]);
                    self.reject(ports, i.id, &text, None, &reason);
                }
            }
        }
        if self.superseded > 0 && self.superseded_log.allow(monotonic_ns()).is_some() {
            log::warn!(
                "{} instructions superseded by newer ones before they were encoded (the newest wins)",
                self.superseded
            );
        }
        let current = self.gen.instruction();
        let Some((id, text)) = newest.filter(|(id, text)| *id != current.0 || *text != current.1)
        else {
            return;
        };
        let t0 = monotonic_ns();
        let before = current.1.to_string();
        match self.gen.offer_instruction(id, &text) {
            Ok(offer) if offer.accepted => {
                let j = offer.judgement;
                log::info!(
                    "instruction {id} {text:?} (encoded in {:.1} ms{})",
                    (monotonic_ns() - t0) as f64 / 1e6,
                    j.as_ref().map_or(String::new(), |j| format!(
                        "; understood as {} at confidence {:.2}",
                        j.behaviour, j.score
                    ))
                );
                self.switch_at = Some((t0, id));
                self.switch_pending = true;
                if let Err(e) = self.keeper.keep(id, &text) {
                    log::warn!("cannot keep the instruction for a restart: {e}");
                }
                let mut st = InstructionStatus::new(
                    id,
                    &text,
                    InstructionState::Accepted,
                    j.as_ref().map_or("", |j| j.behaviour.as_str()),
                    j.as_ref().map(|j| j.score),
                    j.as_ref().map(|j| j.threshold),
                    &format!("replaces {before:?}"),
                    daji_msgs::now_ns(),
                );
                st.after_ns = monotonic_ns() - t0;
                self.send_status(ports, st);
            }
            Ok(offer) => {
                let j = offer.judgement.expect("only the check refuses");
                let stops = offer.stands_instead;
                let doing = if stops {
                    self.switch_at = Some((t0, id));
                    self.switch_pending = true;
                    format!(
                        "stands instead (its nearest known phrasing is {:?})",
                        j.nearest
                    )
                } else {
                    format!("still doing {before:?}")
                };
                log::warn!(
                    "instruction {id} {text:?} not understood: confidence {:.2} < {:.2} (nearest known phrasing {:?}, {}); {doing}",
                    j.score,
                    j.threshold,
                    j.nearest,
                    j.behaviour
                );
                let reason = if stops {
                    format!("not understood; {doing}")
                } else {
                    format!(
                        "not understood (nearest known phrasing {:?}); {doing}",
                        j.nearest
                    )
                };
                self.reject(ports, id, &text, Some(&j), &reason);
            }
            Err(e) => {
                log::error!("instruction {id}: cannot encode: {e}");
                let reason = format!("cannot encode: {e}; still doing {before:?}");
                self.reject(ports, id, &text, None, &reason);
            }
        }
    }

    fn reject(
        &mut self,
        ports: &FlowPorts,
        id: u64,
        text: &str,
        j: Option<&crate::scope::Judgement>,
        reason: &str,
    ) {
        let st = InstructionStatus::new(
            id,
            text,
            InstructionState::Rejected,
            j.map_or("", |j| j.behaviour.as_str()),
            j.map(|j| j.score),
            j.map(|j| j.threshold),
            reason,
            daji_msgs::now_ns(),
        );
        self.send_status(ports, st);
    }

    fn send_status(&mut self, ports: &FlowPorts, mut st: InstructionStatus) {
        st.header.seq = self.status_seq;
        self.status_seq += 1;
        if let Err(e) = ports.status.publish(&st) {
            log::warn!("instruction status: {e}");
        }
    }

    /// Degraded while chunks arrive late (within the last second of robot time).
    fn report(&mut self, t: u64, tel: &mut Telemetry) {
        let recent = self
            .last_late_ns
            .is_some_and(|l| t.saturating_sub(l) < 1_000_000_000);
        let now = (recent, self.late, self.superseded);
        if self.shown == Some(now) {
            return;
        }
        self.shown = Some(now);
        match now {
            (true, late, _) => tel.set_health(
                NodeHealth::Warn,
                &format!("{late} chunks published after their first frame was due"),
            ),
            (false, _, superseded @ 1..) => tel.set_health(
                NodeHealth::Ok,
                &format!("generating ({superseded} instructions superseded)"),
            ),
            _ => tel.set_health(NodeHealth::Ok, "generating"),
        }
    }
}

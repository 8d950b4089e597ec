//! DAJI-Flow driving DAJI-Act in one process, for lockstep evaluation: the same generator,
//! chunk plan (schedule and switch rule) and Act controller the two nodes run, with
//! instructions given at scripted robot times (the paper's streaming protocol: each segment is
//! generated from the history of what was executed, then the next instruction follows). An
//! immediate switch hands over a fixed robot time after the instruction (`reach`: the
//! deployed generator's latency), so a run is reproducible.

use std::sync::Arc;

use daji_msgs::{ExecutedIntent, JointCommand, RobotState};

use crate::phrases::PhrasingSet;
use crate::teacher::Reference;
use daji_control::act::ActController;
use daji_control::controller::Controller;
use daji_control::intent::ChunkDue;
use daji_flow::plan::{ChunkPlan, Switch};
use daji_flow::FlowGenerator;

pub struct FlowAct {
    pub act: ActController,
    pub gen: FlowGenerator,
    pub phrasings: PhrasingSet,
    chunks: ChunkPlan,
    /// Robot time from an instruction to the frame an immediate switch hands over at.
    reach_ns: u64,
    /// Latents an immediate switch fades in over.
    blend: usize,
    /// (robot time s, instruction) still to give, in time order.
    plan: Vec<(f64, String)>,
    next: usize,
    episodes: u64,
    base_seed: u64,
    /// Every instruction given in this episode: (robot time s, text).
    pub given: Vec<(f64, String)>,
    /// Those the understanding check refused.
    pub refused: Vec<(f64, String)>,
    /// What Act executed at the last tick.
    pub executed: ExecutedIntent,
}

impl FlowAct {
    pub fn new(
        act: ActController,
        gen: FlowGenerator,
        phrasings: PhrasingSet,
        seed: u64,
        switch: Switch,
        reach_ns: u64,
        blend: usize,
    ) -> Self {
        let dt = act.dt_ns();
        Self {
            act,
            gen,
            phrasings,
            chunks: ChunkPlan::new(dt, 1, switch),
            reach_ns,
            blend,
            plan: Vec::new(),
            next: 0,
            episodes: 0,
            base_seed: seed,
            given: Vec::new(),
            refused: Vec::new(),
            executed: daji_msgs::Message::zeroed(),
        }
    }

    /// Instructions to give at robot times (s, in order) in this episode (after `reset`).
    pub fn script(&mut self, plan: Vec<(f64, String)>) {
        self.plan = plan;
        self.next = 0;
    }

    /// Instructions for a behaviour script: one phrasing of the set per segment, rotating
    /// through the phrasings from episode to episode.
    pub fn plan_for(&self, r: &Reference) -> Vec<(f64, String)> {
        r.script
            .segments
            .iter()
            .enumerate()
            .map(|(i, (t, b))| {
                let p = self.phrasings.phrasings(b.name);
                let text = p
                    .get((self.episodes as usize + i) % p.len().max(1))
                    .copied()
                    .unwrap_or(b.name);
                (*t, text.to_string())
            })
            .collect()
    }

    fn generate_and_push(&mut self, due: ChunkDue) -> Result<(), String> {
        let c = self.gen.generate(due).map_err(|e| format!("{e:#}"))?;
        self.act.push_chunk(&c)
    }
}

impl Controller for FlowAct {
    fn name(&self) -> String {
        let switch = match self.chunks.switch_mode() {
            Switch::Immediate if self.blend > 0 => format!(
                "immediate switch, {} ms, blended over {}",
                self.reach_ns / 1_000_000,
                self.blend
            ),
            Switch::Immediate => format!("immediate switch, {} ms", self.reach_ns / 1_000_000),
            Switch::Boundary => "boundary switch".into(),
        };
        format!(
            "DAJI-Flow {} (guidance {}, {switch}) + DAJI-Act {} ({} phrasings)",
            self.gen.model.manifest.name,
            self.gen.guidance(),
            self.act.model.manifest.name,
            self.phrasings.label()
        )
    }
    fn reset(&mut self) {
        self.act.reset_episode();
        self.chunks.reset();
        self.gen.clear_history();
        // A refused first instruction leaves the default one, not the last episode's.
        self.gen.reset_instruction();
        self.plan.clear();
        self.next = 0;
        self.given.clear();
        self.refused.clear();
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        let t = state.robot_time_ns;
        if self.chunks.observe(t) {
            self.gen.clear_history();
        }
        let mut switched = false;
        while let Some((at, text)) = self.plan.get(self.next).cloned() {
            if (at * 1e9) as u64 > t + self.act.dt_ns() / 2 {
                break;
            }
            let id = self.next as u64 + 1;
            // As the node does: the understanding check may refuse it (a refused text nearest
            // to stopping makes the robot stand).
            let offer = self
                .gen
                .offer_instruction(id, &text)
                .map_err(|e| format!("instruction {text:?}: {e:#}"))?;
            if !offer.accepted {
                self.refused.push((t as f64 / 1e9, text.clone()));
            }
            self.given.push((t as f64 / 1e9, text));
            self.next += 1;
            switched = true;
        }
        if switched {
            if let Some(from) = self.chunks.switch(t, t + self.reach_ns) {
                if self.chunks.switch_mode() == Switch::Immediate && self.blend > 0 {
                    self.gen.blend_next(from, self.blend);
                }
                self.gen.forget_planned_from(from);
            }
        }
        while let Some(due) = self.chunks.due(t) {
            self.generate_and_push(due)?;
            self.chunks.made(due);
        }
        let tick = self.act.tick(state);
        self.executed = tick.executed(state);
        self.gen.observe(&self.executed);
        Ok(tick.command)
    }
}

impl crate::evaluated::Evaluated for FlowAct {
    fn instructions(&self) -> Vec<(f64, String)> {
        self.given.clone()
    }
    fn refused(&self) -> Vec<(f64, String)> {
        self.refused.clone()
    }
    fn follow(&mut self, r: &Arc<Reference>) -> Result<(), String> {
        self.script(self.plan_for(r));
        self.episodes += 1;
        self.gen
            .set_seed(self.base_seed ^ self.episodes.wrapping_mul(0x9E37_79B9));
        Ok(())
    }
}

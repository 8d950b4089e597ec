//! DAJI-Flow driving DAJI-Act in one process, for lockstep evaluation: the same generator,
//! chunk schedule and Act controller the two nodes run, with instructions given at scripted
//! robot times (the paper's streaming protocol: each segment is generated for its duration
//! from the history of what was executed, then the next instruction follows).

use std::sync::Arc;

use daji_msgs::{JointCommand, RobotState};

use crate::phrases::{phrasings, Split};
use crate::teacher::Reference;
use daji_control::act::ActController;
use daji_control::controller::Controller;
use daji_control::intent::{ChunkDue, ChunkSchedule};
use daji_flow::FlowGenerator;

pub struct FlowAct {
    pub act: ActController,
    pub gen: FlowGenerator,
    pub split: Split,
    schedule: ChunkSchedule,
    /// (robot time s, instruction) still to give, in time order.
    plan: Vec<(f64, String)>,
    next: usize,
    /// Chunks pushed that have not started (regenerated when the instruction changes).
    unstarted: Vec<ChunkDue>,
    episodes: u64,
    base_seed: u64,
    /// Every instruction given in this episode: (robot time s, text).
    pub given: Vec<(f64, String)>,
}

impl FlowAct {
    pub fn new(act: ActController, gen: FlowGenerator, split: Split, seed: u64) -> Self {
        let dt = act.dt_ns();
        Self {
            act,
            gen,
            split,
            schedule: ChunkSchedule::new(dt, 1),
            plan: Vec::new(),
            next: 0,
            unstarted: Vec::new(),
            episodes: 0,
            base_seed: seed,
            given: Vec::new(),
        }
    }

    /// Instructions for a behaviour script: one phrasing of `split` per segment, rotating
    /// through the phrasings from episode to episode.
    pub fn plan_for(&self, r: &Reference) -> Vec<(f64, String)> {
        r.script
            .segments
            .iter()
            .enumerate()
            .map(|(i, (t, b))| {
                let p = phrasings(b.name, self.split);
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
        format!(
            "DAJI-Flow {} (guidance {}) + DAJI-Act {} ({} phrasings)",
            self.gen.model.manifest.name,
            self.gen.guidance(),
            self.act.model.manifest.name,
            self.split.label()
        )
    }
    fn reset(&mut self) {
        self.act.reset_episode();
        self.schedule.reset();
        self.gen.clear_history();
        self.unstarted.clear();
        self.plan.clear();
        self.next = 0;
        self.given.clear();
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        let t = state.robot_time_ns;
        if self.schedule.observe(t) {
            self.gen.clear_history();
            self.unstarted.clear();
        }
        let mut switched = false;
        while let Some((at, text)) = self.plan.get(self.next).cloned() {
            if (at * 1e9) as u64 > t + self.act.dt_ns() / 2 {
                break;
            }
            let id = self.next as u64 + 1;
            self.gen
                .set_instruction(id, &text)
                .map_err(|e| format!("instruction {text:?}: {e:#}"))?;
            self.given.push((t as f64 / 1e9, text));
            self.next += 1;
            switched = true;
        }
        self.unstarted.retain(|d| d.first_frame_ns > t);
        if switched && !self.unstarted.is_empty() {
            // As the Flow node does: the new text goes into every chunk not started yet.
            self.gen
                .forget_planned_from(self.unstarted[0].first_frame_ns);
            for d in self.unstarted.clone() {
                self.generate_and_push(d)?;
            }
        }
        while let Some(due) = self.schedule.due(t) {
            self.generate_and_push(due)?;
            if due.first_frame_ns > t {
                self.unstarted.push(due);
            }
        }
        let tick = self.act.tick(state);
        self.gen.observe(&tick.executed(state));
        Ok(tick.command)
    }
}

impl crate::evaluated::Evaluated for FlowAct {
    fn instructions(&self) -> Vec<(f64, String)> {
        self.given.clone()
    }
    fn follow(&mut self, r: &Arc<Reference>) -> Result<(), String> {
        self.plan = self.plan_for(r);
        self.next = 0;
        self.episodes += 1;
        self.gen
            .set_seed(self.base_seed ^ self.episodes.wrapping_mul(0x9E37_79B9));
        Ok(())
    }
}

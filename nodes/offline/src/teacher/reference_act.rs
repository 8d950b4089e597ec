//! DAJI-Act driven by E_ref latents of the scripted references (collection and evaluation of
//! the student without DAJI-Flow).

use daji_msgs::{JointCommand, RobotState};

use super::reference::encode_reference;
use super::reference::Reference;
use daji_control::controller::Controller;

/// DAJI-Act fed with ground-truth latents: E_ref's mean over a scripted [`Reference`]
/// (encoded when the episode starts), sent as intent chunks on the same schedule as the `flow`
/// node's. What Table 1 evaluates, and what drives the sim during distillation.
pub struct ReferenceAct {
    pub act: daji_control::act::ActController,
    pub(super) latents: Vec<[f32; daji_msgs::LATENT_DIM]>,
    pub(super) schedule: daji_control::intent::ChunkSchedule,
}

impl ReferenceAct {
    pub fn new(act: daji_control::act::ActController) -> Self {
        let dt = act.dt_ns();
        Self {
            act,
            latents: Vec::new(),
            schedule: daji_control::intent::ChunkSchedule::new(dt, 1),
        }
    }

    /// Starts a new episode that follows `r` from its tick 0.
    pub fn follow(&mut self, r: &Reference) -> anyhow::Result<()> {
        self.act.reset_episode();
        self.schedule.reset();
        self.latents = encode_reference(&mut self.act.model, r)?;
        Ok(())
    }
}

impl Controller for ReferenceAct {
    fn name(&self) -> String {
        format!(
            "{} with E_ref latents of the scripted references",
            Controller::name(&self.act)
        )
    }
    fn reset(&mut self) {
        self.act.reset_episode();
        self.schedule.reset();
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        if self.latents.is_empty() {
            return Err("no reference to follow".into());
        }
        let dt = self.act.dt_ns();
        self.schedule.observe(state.robot_time_ns);
        while let Some(due) = self.schedule.due(state.robot_time_ns) {
            let mut c: daji_msgs::IntentChunk = daji_msgs::Message::zeroed();
            c.chunk_index = due.chunk_index;
            c.first_frame_ns = due.first_frame_ns;
            let k0 = ((due.first_frame_ns + dt / 2) / dt) as usize;
            for (j, row) in c.latents.iter_mut().enumerate() {
                *row = self.latents[(k0 + j).min(self.latents.len() - 1)];
            }
            self.act.push_chunk(&c)?;
        }
        Ok(self.act.tick(state).command)
    }
}

//! The composite teacher itself: the walker (and an optional sidestep walker) on legs and
//! waist, the script's arm poses with gravity offsets on the arms.

use std::path::Path;
use std::sync::Arc;

use daji_msgs::{JointCommand, RobotState, NUM_JOINTS};
use serde::{Deserialize, Serialize};

use super::behaviours::ARM_START;
use super::reference::reference_from_spec;
use super::reference::Reference;
use super::reference::Script;
use daji_control::controller::Controller;
use daji_control::obs::{position_command, GaitPhase};
use daji_control::policy::PolicyController;

/// A second walker that labels the pure sidesteps (lateral command only), with its lateral
/// command scaled by `lateral_gain`. The PPO walker saturates at +0.24 / −0.20 m/s sideways for
/// any command up to ±1 m/s, short of the sidestep behaviours' 0.3; FastSAC commanded 0.6
/// sidesteps 0.28 / −0.27 (`daji eval configs/teacher-walk.toml --scenarios vel:0:0.6:0`,
/// with the FastSAC walker's config in the graph). The reference
/// (and so E_ref's latents) keeps the behaviour's own command; only the label changes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SidestepTeacher {
    /// The walker's policy config.
    pub walker: std::path::PathBuf,
    /// Its lateral command is the behaviour's times this.
    pub lateral_gain: f64,
}

/// Whether `cmd` is a pure sidestep (lateral only), the commands a [`SidestepTeacher`] labels.
pub fn is_sidestep(cmd: [f64; 3]) -> bool {
    cmd[0] == 0.0 && cmd[2] == 0.0 && cmd[1] != 0.0
}

/// The joints a walker is shown at their default pose ("hide" composition): the arms.
pub(super) const ARMS_HIDDEN: [bool; NUM_JOINTS] = {
    let mut m = [false; NUM_JOINTS];
    let mut i = ARM_START;
    while i < NUM_JOINTS {
        m[i] = true;
        i += 1;
    }
    m
};

/// The walker + scripted arms, as a [`Controller`] that follows a [`Reference`] tick by tick.
pub struct CompositeTeacher {
    pub walker: PolicyController,
    /// Labels the pure sidesteps instead of `walker` (with its lateral gain). It steps every
    /// tick on the same state, and both walkers' last-action inputs are set to the targets
    /// used, so either can take over at a behaviour switch with a consistent history.
    pub(super) sidestep: Option<(PolicyController, f64)>,
    pub(super) gravity: daji_sim::LocalBodies,
    pub(super) reference: Option<Arc<Reference>>,
    pub(super) k: usize,
    pub(super) default_q: [f32; NUM_JOINTS],
    pub(super) kp: [f32; NUM_JOINTS],
    pub(super) kd: [f32; NUM_JOINTS],
    /// The joint targets of the last step.
    pub targets: [f32; NUM_JOINTS],
}

impl CompositeTeacher {
    /// Loads the walker (a policy config) and the sim model (for the arms' gravity offsets).
    pub fn load(walker: &Path, sim: &daji_sim::G1Sim) -> anyhow::Result<Self> {
        let mut walker = PolicyController::load(walker)?;
        anyhow::ensure!(
            walker.spec.gait.is_some(),
            "{}: the composite teacher needs a velocity-command walker with a gait clock",
            walker.spec.name
        );
        walker.hide_joints(ARMS_HIDDEN);
        let (kp, kd) = walker.gains();
        Ok(Self {
            default_q: walker.default_q(),
            gravity: daji_sim::LocalBodies::new(Arc::clone(sim.model()), sim.map().clone()),
            walker,
            sidestep: None,
            reference: None,
            k: 0,
            kp,
            kd,
            targets: [0.0; NUM_JOINTS],
        })
    }

    /// The composite teacher of `walker`, with `sidestep` labelling the pure sidesteps.
    pub fn load_with(
        walker: &Path,
        sidestep: Option<&SidestepTeacher>,
        sim: &daji_sim::G1Sim,
    ) -> anyhow::Result<Self> {
        let mut t = Self::load(walker, sim)?;
        if let Some(s) = sidestep {
            t.set_sidestep(s)?;
        }
        Ok(t)
    }

    /// Lets the walker of `s` label the pure sidesteps. It must share the main walker's gait
    /// clock, default pose and gains: the reference (E_ref's input) and the PD loop are the
    /// main walker's.
    pub fn set_sidestep(&mut self, s: &SidestepTeacher) -> anyhow::Result<()> {
        anyhow::ensure!(
            s.lateral_gain.is_finite() && s.lateral_gain > 0.0,
            "sidestep walker {}: lateral gain {} must be a positive number",
            s.walker.display(),
            s.lateral_gain
        );
        let mut w = PolicyController::load(&s.walker)?;
        let name = &w.spec.name;
        anyhow::ensure!(
            w.spec.gait == self.walker.spec.gait,
            "sidestep walker {name}: its gait clock differs from {}'s (the reference's)",
            self.walker.spec.name
        );
        anyhow::ensure!(
            w.default_q() == self.default_q && w.gains() == (self.kp, self.kd),
            "sidestep walker {name}: its default pose or PD gains differ from {}'s",
            self.walker.spec.name
        );
        anyhow::ensure!(
            w.spec.control_hz == self.walker.spec.control_hz,
            "sidestep walker {name}: control rate {} Hz, not {} Hz",
            w.spec.control_hz,
            self.walker.spec.control_hz
        );
        w.hide_joints(ARMS_HIDDEN);
        self.sidestep = Some((w, s.lateral_gain));
        Ok(())
    }

    /// A fresh gait clock like the walker's (for [`Reference::new`]).
    pub fn gait_clock(&self) -> Option<GaitPhase> {
        self.walker.spec.gait_clock()
    }

    pub fn default_q(&self) -> [f32; NUM_JOINTS] {
        self.default_q
    }

    pub fn gains(&self) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS]) {
        (self.kp, self.kd)
    }

    /// The reference for `script` over `ticks` control ticks.
    pub fn reference(&self, script: Script, ticks: usize) -> Reference {
        reference_from_spec(&self.walker.spec, script, ticks)
    }

    /// The command `c` was executed this tick instead of the teacher's: the walker's next
    /// last-action input is `c`'s leg and waist targets (the arms are hidden from it), so its
    /// label for the next state depends on that state only, not on the teacher's own
    /// unexecuted history.
    pub fn executed(&mut self, c: &JointCommand) {
        let q = c.motors.map(|m| m.q);
        self.walker.executed_targets(&q, ARM_START);
        if let Some((w, _)) = self.sidestep.as_mut() {
            w.executed_targets(&q, ARM_START);
        }
    }

    pub(super) fn reset_walkers(&mut self) {
        self.walker.reset();
        if let Some((w, _)) = self.sidestep.as_mut() {
            w.reset();
        }
    }

    /// Starts following `r` from its tick 0 (and resets the walkers).
    pub fn follow(&mut self, r: Arc<Reference>) {
        self.reset_walkers();
        self.reference = Some(r);
        self.k = 0;
    }
}

impl Controller for CompositeTeacher {
    fn name(&self) -> String {
        match &self.sidestep {
            None => format!("teacher: {} + scripted arms", self.walker.spec.name),
            Some((w, g)) => format!(
                "teacher: {} (sidesteps: {}, lateral command ×{g}) + scripted arms",
                self.walker.spec.name, w.spec.name
            ),
        }
    }
    fn reset(&mut self) {
        self.reset_walkers();
        self.k = 0;
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        let r = self
            .reference
            .as_ref()
            .ok_or("the composite teacher has no reference to follow")?;
        let k = self.k.min(r.ticks());
        let cmd = r.commands[k];
        self.walker.set_command(cmd)?;
        let mut c = self.walker.step(state)?;
        if let Some((w, gain)) = self.sidestep.as_mut() {
            w.set_command([cmd[0], cmd[1] * *gain, cmd[2]])?;
            let s = w.step(state)?;
            if is_sidestep(cmd) {
                c = s;
            }
            // Both walkers' next last action is the one used (the other's is overwritten).
            let q = c.motors.map(|m| m.q);
            self.walker.executed_targets(&q, ARM_START);
            w.executed_targets(&q, ARM_START);
        }
        let mut pose = self.default_q;
        pose[ARM_START..].copy_from_slice(&r.arms[k]);
        let tau = self.gravity.gravity_torques(&pose);
        for i in 0..NUM_JOINTS {
            self.targets[i] = if i >= ARM_START {
                pose[i] + (tau[i] / self.kp[i].max(1e-3) as f64) as f32
            } else {
                c.motors[i].q
            };
        }
        self.k += 1;
        Ok(position_command(state, &self.targets, &self.kp, &self.kd))
    }
}

//! What the evaluation harness (and later DAJI-Act's comparison) needs from a controller: the
//! same code a node runs, driven in-process.

use daji_msgs::{JointCommand, RobotState};

use crate::policy::PolicyController;
use crate::posture::{posture_command, PostureParams};

pub trait Controller {
    fn name(&self) -> String;
    /// A new episode starts (the robot was reset).
    fn reset(&mut self);
    /// Velocity command (vx, vy, yaw rate); controllers that cannot follow one ignore it.
    fn set_command(&mut self, cmd: [f64; 3]) -> Result<(), String>;
    /// The command answering `state`.
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String>;
    /// For tracking controllers: the reference joint positions being tracked now (after the
    /// last step), once the reference motion has started.
    fn reference(&self) -> Option<[f32; daji_msgs::NUM_JOINTS]> {
        None
    }
}

impl Controller for PolicyController {
    fn name(&self) -> String {
        self.spec.name.clone()
    }
    fn reset(&mut self) {
        PolicyController::reset(self)
    }
    fn set_command(&mut self, cmd: [f64; 3]) -> Result<(), String> {
        PolicyController::set_command(self, cmd)
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        PolicyController::step(self, state)
    }
    fn reference(&self) -> Option<[f32; daji_msgs::NUM_JOINTS]> {
        match self.clip_progress() {
            Some((_, true)) => self.reference_joint_pos(),
            _ => None,
        }
    }
}

/// The posture controller as an in-process [`Controller`].
pub struct Posture {
    pub params: PostureParams,
    start: Option<([f32; daji_msgs::NUM_JOINTS], u64)>,
}

impl Posture {
    pub fn new(params: PostureParams) -> Self {
        Self {
            params,
            start: None,
        }
    }
}

impl Controller for Posture {
    fn name(&self) -> String {
        "posture (stiff PD)".into()
    }
    fn reset(&mut self) {
        self.start = None;
    }
    fn set_command(&mut self, _cmd: [f64; 3]) -> Result<(), String> {
        Ok(())
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        let (q0, t0) = *self
            .start
            .get_or_insert((state.joints.q, state.robot_time_ns));
        Ok(posture_command(&self.params, &q0, t0, state))
    }
}

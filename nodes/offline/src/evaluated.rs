//! What the evaluation and training need from a controller beyond answering states: the
//! reference it tracks, following a scripted behaviour, the instructions it was given.

use std::sync::Arc;

use daji_control::act::ActController;
use daji_control::controller::Controller;
use daji_control::policy::PolicyController;
use daji_control::posture::Posture;

use crate::teacher::{CompositeTeacher, Reference, ReferenceAct};

pub trait Evaluated: Controller {
    /// For tracking controllers: the reference joint positions being tracked now (after the
    /// last step), once the reference motion has started.
    fn reference(&self) -> Option<[f32; daji_msgs::NUM_JOINTS]> {
        None
    }
    /// Follow a scripted behaviour reference from its tick 0 (after [`Controller::reset`]):
    /// the composite teacher and DAJI-Act with E_ref latents can.
    fn follow(&mut self, _r: &Arc<Reference>) -> Result<(), String> {
        Err(format!(
            "{} cannot follow a behaviour reference (the teacher or DAJI-Act can)",
            self.name()
        ))
    }
    /// Language-driven controllers: the instructions given this episode so far, (robot time
    /// s, text); the others give none.
    fn instructions(&self) -> Vec<(f64, String)> {
        Vec::new()
    }
    /// Those of [`Self::instructions`] that the controller refused (not understood).
    fn refused(&self) -> Vec<(f64, String)> {
        Vec::new()
    }
}

impl Evaluated for PolicyController {
    fn reference(&self) -> Option<[f32; daji_msgs::NUM_JOINTS]> {
        match self.clip_progress() {
            Some((_, true)) => self.reference_joint_pos(),
            _ => None,
        }
    }
}

impl Evaluated for Posture {}

impl Evaluated for ActController {}

impl Evaluated for CompositeTeacher {
    fn follow(&mut self, r: &Arc<Reference>) -> Result<(), String> {
        CompositeTeacher::follow(self, Arc::clone(r));
        Ok(())
    }
}

impl Evaluated for ReferenceAct {
    fn follow(&mut self, r: &Arc<Reference>) -> Result<(), String> {
        ReferenceAct::follow(self, r).map_err(|e| format!("{e:#}"))
    }
}

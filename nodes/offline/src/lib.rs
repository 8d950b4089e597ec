//! # daji-offline: training, teachers and evaluation
//!
//! What runs on a workstation, never at 50 Hz on the robot: training DAJI-Act and DAJI-Flow
//! ([`train`]), the composite teacher Act is distilled from ([`teacher`]), the phrase sets
//! ([`phrases`]), the lockstep evaluation ([`eval`], driving controllers through
//! [`evaluated::Evaluated`]), DAJI-Flow + DAJI-Act in one process ([`flow_act`]), the scripted
//! intent node that stands in for Flow in tests ([`intent_script`]) and the candle version of
//! DAJI-Act that training differentiates ([`act_candle`]).
//!
//! May depend on every room below it (`daji-control`, `daji-flow`, `daji-sim`); nothing on the
//! robot's path depends on it.

pub mod act_candle;
pub mod corpus;
pub mod eval;
pub mod evaluated;
pub mod flow_act;
pub mod intent_script;
pub mod phrase_files;
pub mod phrases;
pub mod scope_calibration;
pub mod scoring;
pub mod segments;
pub mod teacher;
pub mod train;

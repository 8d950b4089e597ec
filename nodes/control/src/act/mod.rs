//! `act`: DAJI-Act, the 50 Hz intent-decoding controller (paper Sec. 3.2): its parameters
//! ([`params`]), the in-process controller ([`controller`]), the node loop (`node`), the
//! hot-standby pair ([`hot_standby`]), the network ([`net`]) and its files ([`manifest`]).
//!
//! Each tick: newest `RobotState` → 812-D observation → E_prop; the latent due now from the
//! intent buffer (chunks are scheduled on the robot clock); 2-step DDIM → action →
//! q* = default + scale·clip(action) → [`SafetyLayer`] → `JointCommand`; the latent used is
//! reported as an `ExecutedIntent` (DAJI-Flow's history and clock).
//!
//! Safety: nothing due → the last latent for `intent_grace_ms`, then the model's learned stop
//! latent (a stand from any motion; a model without one: the default pose, rate limited); state stale (`state_timeout_ms`) or non-finite → damping;
//! `EStop` → e-stop commands at once and from then on; a chunk with NaN/Inf is refused with an
//! error and never reaches a motor; every target is clamped to the URDF limits and rate
//! limited.
//!
//! Triggers: `periodic` (default) runs on the runtime's periodic executor at the model's
//! control rate and answers the newest state, as on hardware whose state stream is faster than
//! the policy (an answered state makes it wait up to half a period for the next); `state`
//! answers every state as it arrives (a lockstep sim), and with `wait_for_intent_ms` > 0 a
//! state with no latent due waits for its chunk (deterministic lockstep with a generator in
//! the loop).

pub mod controller;
pub mod hot_standby;
pub mod inputs;
pub mod manifest;
pub mod net;
mod node;
pub mod params;
pub mod prewarm;
pub mod safety;

pub use controller::{ActController, ActTick, NetworkInput, PreparedTick};
pub use manifest::{ActManifest, ActModel, ModelError};
pub use net::{ActArch, ActNet};
pub use node::ACT;
pub use params::{graph_act_params, ActParams, Precision, Trigger};
pub use safety::SafetyLayer;

//! # daji-sim: the simulated Unitree G1
//!
//! A MuJoCo model of the 29-DoF G1 that behaves like the hardware bridge: the latest
//! [`JointCommand`](daji_msgs::JointCommand) is applied with Unitree `MotorCmd` semantics
//! (τ = kp·(q* − q) + kd·(dq* − dq) + τ_ff, clipped to the motor's range) at every physics step,
//! and a [`RobotState`](daji_msgs::RobotState) is measured from the model's sensors at every
//! control tick.
//!
//! ```no_run
//! use daji_msgs::{JointCommand, Message};
//! use daji_sim::{G1Sim, SimConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut sim = G1Sim::new(&SimConfig::default(), std::path::Path::new("configs"))?;
//! let state = sim.state();
//! let mut cmd = JointCommand::zeroed();
//! cmd.state_tick = state.tick;
//! let applied = sim.tick(Some(&cmd), 0);
//! # Ok(()) }
//! ```

pub mod config;
pub mod model;
pub mod node;
pub mod render;
pub mod render_node;
pub mod sim;

pub use config::{JointOverride, PushConfig, SimConfig, SimMode};
pub use model::{G1Model, JointMap, ModelError};
pub use render::{GifWriter, RenderError, Renderer};
pub use sim::{AppliedMode, G1Sim, LocalBodies};

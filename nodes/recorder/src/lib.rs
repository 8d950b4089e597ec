//! # daji-recorder: MCAP bags
//!
//! The `recorder` node ([`RECORDER`], [`Recorder`]) writes every iceoryx2 topic of a graph, chosen ROS 2
//! topics and `/tf` into a bag; [`bag`] is the bag format itself (writer, reader, recovery of a
//! cut file), shared by the node, `daji bag` and the tests.
//!
//! May depend on: `daji-msgs`, `daji-runtime`, `daji-control` (kinematics for `/tf`), `daji-ros2`
//! (DDS and the ROS 2 type table), `mcap`.

pub mod bag;
mod node;
pub mod params;
pub mod recorder;
mod ros_input;
pub mod sources;

pub use node::RECORDER;
pub use params::RecorderParams;
pub use recorder::Recorder;

//! `flow`: DAJI-Flow, the low-rate generator (paper Sec. 3.3): instruction text + executed
//! intent history → the next intent chunk, on the robot clock Act reports.

pub mod model;
pub mod net;

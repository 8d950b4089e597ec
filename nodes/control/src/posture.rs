//! `posture`: drives the robot to a joint pose and holds it — the start-up step a real G1 needs
//! before a policy takes over, and the standing controller of the sim tests.
//!
//! On each `RobotState` it answers with a `JointCommand` (same `state_tick`, so it works in
//! lockstep): targets ramp linearly from the first measured pose to `target_q` over `ramp_s`
//! of robot time, with gains `kp` / `kd`.

use std::path::Path;

use daji_msgs::g1::{G1_STAND_Q, G1_STIFF_KD, G1_STIFF_KP};
use daji_msgs::{JointCommand, RobotState, NUM_JOINTS};
use daji_runtime::node::NodeContext;
use serde::Deserialize;

use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};

use crate::controller::{ControllerNode, StatePorts};
use daji_runtime::wiring::Port;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PostureParams {
    /// Pose to reach, motor order, rad.
    pub target_q: Vec<f64>,
    pub kp: Vec<f64>,
    pub kd: Vec<f64>,
    /// Seconds of robot time to ramp from the first measured pose to the target.
    pub ramp_s: f64,
}

impl Default for PostureParams {
    fn default() -> Self {
        Self {
            target_q: G1_STAND_Q.to_vec(),
            kp: G1_STIFF_KP.to_vec(),
            kd: G1_STIFF_KD.to_vec(),
            ramp_s: 1.0,
        }
    }
}

impl PostureParams {
    pub fn check(&self) -> Result<(), (String, String)> {
        for (k, v) in [
            ("target_q", &self.target_q),
            ("kp", &self.kp),
            ("kd", &self.kd),
        ] {
            if v.len() != NUM_JOINTS {
                return Err((
                    k.into(),
                    format!(
                        "expected {NUM_JOINTS} values in motor order, found {}",
                        v.len()
                    ),
                ));
            }
            if let Some(i) = v
                .iter()
                .position(|x| !x.is_finite() || (k != "target_q" && *x < 0.0))
            {
                return Err((
                    format!("{k}[{i}]"),
                    format!(
                        "expected a finite{} number, found {}",
                        if k == "target_q" { "" } else { " non-negative" },
                        v[i]
                    ),
                ));
            }
        }
        if !(self.ramp_s.is_finite() && self.ramp_s >= 0.0) {
            return Err((
                "ramp_s".into(),
                format!("expected seconds ≥ 0, found {}", self.ramp_s),
            ));
        }
        Ok(())
    }
}

/// The posture law: the command answering `state`, given the pose measured at the first state.
pub fn posture_command(
    p: &PostureParams,
    start_q: &[f32; NUM_JOINTS],
    start_ns: u64,
    state: &RobotState,
) -> JointCommand {
    let t = state.robot_time_ns.saturating_sub(start_ns) as f64 / 1e9;
    let a = if p.ramp_s > 0.0 {
        (t / p.ramp_s).min(1.0)
    } else {
        1.0
    };
    let q: [f32; NUM_JOINTS] = std::array::from_fn(|i| {
        let q0 = start_q[i] as f64;
        (q0 + a * (p.target_q[i] - q0)) as f32
    });
    let kp: [f32; NUM_JOINTS] = std::array::from_fn(|i| p.kp[i] as f32);
    let kd: [f32; NUM_JOINTS] = std::array::from_fn(|i| p.kd[i] as f32);
    crate::obs::position_command(state, &q, &kp, &kd)
}

pub const POSTURE: NodeKind = node_kind::<ControllerNode<Posture>>(
    "posture",
    "ramps to a joint pose and holds it with PD gains (start-up / standing controller)",
);

impl Node for ControllerNode<Posture> {
    type Params = PostureParams;
    type Ports = StatePorts;

    fn ports(_: &Self::Params) -> Vec<Port> {
        StatePorts::declared()
    }

    fn check(p: &PostureParams, _: &Path) -> Result<(), ParamError> {
        p.check().map_err(ParamError::from)
    }

    fn setup(p: PostureParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, StatePorts)> {
        Ok((ControllerNode::new(Posture::new(p)), StatePorts::open(ctx)?))
    }

    fn trigger<'p>(&self, ports: &'p StatePorts) -> Trigger<'p> {
        ports.trigger()
    }

    fn step(&mut self, ports: &StatePorts, step: &mut Step) -> anyhow::Result<()> {
        self.answer(ports, step)
    }
}

/// The posture controller as an in-process [`crate::controller::Controller`].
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

impl crate::controller::Controller for Posture {
    fn name(&self) -> String {
        "posture (stiff PD)".into()
    }
    fn reset(&mut self) {
        self.start = None;
    }
    fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        let (q0, t0) = *self
            .start
            .get_or_insert((state.joints.q, state.robot_time_ns));
        Ok(posture_command(&self.params, &q0, t0, state))
    }
}

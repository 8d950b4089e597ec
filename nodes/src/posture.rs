//! `posture`: drives the robot to a joint pose and holds it — the start-up step a real G1 needs
//! before a policy takes over, and the standing controller of the sim tests.
//!
//! On each `RobotState` it answers with a `JointCommand` (same `state_tick`, so it works in
//! lockstep): targets ramp linearly from the first measured pose to `target_q` over `ramp_s`
//! of robot time, with gains `kp` / `kd`.

use std::ops::ControlFlow;
use std::time::Duration;

use daji_msgs::{CommandMode, JointCommand, MotorCommand, NodeHealth, RobotState, NUM_JOINTS};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor;
use daji_runtime::node::NodeContext;
use daji_runtime::signal;
use daji_runtime::transport::{event_loop, topics};
use daji_sim::{G1_STAND_Q, G1_STIFF_KD, G1_STIFF_KP};
use serde::Deserialize;

use crate::NodeKind;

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
    fn check(&self) -> Result<(), (String, String)> {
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
    let mut c = JointCommand {
        header: Default::default(),
        state_tick: state.tick,
        mode: CommandMode::Normal as u32,
        motors: [MotorCommand::default(); NUM_JOINTS],
    };
    for (i, m) in c.motors.iter_mut().enumerate() {
        let q0 = start_q[i] as f64;
        *m = MotorCommand {
            q: (q0 + a * (p.target_q[i] - q0)) as f32,
            dq: 0.0,
            kp: p.kp[i] as f32,
            kd: p.kd[i] as f32,
            tau: 0.0,
        };
    }
    c
}

pub const POSTURE: NodeKind = NodeKind {
    name: "posture",
    about: "ramps to a joint pose and holds it with PD gains (start-up / standing controller)",
    check: |f, i, p| {
        let params: PostureParams = parse_params(f, i, p)?;
        params.check().map_err(|(k, m)| ConfigError {
            file: f.to_path_buf(),
            key: format!("node[{i}].params.{k}"),
            position: None,
            message: m,
        })
    },
    run,
};

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: PostureParams = ctx.params()?;
    let sub = ctx
        .transport
        .subscriber::<RobotState>(topics::ROBOT_STATE)?;
    let publisher = ctx
        .transport
        .publisher::<JointCommand>(topics::JOINT_COMMAND)?;
    ctx.ready();
    let mut start: Option<([f32; NUM_JOINTS], u64)> = None;
    let mut failure = None;
    event_loop(&[sub.listener()], Duration::from_millis(100), |_| {
        loop {
            let state = match sub.receive() {
                Ok(Some(s)) => *s,
                Ok(None) => break,
                Err(e) => {
                    log::warn!("{e}");
                    continue;
                }
            };
            let t0 = executor::monotonic_ns();
            if !state.is_finite() {
                ctx.telemetry
                    .set_health(NodeHealth::Warn, "non-finite state ignored");
                continue;
            }
            // A state from before the start (a reset robot) restarts the ramp.
            if start.is_none_or(|(_, t)| state.robot_time_ns < t) {
                start = Some((state.joints.q, state.robot_time_ns));
            }
            let (q0, t_start) = start.unwrap();
            let cmd = posture_command(&p, &q0, t_start, &state);
            if let Err(e) = publisher.publish_with(|c| {
                let h = c.header;
                *c = cmd;
                c.header = h;
            }) {
                failure = Some(e);
                return ControlFlow::Break(());
            }
            ctx.telemetry.record_compute(executor::monotonic_ns() - t0);
        }
        ctx.telemetry.maybe_publish(false);
        if signal::requested().is_some() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}

//! `onnx-policy`: runs a third-party ONNX control policy (the holosoma G1 walker, or any policy
//! described by a policy config) at the control rate: `RobotState` (+ `VelocityCommand`) in,
//! `JointCommand` out, one command per state, so it works in realtime and in lockstep.

pub mod onnx;
pub mod spec;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Duration;

use daji_msgs::{JointCommand, NodeHealth, RobotState, VelocityCommand, NUM_JOINTS};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor;
use daji_runtime::node::NodeContext;
use daji_runtime::signal;
use daji_runtime::transport::{event_loop, topics};
use serde::Deserialize;

use crate::obs::{action_to_targets, position_command, projected_gravity, GaitPhase};
use crate::NodeKind;
pub use onnx::{ModelFileError, OnnxPolicy};
pub use spec::{PolicySpec, SpecError, Term};

/// A policy ready to run: network, gains, pose, gait clock and its own observation buffer.
pub struct PolicyController {
    pub spec: PolicySpec,
    net: OnnxPolicy,
    kp: [f32; NUM_JOINTS],
    kd: [f32; NUM_JOINTS],
    default_q: [f32; NUM_JOINTS],
    scale: [f32; NUM_JOINTS],
    gait: Option<GaitPhase>,
    last_action: [f32; NUM_JOINTS],
    obs: Vec<f32>,
    action: [f32; NUM_JOINTS],
    command: [f64; 3],
}

impl PolicyController {
    /// Loads a policy config and its ONNX model, checking shapes, joint order and gains.
    pub fn load(spec_file: &Path) -> anyhow::Result<Self> {
        let spec = PolicySpec::load(spec_file)?;
        let model = spec.model_path(spec_file);
        let net = OnnxPolicy::load(
            &model,
            &spec.input,
            spec.obs_len(),
            &spec.output,
            NUM_JOINTS,
        )?;
        let meta = |k: &str| net.metadata(k);
        let merr = |m: String| ModelFileError {
            file: model.clone(),
            message: m,
        };
        spec.check_joint_order(&meta).map_err(merr)?;
        let kp = spec
            .resolve_gains(&spec.kp, &meta)
            .map_err(|m| merr(format!("kp: {m}")))?;
        let kd = spec
            .resolve_gains(&spec.kd, &meta)
            .map_err(|m| merr(format!("kd: {m}")))?;
        let gait = spec.gait.as_ref().map(|g| {
            GaitPhase::new(
                g.period_s,
                1.0 / spec.control_hz,
                g.initial_phase,
                g.stand_phase,
                g.stand_threshold,
            )
        });
        Ok(Self {
            default_q: std::array::from_fn(|i| spec.default_q[i] as f32),
            scale: spec.action_scales(),
            obs: vec![0.0; spec.obs_len()],
            spec,
            net,
            kp,
            kd,
            gait,
            last_action: [0.0; NUM_JOINTS],
            action: [0.0; NUM_JOINTS],
            command: [0.0; 3],
        })
    }

    /// Sets the velocity command (vx, vy, yaw rate), clamped to the policy's limits; a
    /// non-finite command is refused.
    pub fn set_command(&mut self, cmd: [f64; 3]) -> Result<(), String> {
        if cmd.iter().any(|v| !v.is_finite()) {
            return Err(format!("velocity command {cmd:?} is not finite"));
        }
        let lim = self.spec.command_limits.unwrap_or([f64::INFINITY; 3]);
        self.command = std::array::from_fn(|i| cmd[i].clamp(-lim[i], lim[i]));
        Ok(())
    }

    pub fn command(&self) -> [f64; 3] {
        self.command
    }

    /// Back to the state of a fresh start (new episode).
    pub fn reset(&mut self) {
        self.last_action = [0.0; NUM_JOINTS];
        if let Some(g) = &self.spec.gait {
            self.gait = Some(GaitPhase::new(
                g.period_s,
                1.0 / self.spec.control_hz,
                g.initial_phase,
                g.stand_phase,
                g.stand_threshold,
            ));
        }
    }

    /// The observation vector for `state` (after advancing the gait clock), as the policy sees it.
    fn build_obs(&mut self, state: &RobotState) {
        if let Some(g) = self.gait.as_mut() {
            g.advance(self.command);
        }
        let mut k = 0;
        let mut put = |obs: &mut Vec<f32>, v: f32| {
            obs[k] = v;
            k += 1;
        };
        let grav = projected_gravity(state.imu.quat_wxyz);
        let phase = self.gait.as_ref().map_or([0.0; 2], |g| g.phase);
        for t in self.spec.obs.clone().iter() {
            let s = t.scale as f32;
            match t.term {
                Term::LastAction => self
                    .last_action
                    .iter()
                    .for_each(|&a| put(&mut self.obs, a * s)),
                Term::BaseAngVel => state
                    .imu
                    .gyro
                    .iter()
                    .for_each(|&w| put(&mut self.obs, w * s)),
                Term::ProjectedGravity => grav.iter().for_each(|&g| put(&mut self.obs, g * s)),
                Term::JointPosRel => (0..NUM_JOINTS)
                    .for_each(|i| put(&mut self.obs, (state.joints.q[i] - self.default_q[i]) * s)),
                Term::JointVel => state
                    .joints
                    .dq
                    .iter()
                    .for_each(|&v| put(&mut self.obs, v * s)),
                Term::CommandLinVelXy => self.command[..2]
                    .iter()
                    .for_each(|&c| put(&mut self.obs, c as f32 * s)),
                Term::CommandYawRate => put(&mut self.obs, self.command[2] as f32 * s),
                Term::GaitPhaseSin => phase
                    .iter()
                    .for_each(|&p| put(&mut self.obs, p.sin() as f32 * s)),
                Term::GaitPhaseCos => phase
                    .iter()
                    .for_each(|&p| put(&mut self.obs, p.cos() as f32 * s)),
            }
        }
    }

    /// One control step: observation, network, action post-processing → command for `state`.
    pub fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        if !state.is_finite() {
            return Err("non-finite robot state".into());
        }
        self.build_obs(state);
        self.net.run(&self.obs, &mut self.action)?;
        if self.action.iter().any(|a| !a.is_finite()) {
            return Err("the policy produced a non-finite action".into());
        }
        let clip = self.spec.action_clip as f32;
        for (l, a) in self.last_action.iter_mut().zip(&self.action) {
            *l = a.clamp(-clip, clip);
        }
        let q = action_to_targets(&self.action, clip, &self.scale, &self.default_q);
        Ok(position_command(state, &q, &self.kp, &self.kd))
    }

    pub fn observation(&self) -> &[f32] {
        &self.obs
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyParams {
    /// Policy config (TOML), relative to the graph file.
    pub policy: PathBuf,
    /// Velocity command until one arrives on `velocity_command`: [vx, vy, yaw rate].
    pub command: [f64; 3],
}

impl Default for PolicyParams {
    fn default() -> Self {
        Self {
            policy: PathBuf::from("policies/holosoma_g1_walk.toml"),
            command: [0.0; 3],
        }
    }
}

fn spec_path(graph_file: &Path, p: &PolicyParams) -> PathBuf {
    graph_file
        .parent()
        .unwrap_or(Path::new("."))
        .join(&p.policy)
}

pub const POLICY: NodeKind = NodeKind {
    name: "onnx-policy",
    about: "runs an ONNX control policy described by a policy config (holosoma G1 walker, …)",
    check: |f, i, p| {
        let params: PolicyParams = parse_params(f, i, p)?;
        let bad = |m: String| ConfigError {
            file: f.to_path_buf(),
            key: format!("node[{i}].params.policy"),
            position: None,
            message: m,
        };
        let c =
            PolicyController::load(&spec_path(f, &params)).map_err(|e| bad(format!("{e:#}")))?;
        drop(c);
        Ok(())
    },
    run,
};

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: PolicyParams = ctx.params()?;
    let mut policy = PolicyController::load(&spec_path(&ctx.graph.file, &p))?;
    policy.set_command(p.command).map_err(anyhow::Error::msg)?;
    let states = ctx
        .transport
        .subscriber::<RobotState>(topics::ROBOT_STATE)?;
    let commands = ctx
        .transport
        .subscriber::<VelocityCommand>(topics::VELOCITY_COMMAND)?;
    let out = ctx
        .transport
        .publisher::<JointCommand>(topics::JOINT_COMMAND)?;
    log::info!(
        "{} loaded from {}",
        policy.spec.name,
        policy.net.file.display()
    );
    ctx.ready();
    let mut last_time: Option<u64> = None;
    let mut failure = None;
    event_loop(
        &[states.listener(), commands.listener()],
        Duration::from_millis(100),
        |_| {
            while let Ok(Some(c)) = commands.receive() {
                let cmd = [c.vx as f64, c.vy as f64, c.yaw_rate as f64];
                let before = policy.command();
                match policy.set_command(cmd) {
                    Ok(()) if policy.command() != before => {
                        log::info!("velocity command {:?}", policy.command())
                    }
                    Ok(()) => {}
                    Err(e) => log::warn!("{e}; keeping {:?}", policy.command()),
                }
            }
            loop {
                let state = match states.receive() {
                    Ok(Some(s)) => *s,
                    Ok(None) => break,
                    Err(e) => {
                        log::warn!("{e}");
                        continue;
                    }
                };
                let t0 = executor::monotonic_ns();
                // A state from before the last one: the robot was reset, start a new episode.
                if last_time.is_some_and(|t| state.robot_time_ns < t) {
                    policy.reset();
                }
                last_time = Some(state.robot_time_ns);
                match policy.step(&state) {
                    Ok(cmd) => {
                        if let Err(e) = out.publish_with(|c| {
                            let h = c.header;
                            *c = cmd;
                            c.header = h;
                        }) {
                            failure = Some(e);
                            return ControlFlow::Break(());
                        }
                        ctx.telemetry.record_compute(executor::monotonic_ns() - t0);
                    }
                    Err(e) => {
                        // No command this tick: the robot's command timeout takes over.
                        ctx.telemetry.set_health(NodeHealth::Warn, &e);
                        log::warn!("tick {}: {e}", state.tick);
                    }
                }
            }
            ctx.telemetry.maybe_publish(false);
            if signal::requested().is_some() {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        },
    )?;
    match failure {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}

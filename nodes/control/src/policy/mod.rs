//! `onnx-policy`: runs a third-party ONNX control policy (the holosoma G1 walker, or any policy
//! described by a policy config) at the control rate: `RobotState` (+ `VelocityCommand`) in,
//! `JointCommand` out, one command per state, so it works in realtime and in lockstep.

pub mod onnx;
pub mod spec;

use std::path::{Path, PathBuf};

use daji_msgs::{JointCommand, RobotState, NUM_JOINTS};
use daji_runtime::node::NodeContext;
use serde::Deserialize;

use nalgebra::{Quaternion, UnitQuaternion};

use crate::obs::{action_to_targets, position_command, projected_gravity, yaw_of, GaitPhase};
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};

use crate::controller::{ControllerNode, StatePorts};
use daji_runtime::wiring::Port;
pub use onnx::{ModelFileError, OnnxPolicy};
pub use spec::{PolicySpec, SpecError, Term};

/// Where a motion-tracking policy is in its clip.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ClipPhase {
    /// Ramping from the measured pose to the clip's first frame.
    Ramp,
    Run,
    /// Past the last frame: holding the final pose.
    Done,
}

/// State of a reference-carrying (motion-tracking) policy.
struct Tracking {
    spec: spec::ReferenceSpec,
    chain: crate::kinematics::Chain,
    motion0: [f32; 2 * NUM_JOINTS],
    quat0: [f32; 4],
    motion: [f32; 2 * NUM_JOINTS],
    quat: [f32; 4],
    frame: u64,
    phase: ClipPhase,
    ramp_start: Option<([f32; NUM_JOINTS], u64)>,
    robot_yaw: f64,
    motion_yaw: f64,
}

fn from_xyzw(q: [f32; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        q[3] as f64,
        q[0] as f64,
        q[1] as f64,
        q[2] as f64,
    ))
}

fn without_yaw(q: UnitQuaternion<f64>, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.0, 0.0, -yaw) * q
}

/// A policy ready to run: network, gains, pose, gait clock, clip state and its own buffers.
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
    tracking: Option<Tracking>,
    /// Joints the policy is shown at their default pose with zero velocity (their PD targets
    /// come from elsewhere: the composite teacher's scripted arms).
    hidden: [bool; NUM_JOINTS],
}

impl PolicyController {
    /// Loads a policy config and its ONNX model, checking shapes, joint order and gains.
    pub fn load(spec_file: &Path) -> anyhow::Result<Self> {
        let spec = PolicySpec::load(spec_file)?;
        let model = spec.model_path(spec_file);
        let mut inputs = vec![(spec.input.as_str(), spec.obs_len())];
        let mut outputs = vec![(spec.output.as_str(), NUM_JOINTS)];
        if let Some(r) = &spec.reference {
            inputs.push((r.time_input.as_str(), 1));
            outputs.extend([
                (r.joint_pos.as_str(), NUM_JOINTS),
                (r.joint_vel.as_str(), NUM_JOINTS),
                (r.quat_xyzw.as_str(), 4),
            ]);
        }
        let mut net = OnnxPolicy::load(&model, &inputs, &outputs)?;
        let merr = |m: String| ModelFileError {
            file: model.clone(),
            message: m,
        };
        let (kp, kd) = {
            let meta = |k: &str| net.metadata(k);
            spec.check_joint_order(&meta).map_err(merr)?;
            let kp = spec
                .resolve_gains(&spec.kp, &meta)
                .map_err(|m| merr(format!("kp: {m}")))?;
            let kd = spec
                .resolve_gains(&spec.kd, &meta)
                .map_err(|m| merr(format!("kd: {m}")))?;
            (kp, kd)
        };
        let tracking = match &spec.reference {
            None => None,
            Some(r) => {
                let urdf_json = net
                    .metadata(&r.urdf_metadata)
                    .ok_or_else(|| merr(format!("no metadata '{}'", r.urdf_metadata)))?;
                let urdf: String = serde_json::from_str(&urdf_json).unwrap_or(urdf_json);
                let chain = crate::kinematics::Chain::from_urdf(&urdf, &r.root_link, &r.body_link)
                    .map_err(merr)?;
                // The clip's first frame: the model's answer to frame 0 with an empty observation.
                let zeros = vec![0.0f32; spec.obs_len()];
                let (mut a, mut jp, mut jv, mut q) = (
                    [0.0f32; NUM_JOINTS],
                    [0.0f32; NUM_JOINTS],
                    [0.0f32; NUM_JOINTS],
                    [0.0f32; 4],
                );
                net.run(
                    &[
                        (spec.input.as_str(), &zeros),
                        (r.time_input.as_str(), &[0.0]),
                    ],
                    &mut [&mut a, &mut jp, &mut jv, &mut q],
                )
                .map_err(|m| merr(format!("first reference frame: {m}")))?;
                let mut motion0 = [0.0f32; 2 * NUM_JOINTS];
                motion0[..NUM_JOINTS].copy_from_slice(&jp);
                motion0[NUM_JOINTS..].copy_from_slice(&jv);
                Some(Tracking {
                    spec: r.clone(),
                    chain,
                    motion0,
                    quat0: q,
                    motion: motion0,
                    quat: q,
                    frame: 0,
                    phase: ClipPhase::Ramp,
                    ramp_start: None,
                    robot_yaw: 0.0,
                    motion_yaw: 0.0,
                })
            }
        };
        let gait = spec.gait_clock();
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
            tracking,
            hidden: [false; NUM_JOINTS],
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

    /// (kp, kd) per joint, as resolved from the config and the model's metadata.
    pub fn gains(&self) -> ([f32; NUM_JOINTS], [f32; NUM_JOINTS]) {
        (self.kp, self.kd)
    }

    pub fn default_q(&self) -> [f32; NUM_JOINTS] {
        self.default_q
    }

    pub fn action_scale(&self) -> [f32; NUM_JOINTS] {
        self.scale
    }

    pub fn command(&self) -> [f64; 3] {
        self.command
    }

    /// For a motion-tracking policy: the clip frame it is at, and whether the clip has started.
    pub fn clip_progress(&self) -> Option<(u64, bool)> {
        self.tracking
            .as_ref()
            .map(|t| (t.frame, t.phase != ClipPhase::Ramp))
    }

    /// The reference joint positions a tracking policy currently follows.
    pub fn reference_joint_pos(&self) -> Option<[f32; NUM_JOINTS]> {
        self.tracking
            .as_ref()
            .map(|t| std::array::from_fn(|i| t.motion[i]))
    }

    /// Back to the state of a fresh start (new episode).
    pub fn reset(&mut self) {
        self.last_action = [0.0; NUM_JOINTS];
        if self.spec.gait.is_some() {
            self.gait = self.spec.gait_clock();
        }
        if let Some(t) = self.tracking.as_mut() {
            t.motion = t.motion0;
            t.quat = t.quat0;
            t.frame = 0;
            t.phase = ClipPhase::Ramp;
            t.ramp_start = None;
        }
    }

    /// The observation vector for `state` (after advancing the gait clock), as the policy sees it.
    fn build_obs(&mut self, state: &RobotState) {
        if let Some(g) = self.gait.as_mut() {
            g.advance(self.command);
        }
        let grav = projected_gravity(state.imu.quat_wxyz);
        let phase = self.gait.as_ref().map_or([0.0; 2], |g| g.phase);
        let (motion, orientation) = match &self.tracking {
            None => ([0.0; 2 * NUM_JOINTS], [0.0; 6]),
            Some(t) => {
                let robot = without_yaw(
                    t.chain.orientation(state.imu.quat_wxyz, &state.joints.q),
                    t.robot_yaw,
                );
                let reference = without_yaw(from_xyzw(t.quat), t.motion_yaw);
                let r = (robot.inverse() * reference).to_rotation_matrix();
                let m = r.matrix();
                (
                    t.motion,
                    [
                        m[(0, 0)],
                        m[(0, 1)],
                        m[(1, 0)],
                        m[(1, 1)],
                        m[(2, 0)],
                        m[(2, 1)],
                    ]
                    .map(|v| v as f32),
                )
            }
        };
        let mut k = 0;
        for t in &self.spec.obs {
            let s = t.scale as f32;
            let mut put = |v: f32| {
                self.obs[k] = v * s;
                k += 1;
            };
            match t.term {
                Term::LastAction => self.last_action.iter().for_each(|&a| put(a)),
                Term::BaseAngVel => state.imu.gyro.iter().for_each(|&w| put(w)),
                Term::ProjectedGravity => grav.iter().for_each(|&g| put(g)),
                Term::JointPosRel => (0..NUM_JOINTS).for_each(|i| {
                    put(if self.hidden[i] {
                        0.0
                    } else {
                        state.joints.q[i] - self.default_q[i]
                    })
                }),
                Term::JointVel => (0..NUM_JOINTS).for_each(|i| {
                    put(if self.hidden[i] {
                        0.0
                    } else {
                        state.joints.dq[i]
                    })
                }),
                Term::CommandLinVelXy => self.command[..2].iter().for_each(|&c| put(c as f32)),
                Term::CommandYawRate => put(self.command[2] as f32),
                Term::GaitPhaseSin => phase.iter().for_each(|&p| put(p.sin() as f32)),
                Term::GaitPhaseCos => phase.iter().for_each(|&p| put(p.cos() as f32)),
                Term::ReferenceMotion => motion.iter().for_each(|&v| put(v)),
                Term::ReferenceOrientation => orientation.iter().for_each(|&v| put(v)),
            }
        }
    }

    /// One control step: observation, network, action post-processing → command for `state`.
    pub fn step(&mut self, state: &RobotState) -> Result<JointCommand, String> {
        if !state.is_finite() {
            return Err("non-finite robot state".into());
        }
        if let Some(t) = self.tracking.as_mut() {
            match t.phase {
                ClipPhase::Ramp => {
                    let (q0, t0) = *t
                        .ramp_start
                        .get_or_insert((state.joints.q, state.robot_time_ns));
                    let elapsed = state.robot_time_ns.saturating_sub(t0) as f64 / 1e9;
                    let a = if t.spec.start_ramp_s > 0.0 {
                        (elapsed / t.spec.start_ramp_s).min(1.0)
                    } else {
                        1.0
                    } as f32;
                    let target: [f32; NUM_JOINTS] =
                        std::array::from_fn(|i| q0[i] + a * (t.motion0[i] - q0[i]));
                    if a >= 1.0 {
                        // The clip starts now; from here its heading and the robot's are aligned.
                        t.phase = ClipPhase::Run;
                        t.robot_yaw =
                            yaw_of(t.chain.orientation(state.imu.quat_wxyz, &state.joints.q));
                        t.motion_yaw = yaw_of(from_xyzw(t.quat0));
                        self.last_action = [0.0; NUM_JOINTS];
                    }
                    return Ok(position_command(state, &target, &self.kp, &self.kd));
                }
                ClipPhase::Done => {
                    let hold: [f32; NUM_JOINTS] = std::array::from_fn(|i| t.motion[i]);
                    return Ok(position_command(state, &hold, &self.kp, &self.kd));
                }
                ClipPhase::Run => {}
            }
        }
        self.build_obs(state);
        match self.tracking.as_mut() {
            None => self.net.run(
                &[(self.spec.input.as_str(), &self.obs)],
                &mut [&mut self.action],
            )?,
            Some(t) => {
                let (mut jp, mut jv, mut q) =
                    ([0.0f32; NUM_JOINTS], [0.0f32; NUM_JOINTS], [0.0f32; 4]);
                let frame = [t.frame as f32];
                self.net.run(
                    &[
                        (self.spec.input.as_str(), &self.obs),
                        (t.spec.time_input.as_str(), &frame),
                    ],
                    &mut [&mut self.action, &mut jp, &mut jv, &mut q],
                )?;
                t.motion[..NUM_JOINTS].copy_from_slice(&jp);
                t.motion[NUM_JOINTS..].copy_from_slice(&jv);
                t.quat = q;
                t.frame += 1;
                if t.frame >= t.spec.frames {
                    t.phase = ClipPhase::Done;
                }
            }
        }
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

    /// The next observation's last action: joints `0..n` take the raw action that would give
    /// the joint targets `q` (clipped); the rest keep the policy's own. For a policy that
    /// labels states another controller drives, so it sees the action that was executed.
    pub fn executed_targets(&mut self, q: &[f32; NUM_JOINTS], n: usize) {
        let clip = self.spec.action_clip as f32;
        let n = n.min(NUM_JOINTS);
        for (((l, q), d), s) in self.last_action[..n]
            .iter_mut()
            .zip(&q[..n])
            .zip(&self.default_q)
            .zip(&self.scale)
        {
            let a = (q - d) / s;
            *l = if a.is_finite() {
                a.clamp(-clip, clip)
            } else {
                0.0
            };
        }
    }

    /// Shows `mask`ed joints to the policy at their default pose, at rest.
    pub fn hide_joints(&mut self, mask: [bool; NUM_JOINTS]) {
        self.hidden = mask;
    }

    /// The raw action of the last step (before clipping, scaling and the default pose).
    pub fn raw_action(&self) -> &[f32; NUM_JOINTS] {
        &self.action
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

pub const POLICY: NodeKind = node_kind::<ControllerNode<PolicyController>>(
    "onnx-policy",
    "runs an ONNX control policy described by a policy config (holosoma G1 walker, …)",
);

impl Node for ControllerNode<PolicyController> {
    type Params = PolicyParams;
    type Ports = StatePorts;

    fn ports(_: &Self::Params) -> Vec<Port> {
        StatePorts::declared()
    }

    /// Loads the policy (config, ONNX model, shapes), so a bad one fails `daji launch`.
    fn check(p: &PolicyParams, graph_dir: &Path) -> Result<(), ParamError> {
        PolicyController::load(&graph_dir.join(&p.policy))
            .map(drop)
            .map_err(|e| ParamError::new("policy", format!("{e:#}")))
    }

    fn setup(p: PolicyParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, StatePorts)> {
        let dir = daji_runtime::kind::graph_dir(&ctx.graph.file);
        let mut policy = PolicyController::load(&dir.join(&p.policy))?;
        policy.set_command(p.command).map_err(anyhow::Error::msg)?;
        log::info!(
            "{} loaded from {}",
            policy.spec.name,
            policy.net.file.display()
        );
        Ok((ControllerNode::new(policy), StatePorts::open(ctx)?))
    }

    fn trigger<'p>(&self, ports: &'p StatePorts) -> Trigger<'p> {
        ports.trigger()
    }

    fn step(&mut self, ports: &StatePorts, step: &mut Step) -> anyhow::Result<()> {
        self.answer(ports, step)
    }
}

impl crate::controller::Controller for PolicyController {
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
}

//! The `act` node's parameters (`params` of a graph file) and their checks.

use std::path::PathBuf;

use daji_runtime::config::parse_params;
use serde::Deserialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Trigger {
    Periodic,
    State,
}

fn default_urdf() -> PathBuf {
    daji_msgs::assets::g1_urdf()
}

/// Weight precision of the deployment network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    F32,
    /// Half-precision weights, f32 arithmetic (AVX-512 or AVX2 + F16C; f32 elsewhere).
    F16,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActParams {
    /// The model's manifest (or its folder), relative to the graph file.
    pub model: PathBuf,
    /// Joint limits come from this URDF, relative to the graph file.
    #[serde(default = "default_urdf")]
    pub urdf: PathBuf,
    #[serde(default = "periodic")]
    pub trigger: Trigger,
    #[serde(default = "f16")]
    pub precision: Precision,
    /// Rate limit of every target, rad/s.
    #[serde(default = "ten")]
    pub max_joint_speed: f32,
    /// Kept inside the URDF limits, rad.
    #[serde(default)]
    pub limit_margin: f32,
    /// How far past a URDF limit a PD target may go, rad. A position-controlled joint held
    /// against gravity near a limit needs its target beyond it: the teacher's T-pose holds the
    /// shoulder roll at ~1.9 rad (limit 2.25) with targets up to 2.46. At the limit the PD
    /// then presses with at most kp·overshoot (4.3 N·m on the G1's arms at 0.3 rad).
    #[serde(default = "overshoot")]
    pub limit_overshoot: f32,
    #[serde(default = "hundred")]
    pub state_timeout_ms: u64,
    #[serde(default = "hundred")]
    pub intent_grace_ms: u64,
    #[serde(default)]
    pub wait_for_intent_ms: u64,
    /// kd of damping and e-stop commands.
    #[serde(default = "two")]
    pub damping_kd: f32,
    /// Seed of the DDIM start noise x_T (drawn per tick from seed and state tick, so a
    /// replay of the same states gives the same commands).
    #[serde(default)]
    pub noise_seed: u64,
    /// The observation's compliance flags.
    #[serde(default)]
    pub compliance: [f32; 3],
    /// One of a hot-standby pair on the same topics (see [`hot_standby`]): publishes only while
    /// no other Act does, takes over when the active one misses a state. Needs `trigger = "state"`.
    #[serde(default)]
    pub hot_standby: bool,
    /// How much later than the active Act's usual answer the standby takes over, ms.
    #[serde(default = "three")]
    pub takeover_margin_ms: f32,
    /// The active member of a hot-standby pair reads the weights into cache this long before
    /// each predicted state arrival (see [`prewarm`]); 0 = never.
    #[serde(default = "thousand")]
    pub prewarm_us: u64,
}

fn thousand() -> u64 {
    1000
}

fn f16() -> Precision {
    Precision::F16
}
fn periodic() -> Trigger {
    Trigger::Periodic
}
fn ten() -> f32 {
    10.0
}
fn overshoot() -> f32 {
    0.3
}
fn hundred() -> u64 {
    100
}
fn two() -> f32 {
    2.0
}
fn three() -> f32 {
    3.0
}

impl ActParams {
    /// The node's defaults for `model` (what a graph file with only `model` gets).
    pub fn new(model: PathBuf) -> Self {
        Self {
            model,
            urdf: default_urdf(),
            trigger: periodic(),
            precision: f16(),
            max_joint_speed: ten(),
            limit_margin: 0.0,
            limit_overshoot: overshoot(),
            state_timeout_ms: hundred(),
            intent_grace_ms: hundred(),
            wait_for_intent_ms: 0,
            damping_kd: two(),
            noise_seed: 0,
            compliance: [0.0; 3],
            hot_standby: false,
            takeover_margin_ms: three(),
            prewarm_us: thousand(),
        }
    }

    pub fn check(&self) -> Result<(), (String, String)> {
        if !(self.max_joint_speed.is_finite() && self.max_joint_speed > 0.0) {
            return Err((
                "max_joint_speed".into(),
                format!("expected rad/s > 0, found {}", self.max_joint_speed),
            ));
        }
        if !(self.limit_margin.is_finite() && (0.0..0.5).contains(&self.limit_margin)) {
            return Err((
                "limit_margin".into(),
                format!("expected 0 ≤ rad < 0.5, found {}", self.limit_margin),
            ));
        }
        if !(self.limit_overshoot.is_finite() && (0.0..0.5).contains(&self.limit_overshoot)) {
            return Err((
                "limit_overshoot".into(),
                format!("expected 0 ≤ rad < 0.5, found {}", self.limit_overshoot),
            ));
        }
        if !(self.damping_kd.is_finite() && self.damping_kd >= 0.0) {
            return Err((
                "damping_kd".into(),
                format!("expected ≥ 0, found {}", self.damping_kd),
            ));
        }
        if self.state_timeout_ms == 0 {
            return Err(("state_timeout_ms".into(), "expected > 0".into()));
        }
        if self.compliance.iter().any(|v| !v.is_finite()) {
            return Err(("compliance".into(), "expected finite values".into()));
        }
        if self.hot_standby && (self.trigger != Trigger::State || self.wait_for_intent_ms > 0) {
            return Err((
                "hot_standby".into(),
                "a hot-standby pair answers each state as it arrives: it needs trigger = \"state\" \
                 and wait_for_intent_ms = 0"
                    .into(),
            ));
        }
        if self.prewarm_us > 5000 {
            return Err((
                "prewarm_us".into(),
                format!("expected at most 5000 µs, found {}", self.prewarm_us),
            ));
        }
        if !(self.takeover_margin_ms.is_finite() && (0.5..=15.0).contains(&self.takeover_margin_ms))
        {
            return Err((
                "takeover_margin_ms".into(),
                format!(
                    "expected 0.5 ≤ ms ≤ 15 (inside one 20 ms period), found {}",
                    self.takeover_margin_ms
                ),
            ));
        }
        Ok(())
    }
}

/// Parameters of a graph's `act` node, for in-process tools (eval, bench).
pub fn graph_act_params(
    graph: &daji_runtime::config::Graph,
    name: Option<&str>,
) -> anyhow::Result<(ActParams, PathBuf)> {
    let (index, node) = graph
        .config
        .nodes
        .iter()
        .enumerate()
        .find(|(_, n)| name.map_or(n.kind == "act", |x| n.name == x))
        .ok_or_else(|| anyhow::anyhow!("{}: no act node", graph.file.display()))?;
    let p: ActParams = parse_params(&graph.file, index, &node.params)?;
    Ok((p, daji_runtime::kind::graph_dir(&graph.file).to_path_buf()))
}

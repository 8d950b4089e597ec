//! The evaluation harness: lockstep rollouts of a controller on the simulated G1, measured the
//! way the paper's tables are — success and falls, velocity tracking, jerk, latency.

use std::time::Instant;

use daji_msgs::RobotState;
use daji_sim::{G1Sim, SimConfig};
use serde::Serialize;

use crate::evaluated::Evaluated;
use daji_control::obs::{projected_gravity, yaw};

/// A scripted command sequence: (start time s, [vx, vy, yaw rate]).
#[derive(Debug, Clone, Serialize)]
pub struct Scenario {
    pub name: String,
    pub segments: Vec<(f64, [f64; 3])>,
    /// A scripted behaviour reference (commands and arm gestures) the controller follows;
    /// its commands are also `segments`.
    #[serde(skip)]
    pub reference: Option<std::sync::Arc<crate::teacher::Reference>>,
}

impl Scenario {
    pub fn constant(name: &str, cmd: [f64; 3]) -> Self {
        Self {
            name: name.into(),
            segments: vec![(0.0, cmd)],
            reference: None,
        }
    }

    /// A scenario that follows a behaviour reference.
    pub fn from_reference(name: &str, r: std::sync::Arc<crate::teacher::Reference>) -> Self {
        Self {
            name: name.into(),
            segments: r
                .script
                .segments
                .iter()
                .map(|(t, b)| (*t, b.command))
                .collect(),
            reference: Some(r),
        }
    }

    /// The built-in scenarios by name.
    pub fn builtin(name: &str) -> Option<Self> {
        Some(match name {
            "stand" => Self::constant(name, [0.0, 0.0, 0.0]),
            // No velocity command: for tracking policies that follow their own reference clip.
            "dance" => Self::constant(name, [0.0, 0.0, 0.0]),
            "forward" => Self::constant(name, [0.5, 0.0, 0.0]),
            "backward" => Self::constant(name, [-0.3, 0.0, 0.0]),
            "turn" => Self::constant(name, [0.0, 0.0, 0.5]),
            "circle" => Self::constant(name, [0.4, 0.0, 0.4]),
            "sidestep" => Self::constant(name, [0.0, 0.3, 0.0]),
            "switch" => Self {
                name: name.into(),
                segments: vec![
                    (0.0, [0.5, 0.0, 0.0]),
                    (7.0, [0.0, 0.0, 0.5]),
                    (14.0, [0.0, 0.0, 0.0]),
                ],
                reference: None,
            },
            _ => return None,
        })
    }

    pub const BUILTIN: [&'static str; 7] = [
        "stand", "forward", "backward", "turn", "circle", "sidestep", "switch",
    ];

    fn command_at(&self, t: f64) -> [f64; 3] {
        self.segments
            .iter()
            .rev()
            .find(|(s, _)| t + 1e-9 >= *s)
            .map_or([0.0; 3], |(_, c)| *c)
    }
}

/// Termination thresholds (the paper's body-height and gravity-direction criteria).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FallCriteria {
    /// Pelvis below this height (m) is a fall.
    pub min_height: f64,
    /// Projected gravity z above this (less upright than ~37° tilt) is a fall.
    pub max_gravity_z: f64,
}

impl Default for FallCriteria {
    fn default() -> Self {
        Self {
            min_height: 0.5,
            max_gravity_z: -0.8,
        }
    }
}

impl FallCriteria {
    /// Whether `state` counts as fallen (needs the simulator's privileged base pose).
    pub fn fallen(&self, state: &RobotState) -> bool {
        let g = projected_gravity(state.imu.quat_wxyz);
        (state.privileged.base_pos[2] as f64) < self.min_height || g[2] as f64 > self.max_gravity_z
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct RolloutResult {
    pub scenario: String,
    pub seed: u64,
    pub fell: bool,
    /// Robot time of the fall, s.
    pub fall_time_s: Option<f64>,
    /// Mean achieved (vx, vy) in the heading frame and yaw rate, over each segment after its
    /// first `settle_s` seconds (time-weighted over segments), and the commanded values.
    /// None when the rollout is shorter than `settle_s` after its last command change.
    pub achieved: Option<[f64; 3]>,
    pub commanded: [f64; 3],
    /// Paper's jerk metrics on joint positions (rad per tick³), whole rollout after the first
    /// `settle_s` (the reset transient is not the controller's smoothness).
    pub peak_jerk: f64,
    pub mean_jerk: f64,
    /// The same, within ±0.5 s of command switches (None without switches).
    pub switch_peak_jerk: Option<f64>,
    pub switch_mean_jerk: Option<f64>,
    /// Tracking controllers: mean |q − q_ref| over joints and ticks (rad), and local MPJPE
    /// (mean body-position error with the pelvis at the origin, m) against the reference.
    pub joint_error_rad: Option<f64>,
    pub local_mpjpe_m: Option<f64>,
    /// Behaviour references: mean |q − q_ref| over the 14 arm joints and ticks (rad), and the
    /// mean velocity tracking error ‖(vx, vy, yaw rate) − command‖ after `settle_s`.
    pub arm_error_rad: Option<f64>,
    pub velocity_error: Option<f64>,
    /// Behaviour references with a gesture: cosine similarity of the achieved hand
    /// trajectory with the scripted one (both hands, pelvis frame, displacement from the
    /// default pose), at the best lag within ±1 s.
    pub hand_correlation: Option<f64>,
    /// Single-behaviour references: whether the behaviour was done ([`behaviour_accuracy`]).
    pub accurate: Option<bool>,
    /// Controller step time, µs.
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    /// Language-driven controllers: every instruction given, (robot time s, text), so that a
    /// report can tell which phrasing a rollout was told.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub instructions: Vec<(f64, String)>,
    /// Those the understanding check refused.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub refused: Vec<(f64, String)>,
    /// Behaviour sequences: each segment scored on its own (streaming rollouts).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub segments: Vec<crate::segments::SegmentResult>,
}

/// Whether rollout `r` of behaviour `b` did it: no fall; walking behaviours (and standing)
/// at the commanded velocity, gestures with the hand trajectory correlated with the script
/// (the thresholds in `scoring`).
pub fn behaviour_accuracy(b: &crate::teacher::Behaviour, r: &RolloutResult) -> bool {
    crate::scoring::did_behaviour(b, r.fell, r.achieved, r.hand_correlation)
}

/// Jerk magnitudes ‖x_{t+3} − 3x_{t+2} + 3x_{t+1} − x_t‖₂ of a joint-position sequence.
pub fn jerks(q: &[[f32; daji_msgs::NUM_JOINTS]]) -> Vec<f64> {
    q.windows(4)
        .map(|w| {
            (0..daji_msgs::NUM_JOINTS)
                .map(|i| {
                    let j = w[3][i] as f64 - 3.0 * w[2][i] as f64 + 3.0 * w[1][i] as f64
                        - w[0][i] as f64;
                    j * j
                })
                .sum::<f64>()
                .sqrt()
        })
        .collect()
}

pub struct RolloutOptions {
    pub seconds: f64,
    /// Time after each command change before tracking is measured, s.
    pub settle_s: f64,
    pub fall: FallCriteria,
    /// Stop at the first fall.
    pub stop_on_fall: bool,
}

impl Default for RolloutOptions {
    fn default() -> Self {
        Self {
            seconds: 20.0,
            settle_s: 3.0,
            fall: FallCriteria::default(),
            stop_on_fall: true,
        }
    }
}

/// One lockstep rollout; `on_state` sees every state (rendering, recording).
pub fn rollout(
    sim_cfg: &SimConfig,
    base_dir: &std::path::Path,
    controller: &mut dyn Evaluated,
    scenario: &Scenario,
    seed: u64,
    opts: &RolloutOptions,
    on_state: &mut dyn FnMut(&RobotState),
) -> anyhow::Result<RolloutResult> {
    let cfg = SimConfig {
        seed,
        ..sim_cfg.clone()
    };
    let mut sim = G1Sim::new(&cfg, base_dir)?;
    let mut bodies =
        daji_sim::LocalBodies::new(std::sync::Arc::clone(sim.model()), sim.map().clone());
    let (mut jerr, mut mpjpe, mut n_ref) = (0.0f64, 0.0f64, 0usize);
    controller.reset();
    if let Some(r) = &scenario.reference {
        controller.follow(r).map_err(anyhow::Error::msg)?;
    }
    let (mut arm_err, mut n_arm) = (0.0f64, 0usize);
    // Hand trajectories (achieved, scripted) for gesture references.
    let hand_ids = match (
        bodies.body_index("left_wrist_yaw_link"),
        bodies.body_index("right_wrist_yaw_link"),
    ) {
        (Some(l), Some(r)) => Some((l, r)),
        _ => None,
    };
    let gesture = scenario
        .reference
        .as_ref()
        .is_some_and(|r| r.script.segments.iter().any(|(_, b)| b.gesture.is_some()));
    let hand = |arms: &[f32], bodies: &mut daji_sim::LocalBodies| -> [f64; 6] {
        let mut q = [0.0f32; daji_msgs::NUM_JOINTS];
        q[crate::teacher::ARM_START..crate::teacher::ARM_START + crate::teacher::ARM_JOINTS]
            .copy_from_slice(arms);
        let mut p = Vec::new();
        bodies.positions(&q, &mut p);
        let (l, r) = hand_ids.unwrap_or((0, 0));
        [p[l][0], p[l][1], p[l][2], p[r][0], p[r][1], p[r][2]]
    };
    let hand0 = match (&scenario.reference, hand_ids) {
        (Some(r), Some(_)) if gesture => Some(hand(r.default_arms(), &mut bodies)),
        _ => None,
    };
    let (mut hands_got, mut hands_ref) = (Vec::new(), Vec::new());
    let (mut vel_err, mut n_vel) = (0.0f64, 0usize);
    let dt = cfg.physics_dt * cfg.decimation as f64;
    let ticks = (opts.seconds / dt).round() as usize;
    let mut state = sim.state();
    let mut qs = Vec::with_capacity(ticks + 1);
    let mut latency = Vec::with_capacity(ticks);
    let mut fall_time = None;
    let mut fall_tick = None;
    let mut body_velocity = Vec::with_capacity(ticks);
    // Tracking accumulators per segment window: Σ body-frame velocity, Σ yaw rate, samples.
    let (mut acc, mut cmd_acc, mut n_acc) = ([0.0f64; 3], [0.0f64; 3], 0usize);
    let mut prev_yaw = yaw(state.privileged.base_quat_wxyz);
    let mut current = scenario.command_at(0.0);
    controller
        .set_command(current)
        .map_err(anyhow::Error::msg)?;
    let mut seg_start = 0.0;
    let mut switches = Vec::new();
    on_state(&state);
    qs.push(state.joints.q);
    for k in 0..ticks {
        let t = k as f64 * dt;
        let cmd = scenario.command_at(t);
        if cmd != current {
            current = cmd;
            controller.set_command(cmd).map_err(anyhow::Error::msg)?;
            seg_start = t;
            switches.push(k);
        }
        let t0 = Instant::now();
        let c = controller.step(&state).map_err(anyhow::Error::msg)?;
        latency.push(t0.elapsed().as_nanos() as u64);
        let reference_before = controller.reference();
        sim.tick(Some(&c), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
        on_state(&state);
        qs.push(state.joints.q);
        // The reference the controller answered this state with is for the next state: compare
        // the state reached with the reference it was driven towards.
        if let Some(r) = reference_before {
            jerr += (0..daji_msgs::NUM_JOINTS)
                .map(|i| (state.joints.q[i] - r[i]).abs() as f64)
                .sum::<f64>()
                / daji_msgs::NUM_JOINTS as f64;
            mpjpe += bodies.mpjpe(&state.joints.q, &r);
            n_ref += 1;
        }

        if let Some(r) = &scenario.reference {
            let a = &r.arms[(k + 1).min(r.ticks())];
            arm_err += (0..crate::teacher::ARM_JOINTS)
                .map(|i| (state.joints.q[crate::teacher::ARM_START + i] - a[i]).abs() as f64)
                .sum::<f64>()
                / crate::teacher::ARM_JOINTS as f64;
            n_arm += 1;
            if let Some(h0) = hand0 {
                let arms = &state.joints.q[crate::teacher::ARM_START
                    ..crate::teacher::ARM_START + crate::teacher::ARM_JOINTS];
                let (g, w) = (hand(arms, &mut bodies), hand(a, &mut bodies));
                hands_got.push(std::array::from_fn(|i| g[i] - h0[i]));
                hands_ref.push(std::array::from_fn(|i| w[i] - h0[i]));
            }
        }
        let p = &state.privileged;
        let y = yaw(p.base_quat_wxyz);
        let mut dy = y - prev_yaw;
        dy = (dy + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        prev_yaw = y;
        let (vx, vy) = (p.base_lin_vel[0] as f64, p.base_lin_vel[1] as f64);
        let (s, c) = y.sin_cos();
        let b = [c * vx + s * vy, -s * vx + c * vy, dy / dt];
        body_velocity.push(b);
        if t - seg_start >= opts.settle_s {
            for i in 0..3 {
                acc[i] += b[i];
            }
            vel_err += (0..3)
                .map(|i| (b[i] - current[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            n_vel += 1;
            for i in 0..3 {
                cmd_acc[i] += current[i];
            }
            n_acc += 1;
        }
        if opts.fall.fallen(&state) && fall_time.is_none() {
            fall_time = Some((k + 1) as f64 * dt);
            fall_tick = Some(k);
            if opts.stop_on_fall {
                break;
            }
        }
    }
    let j = jerks(&qs);
    let skip = ((opts.settle_s / dt) as usize).min(j.len());
    let (pj, mj) = crate::scoring::peak_mean(&j[skip..]);
    let (spj, smj) = if switches.is_empty() {
        (None, None)
    } else {
        let w = (0.5 / dt) as usize;
        let near: Vec<f64> = j
            .iter()
            .enumerate()
            .filter(|(i, _)| switches.iter().any(|&s| i + w >= s && *i <= s + w))
            .map(|(_, v)| *v)
            .collect();
        let (a, b) = crate::scoring::peak_mean(&near);
        (Some(a), Some(b))
    };
    latency.sort_unstable();
    let pct = |q: f64| daji_runtime::telemetry::percentile(&latency, q) as f64 / 1e3;
    let n = n_acc as f64;
    let hand_correlation =
        crate::scoring::best_lag_similarity(&hands_got, &hands_ref, (1.0 / dt) as usize);
    let mut result = RolloutResult {
        scenario: scenario.name.clone(),
        seed,
        fell: fall_time.is_some(),
        fall_time_s: fall_time,
        achieved: (n_acc > 0).then(|| acc.map(|a| a / n)),
        commanded: if n_acc > 0 {
            cmd_acc.map(|a| a / n)
        } else {
            current
        },
        peak_jerk: pj,
        mean_jerk: mj,
        switch_peak_jerk: spj,
        switch_mean_jerk: smj,
        joint_error_rad: (n_ref > 0).then(|| jerr / n_ref as f64),
        local_mpjpe_m: (n_ref > 0).then(|| mpjpe / n_ref as f64),
        arm_error_rad: (n_arm > 0).then(|| arm_err / n_arm as f64),
        velocity_error: (scenario.reference.is_some() && n_vel > 0).then(|| vel_err / n_vel as f64),
        hand_correlation,
        accurate: None,
        latency_p50_us: pct(0.5),
        latency_p99_us: pct(0.99),
        instructions: controller.instructions(),
        refused: controller.refused(),
        segments: Vec::new(),
    };
    if let Some(r) = &scenario.reference {
        if let [(_, b)] = r.script.segments.as_slice() {
            result.accurate = Some(behaviour_accuracy(b, &result));
        } else {
            let trace = crate::segments::Trace {
                dt,
                settle_s: opts.settle_s,
                fall_tick,
                body_velocity: &body_velocity,
                jerk: &j,
                hands: gesture.then_some((&hands_got[..], &hands_ref[..])),
            };
            result.segments = crate::segments::score(&r.script, &trace);
        }
    }
    Ok(result)
}

/// Per-scenario aggregate over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub rollouts: usize,
    pub success_pct: f64,
    pub fall_pct: f64,
    pub commanded: [f64; 3],
    pub achieved: Option<[f64; 3]>,
    pub peak_jerk: f64,
    pub mean_jerk: f64,
    pub switch_peak_jerk: Option<f64>,
    pub switch_mean_jerk: Option<f64>,
    pub joint_error_rad: Option<f64>,
    pub local_mpjpe_m: Option<f64>,
    pub arm_error_rad: Option<f64>,
    pub velocity_error: Option<f64>,
    pub hand_correlation: Option<f64>,
    /// Share of rollouts that did their behaviour (single-behaviour references), or of
    /// segments (behaviour sequences).
    pub accuracy_pct: Option<f64>,
    /// Rollouts that moved against the commanded direction ([`crate::scoring::opposite_direction`]).
    pub opposite: usize,
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
}

pub fn summarize(results: &[RolloutResult]) -> Vec<Summary> {
    let mut names: Vec<&str> = Vec::new();
    for r in results {
        if !names.contains(&r.scenario.as_str()) {
            names.push(&r.scenario);
        }
    }
    names
        .into_iter()
        .map(|name| {
            let rs: Vec<&RolloutResult> = results.iter().filter(|r| r.scenario == name).collect();
            let n = rs.len() as f64;
            let mean = |f: &dyn Fn(&RolloutResult) -> f64| rs.iter().map(|r| f(r)).sum::<f64>() / n;
            let mean_opt = |f: &dyn Fn(&RolloutResult) -> Option<f64>| {
                let v: Vec<f64> = rs.iter().filter_map(|r| f(r)).collect();
                (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
            };
            let falls = rs.iter().filter(|r| r.fell).count() as f64;
            Summary {
                scenario: name.to_string(),
                rollouts: rs.len(),
                success_pct: 100.0 * (n - falls) / n,
                fall_pct: 100.0 * falls / n,
                commanded: std::array::from_fn(|i| mean(&|r| r.commanded[i])),
                achieved: {
                    let v: Vec<[f64; 3]> = rs.iter().filter_map(|r| r.achieved).collect();
                    (!v.is_empty()).then(|| {
                        std::array::from_fn(|i| {
                            v.iter().map(|a| a[i]).sum::<f64>() / v.len() as f64
                        })
                    })
                },
                peak_jerk: rs.iter().map(|r| r.peak_jerk).fold(0.0, f64::max),
                mean_jerk: mean(&|r| r.mean_jerk),
                switch_peak_jerk: mean_opt(&|r| r.switch_peak_jerk),
                switch_mean_jerk: mean_opt(&|r| r.switch_mean_jerk),
                joint_error_rad: mean_opt(&|r| r.joint_error_rad),
                local_mpjpe_m: mean_opt(&|r| r.local_mpjpe_m),
                arm_error_rad: mean_opt(&|r| r.arm_error_rad),
                velocity_error: mean_opt(&|r| r.velocity_error),
                hand_correlation: mean_opt(&|r| r.hand_correlation),
                accuracy_pct: mean_opt(&|r| match r.accurate {
                    Some(a) => Some(if a { 100.0 } else { 0.0 }),
                    None if !r.segments.is_empty() => {
                        Some(crate::segments::switch_jerk(&r.segments).accuracy_pct)
                    }
                    None => None,
                }),
                opposite: rs
                    .iter()
                    .filter(|r| {
                        r.segments.is_empty()
                            && crate::scoring::opposite_direction(r.commanded, r.achieved)
                    })
                    .count(),
                latency_p50_us: mean(&|r| r.latency_p50_us),
                latency_p99_us: rs.iter().map(|r| r.latency_p99_us).fold(0.0, f64::max),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jerk_of_a_cubic_is_constant_and_of_a_line_is_zero() {
        let line: Vec<[f32; 29]> = (0..10).map(|t| [t as f32 * 0.1; 29]).collect();
        assert!(jerks(&line).iter().all(|j| j.abs() < 1e-5));
        let cubic: Vec<[f32; 29]> = (0..10).map(|t| [(t * t * t) as f32 * 0.001; 29]).collect();
        // Third difference of t³ is 6 per joint → ‖·‖ = 6·0.001·√29.
        for j in jerks(&cubic) {
            assert!((j - 0.006 * 29f64.sqrt()).abs() < 1e-4, "{j}");
        }
    }

    #[test]
    fn scenarios_switch_commands_at_their_times() {
        let s = Scenario::builtin("switch").unwrap();
        assert_eq!(s.command_at(0.0), [0.5, 0.0, 0.0]);
        assert_eq!(s.command_at(7.0), [0.0, 0.0, 0.5]);
        assert_eq!(s.command_at(20.0), [0.0, 0.0, 0.0]);
        assert!(Scenario::builtin("moonwalk").is_none());
    }
}

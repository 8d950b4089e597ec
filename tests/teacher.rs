//! The pretrained holosoma walker as an ONNX policy node: walking in the graph, policy-file
//! errors, and the evaluation harness.

mod common;

use std::path::PathBuf;
use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use daji_msgs::RobotState;
use daji_runtime::transport::{topics, Transport};

fn walk_policy() -> PathBuf {
    repo().join("configs/policies/holosoma_g1_walk.toml")
}

fn graph_text(graph: &str, mode: &str, policy: &std::path::Path) -> String {
    format!(
        "{}[[node]]\nname = \"walker\"\nkind = \"onnx-policy\"\ndepends_on = [\"sim\"]\nrespawn = \"never\"\nparams = {{ policy = \"{}\" }}\n",
        sim_graph_head(graph, mode),
        policy.display()
    )
}

#[test]
fn lockstep_walker_follows_a_published_velocity_command_for_20_s() {
    let graph = unique_graph("walk");
    let _clean = CleanGraph(graph.clone());
    let file = write_graph(&graph, &graph_text(&graph, "lockstep", &walk_policy()));
    let t = Transport::new(&graph, "test-observer").unwrap();
    let sub = t.subscriber::<RobotState>(topics::ROBOT_STATE).unwrap();
    let mut run = Launched::start(&file, &[]);
    assert!(
        run.wait_for("walker is ready", Duration::from_secs(60))
            .is_some(),
        "{}",
        run.output()
    );

    // Standing first; then a velocity command on the topic, as a user would send it.
    let mut states: Vec<RobotState> = Vec::new();
    let observe = |until: u64, states: &mut Vec<RobotState>| {
        let deadline = Instant::now() + Duration::from_secs(60);
        while states.last().is_none_or(|s| s.tick < until) && Instant::now() < deadline {
            sub.wait(Duration::from_millis(20));
            while let Ok(Some(s)) = sub.receive() {
                if states.last().is_none_or(|l| s.tick > l.tick) {
                    states.push(*s);
                }
            }
        }
    };
    observe(50, &mut states);
    let mut send = daji()
        .args([
            "send",
            "velocity",
            "0.5",
            "0",
            "0",
            "--graph",
            &graph,
            "--repeat-for",
            "0",
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // The lockstep sim runs on while `daji send` starts (on a fast machine, more than the
    // 24 s measured below): keep observing until it has sent, and count from there.
    let sent = loop {
        if let Some(status) = send.try_wait().unwrap() {
            break status;
        }
        let next = states.last().unwrap().tick + 1;
        observe(next, &mut states);
    };
    assert!(sent.success());
    let sent_at = states.last().unwrap().tick;
    observe(sent_at + 1200, &mut states);
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
    assert!(
        run.output().contains("velocity command [0.5, 0.0, 0.0]"),
        "{}",
        run.output()
    );

    let last = states.last().unwrap();
    assert!(last.tick >= sent_at + 1200, "reached tick {}", last.tick);
    let low = states
        .iter()
        .map(|s| s.privileged.base_pos[2])
        .fold(f32::INFINITY, f32::min);
    assert!(low > 0.6, "the robot stayed up: lowest pelvis {low} m");
    // Forward speed from 3 s after the command to 20 s later: distance / time along x.
    let a = states.iter().find(|s| s.tick >= sent_at + 150).unwrap();
    let b = states
        .iter()
        .rev()
        .find(|s| s.tick <= sent_at + 1150)
        .unwrap();
    let v = (b.privileged.base_pos[0] - a.privileged.base_pos[0]) as f64
        / ((b.tick - a.tick) as f64 * 0.02);
    assert!(v >= 0.6 * 0.5, "forward {v:.3} m/s at a 0.5 m/s command");
    assert!(v <= 0.6, "not running away: {v:.3} m/s");
}

fn policy_variant(tag: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(walk_policy()).unwrap();
    let onnx = repo()
        .join(".deps/holosoma/wheel/holosoma_inference/models/loco/g1_29dof/ppo_g1_29dof.onnx");
    let text = text.replace(
        "../../.deps/holosoma/wheel/holosoma_inference/models/loco/g1_29dof/ppo_g1_29dof.onnx",
        &onnx.display().to_string(),
    );
    let dir = std::env::temp_dir().join("daji-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("policy-{tag}-{}.toml", std::process::id()));
    std::fs::write(&p, edit(text)).unwrap();
    p
}

fn check_fails(tag: &str, policy: &std::path::Path) -> String {
    let graph = unique_graph(tag);
    let file = write_graph(&graph, &graph_text(&graph, "lockstep", policy));
    let out = daji().arg("check").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("key `node[1].params.policy`"), "{err}");
    err
}

#[test]
fn missing_or_malformed_onnx_files_are_named() {
    let e = check_fails(
        "nofile",
        &policy_variant("nofile", |t| t.replace("ppo_g1_29dof.onnx", "nope.onnx")),
    );
    assert!(e.contains("nope.onnx: ONNX model file not found"), "{e}");

    let junk = std::env::temp_dir().join(format!("daji-junk-{}.onnx", std::process::id()));
    std::fs::write(&junk, b"this is not an onnx model").unwrap();
    let e = check_fails(
        "junk",
        &policy_variant("junk", |t| {
            let start = t.find("model = \"").unwrap() + 9;
            let end = start + t[start..].find('"').unwrap();
            format!("{}{}{}", &t[..start], junk.display(), &t[end..])
        }),
    );
    assert!(
        e.contains(&format!("{}: ONNX Runtime cannot load it", junk.display())),
        "{e}"
    );
}

#[test]
fn shape_or_tensor_mismatch_names_the_tensor_and_both_shapes() {
    // Drop the 3-value gravity term: the config now describes a 97-value observation.
    let p = policy_variant("shape", |t| {
        t.replace(
            "  { term = \"projected_gravity\" },              # projected_gravity\n",
            "",
        )
    });
    let e = check_fails("shape", &p);
    assert!(
        e.contains(
            "input tensor 'actor_obs' has shape [1, 100], the policy config expects [1, 97]"
        ),
        "{e}"
    );
    assert!(e.contains("ppo_g1_29dof.onnx"), "names the model file: {e}");

    let p = policy_variant("name", |t| {
        t.replace("input = \"actor_obs\"", "input = \"obs\"")
    });
    let e = check_fails("name", &p);
    assert!(
        e.contains("the model has no input tensor 'obs' (it has: actor_obs)"),
        "{e}"
    );

    let p = policy_variant("dims", |t| t.replace("default_q = [", "default_q = [0.0, "));
    let e = check_fails("dims", &p);
    assert!(
        e.contains("default_q: expected 29 values in motor order, found 30"),
        "{e}"
    );
}

#[test]
fn eval_prints_the_table_and_writes_json_and_csv() {
    let json = std::env::temp_dir().join(format!("daji-eval-{}.json", std::process::id()));
    let csv = std::env::temp_dir().join(format!("daji-eval-{}.csv", std::process::id()));
    let out = daji()
        .current_dir(repo())
        .arg("eval")
        .arg("configs/teacher-walk.toml")
        .args([
            "--scenarios",
            "stand,vel:0.5:0:0,switch",
            "--seeds",
            "2",
            "--seconds",
            "16",
            "--json",
        ])
        .arg(&json)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("succ%") && stdout.contains("vel:0.5:0:0"),
        "{stdout}"
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let summary = doc["summary"].as_array().unwrap();
    assert_eq!(summary.len(), 3);
    for s in summary {
        assert_eq!(s["success_pct"], 100.0, "{s}");
        assert!(s["latency_p50_us"].as_f64().unwrap() > 0.0);
    }
    let fwd = &summary[1];
    assert!(fwd["achieved"][0].as_f64().unwrap() > 0.3, "{fwd}");
    let stand = &summary[0];
    assert!(
        stand["achieved"][0].as_f64().unwrap().abs() < 0.1,
        "{stand}"
    );
    assert!(
        summary[2]["switch_peak_jerk"].as_f64().is_some(),
        "switch scenario has switch jerk"
    );
    assert!(summary[2]["switch_peak_jerk"].as_f64().unwrap() > 0.0);
    let rows = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(rows.lines().count(), 1 + 6, "{rows}");

    // A constant command that is not three numbers is refused before anything runs.
    let bad = daji()
        .current_dir(repo())
        .args([
            "eval",
            "configs/teacher-walk.toml",
            "--scenarios",
            "vel:0:fast:0",
        ])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success());
    assert!(
        e.contains("scenario \"vel:0:fast:0\": expected vel:VX:VY:YAW with three finite numbers"),
        "{e}"
    );
}

#[test]
fn dance_tracker_follows_its_clip_for_30_s_without_falling() {
    let json = std::env::temp_dir().join(format!("daji-dance-{}.json", std::process::id()));
    let out = daji()
        .arg("eval")
        .arg(repo().join("configs/teacher-dance.toml"))
        .args([
            "--scenarios",
            "dance",
            "--seeds",
            "1",
            "--seconds",
            "30",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("tracking: mean joint error"), "{stdout}");
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let s = &doc["summary"][0];
    assert_eq!(s["success_pct"], 100.0, "{s}");
    let err = s["joint_error_rad"].as_f64().unwrap();
    assert!(err > 0.0 && err < 0.2, "mean joint error {err} rad");
    let mpjpe = s["local_mpjpe_m"].as_f64().unwrap();
    assert!(mpjpe > 0.0 && mpjpe < 0.1, "local MPJPE {mpjpe} m");
}

/// `CompositeTeacher::executed` (distillation's `--teacher-sees-executed`): told its own
/// command, the teacher's labels stay those of the teacher that drives; told another one, its
/// next labels change, by about the walker's last-action gain.
#[test]
fn a_teacher_told_the_executed_command_labels_from_that_history() {
    use daji_control::controller::Controller;
    use daji_offline::teacher::{behaviour, CompositeTeacher, Script, ARM_START};
    use std::sync::Arc;
    let cfg = daji_sim::SimConfig {
        model: g1_model(),
        ..Default::default()
    };
    let mut sim = daji_sim::G1Sim::new(&cfg, &repo()).unwrap();
    let load = || CompositeTeacher::load(&walk_policy(), &sim).unwrap();
    let (mut driver, mut told_own, mut told_other) = (load(), load(), load());
    let reference =
        Arc::new(driver.reference(Script::constant(behaviour("raise_arms").unwrap()), 200));
    for t in [&mut driver, &mut told_own, &mut told_other] {
        t.follow(Arc::clone(&reference));
    }
    let (mut own_gap, mut other_gap) = (0.0f32, 0.0f32);
    let mut state = sim.state();
    for k in 0..200 {
        let cmd = driver.step(&state).unwrap();
        told_own.step(&state).unwrap();
        told_other.step(&state).unwrap();
        for i in 0..ARM_START {
            own_gap = own_gap.max((told_own.targets[i] - driver.targets[i]).abs());
            if k > 0 {
                other_gap = other_gap.max((told_other.targets[i] - driver.targets[i]).abs());
            }
        }
        told_own.executed(&cmd);
        let mut other = cmd;
        other.motors.iter_mut().for_each(|m| m.q += 0.1);
        told_other.executed(&other);
        sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    assert!(
        !daji_offline::eval::FallCriteria::default().fallen(&state),
        "the driving teacher fell"
    );
    assert!(own_gap < 1e-4, "told its own command: {own_gap} rad apart");
    assert!(
        other_gap > 1e-3,
        "told another command: only {other_gap} rad apart"
    );
    // The executed command is a state input, not a replacement label.
    assert!(
        other_gap < 0.5,
        "told another command: {other_gap} rad apart"
    );
}

/// `--sidestep-walker`: the second walker's labels replace the main walker's on the pure
/// sidesteps only. Elsewhere the labels are exactly those of the main walker alone told the
/// same executed commands; on a sidestep they differ. A sidestep walker whose lateral gain is
/// not a positive number, or that has another gait clock, is refused with the reason named.
#[test]
fn a_sidestep_walker_labels_only_the_pure_sidesteps() {
    use daji_control::controller::Controller;
    use daji_offline::teacher::{
        behaviour, is_sidestep, CompositeTeacher, Script, SidestepTeacher, ARM_START,
    };
    use std::sync::Arc;
    let cfg = daji_sim::SimConfig {
        model: g1_model(),
        ..Default::default()
    };
    let mut sim = daji_sim::G1Sim::new(&cfg, &repo()).unwrap();
    let mut side = SidestepTeacher {
        walker: repo().join("configs/policies/holosoma_g1_walk_fastsac.toml"),
        lateral_gain: 2.0,
    };
    let mut driver = CompositeTeacher::load_with(&walk_policy(), Some(&side), &sim).unwrap();
    let mut plain = CompositeTeacher::load(&walk_policy(), &sim).unwrap();
    let b = |n| behaviour(n).unwrap();
    let script = Script {
        segments: vec![
            (0.0, b("walk_forward")),
            (2.0, b("sidestep_right")),
            (4.0, b("turn_left")),
        ],
    };
    let reference = Arc::new(driver.reference(script, 300));
    driver.follow(Arc::clone(&reference));
    plain.follow(Arc::clone(&reference));
    let (mut same_gap, mut side_gap) = (0.0f32, 0.0f32);
    let mut state = sim.state();
    for k in 0..300 {
        let cmd = driver.step(&state).unwrap();
        plain.step(&state).unwrap();
        let gap = (0..ARM_START)
            .map(|i| (plain.targets[i] - driver.targets[i]).abs())
            .fold(0.0f32, f32::max);
        if is_sidestep(reference.commands[k]) {
            side_gap = side_gap.max(gap);
        } else {
            same_gap = same_gap.max(gap);
        }
        plain.executed(&cmd);
        sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    assert!(
        !daji_offline::eval::FallCriteria::default().fallen(&state),
        "the teacher fell across the walker hand-overs"
    );
    assert!(same_gap < 1e-5, "off the sidestep: {same_gap} rad apart");
    assert!(
        side_gap > 1e-2,
        "on the sidestep: only {side_gap} rad apart"
    );
    side.lateral_gain = 0.0;
    let e = CompositeTeacher::load_with(&walk_policy(), Some(&side), &sim)
        .err()
        .expect("a zero lateral gain was accepted")
        .to_string();
    assert!(
        e.contains("lateral gain 0 must be a positive number"),
        "{e}"
    );
    // A policy without the walker's gait clock (the dance tracker) cannot label sidesteps.
    let dance = SidestepTeacher {
        walker: repo().join("configs/policies/holosoma_g1_dance.toml"),
        lateral_gain: 2.0,
    };
    let e = CompositeTeacher::load_with(&walk_policy(), Some(&dance), &sim)
        .err()
        .expect("the dance tracker was accepted as a sidestep walker")
        .to_string();
    assert!(e.contains("its gait clock differs"), "{e}");
}

/// The reason for `--sidestep-walker`: the PPO walker sidesteps right at about −0.13 m/s for the
/// behaviour's −0.3 (short of the −0.21 that counts as right), FastSAC commanded ×2 reaches it.
#[test]
fn the_sidestep_teacher_reaches_the_sidestep_speed_that_ppo_misses() {
    let run = |extra: &[&str], tag: &str| -> f64 {
        let mut args = vec![
            "eval",
            "configs/teacher-walk.toml",
            "--behaviours",
            "sidestep_right",
            "--teacher",
            "--seeds",
            "1",
            "--seconds",
            "10",
        ];
        args.extend_from_slice(extra);
        let doc = eval_json(&args, tag);
        let s = summary(&doc, "sidestep_right");
        assert_eq!(s["success_pct"], 100.0, "{s}");
        s["achieved"][1].as_f64().unwrap()
    };
    let ppo = run(&[], "side-ppo");
    let fastsac = run(
        &[
            "--sidestep-walker",
            "configs/policies/holosoma_g1_walk_fastsac.toml",
            "--sidestep-gain",
            "2",
        ],
        "side-fastsac",
    );
    assert!(ppo > -0.21, "PPO alone sidesteps at {ppo} m/s");
    assert!(
        fastsac < -0.21,
        "the sidestep walker sidesteps at {fastsac} m/s"
    );
}

//! The simulated G1 as a node graph: sim and posture controller as separate processes over
//! iceoryx2, in lockstep and in real time.

mod common;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use common::*;
use daji_msgs::{NodeStatus, RobotState};
use daji_runtime::transport::{topics, Transport};

fn g1_graph(graph: &str, mode: &str, posture: &str) -> PathBuf {
    let text = format!(
        "{}[[node]]\nname = \"posture\"\nkind = \"posture\"\ndepends_on = [\"sim\"]\n{posture}\n",
        sim_graph_head(graph, mode)
    );
    write_graph(graph, &text)
}

/// Collects robot states until tick `until` (or the timeout).
fn collect(
    sub: &daji_runtime::transport::Subscriber<RobotState>,
    until: u64,
    timeout: Duration,
) -> Vec<RobotState> {
    let deadline = Instant::now() + timeout;
    let mut out: Vec<RobotState> = Vec::new();
    while out.last().is_none_or(|s| s.tick < until) && Instant::now() < deadline {
        sub.wait(Duration::from_millis(50));
        while let Ok(Some(s)) = sub.receive() {
            // Lockstep republishes a state while it waits: keep each tick once.
            if out.last().is_none_or(|l| s.tick > l.tick) {
                out.push(*s);
            }
        }
    }
    out
}

fn lockstep_run(tag: &str, ticks: u64) -> Vec<RobotState> {
    let graph = unique_graph(tag);
    let _clean = CleanGraph(graph.clone());
    let file = g1_graph(&graph, "lockstep", "respawn = \"never\"");
    let t = Transport::new(&graph, "test-observer").unwrap();
    let sub = t.subscriber::<RobotState>(topics::ROBOT_STATE).unwrap();
    let mut run = Launched::start(&file, &[]);
    let states = collect(&sub, ticks, Duration::from_secs(90));
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
    states
}

#[test]
fn lockstep_graph_stands_10_s_and_two_runs_are_bit_identical() {
    let a = lockstep_run("lsa", 500);
    assert!(
        a.last().unwrap().tick >= 500,
        "reached tick {}",
        a.last().unwrap().tick
    );
    let low = a
        .iter()
        .map(|s| s.privileged.base_pos[2])
        .fold(f32::INFINITY, f32::min);
    assert!(low > 0.7, "pelvis went down to {low} m");
    assert_eq!(a[0].tick, 0);
    // A slow observer may miss states of a fast lockstep run (queues keep the newest), but
    // never sees one twice or out of order, and robot time is exactly tick × 20 ms.
    assert!(a.windows(2).all(|w| w[1].tick > w[0].tick));
    assert!(a.iter().all(|s| s.robot_time_ns == s.tick * 20_000_000));
    assert!(a.len() > 250, "observed {} of 501 states", a.len());

    let b = lockstep_run("lsb", 500);
    let measurement = |s: &RobotState| {
        let mut s = *s;
        s.header = Default::default(); // publication stamp and seq are wall-clock facts
        unsafe {
            std::slice::from_raw_parts(
                &s as *const _ as *const u8,
                std::mem::size_of::<RobotState>(),
            )
            .to_vec()
        }
    };
    let mut compared = 0;
    for x in a.iter().filter(|s| s.tick <= 500) {
        if let Some(y) = b.iter().find(|s| s.tick == x.tick) {
            assert_eq!(
                measurement(x),
                measurement(y),
                "tick {} differs between runs",
                x.tick
            );
            compared += 1;
        }
    }
    assert!(compared > 100, "only {compared} common ticks observed");
}

#[test]
fn realtime_graph_stands_10_s_then_damps_when_commands_stop() {
    let graph = unique_graph("rt");
    let _clean = CleanGraph(graph.clone());
    let file = g1_graph(&graph, "realtime", "respawn = \"never\"\nrequired = false");
    let t = Transport::new(&graph, "test-observer").unwrap();
    let sub = t.subscriber::<RobotState>(topics::ROBOT_STATE).unwrap();
    let diag = t.subscriber::<NodeStatus>(topics::DIAGNOSTICS).unwrap();
    let mut run = Launched::start(&file, &[]);
    let t0 = Instant::now();
    let states = collect(&sub, 500, Duration::from_secs(60));
    let wall = t0.elapsed();
    let last = states.last().unwrap();
    assert!(last.tick >= 500, "{}", run.output());
    assert!(
        wall >= Duration::from_secs(9),
        "realtime: 10 s of robot time took {wall:?} of wall time"
    );
    let low = states
        .iter()
        .map(|s| s.privileged.base_pos[2])
        .fold(f32::INFINITY, f32::min);
    assert!(low > 0.7, "pelvis went down to {low} m");

    // Kill the controller: after command_timeout_s the sim damps and the robot sags.
    let kids = children(run.child.id());
    let posture = kids
        .iter()
        .find(|(_, c)| c.contains("--name posture"))
        .unwrap_or_else(|| panic!("{kids:?}\n{}", run.output()))
        .0;
    unsafe { libc::kill(posture as i32, libc::SIGKILL) };
    let after = collect(&sub, last.tick + 150, Duration::from_secs(10));
    let end_z = after.last().unwrap().privileged.base_pos[2];
    assert!(
        end_z < 0.6,
        "with damping only the robot cannot stand: pelvis at {end_z} m"
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut saw = false;
    while !saw && Instant::now() < deadline {
        diag.wait(Duration::from_millis(100));
        while let Ok(Some(s)) = diag.receive() {
            saw |= s.name() == "sim"
                && s.message()
                    .contains("no command within command_timeout_s: damping");
        }
    }
    assert!(saw, "the sim reports the timeout in its status");
    run.signal(libc::SIGINT);
    assert_eq!(run.wait_exit(Duration::from_secs(20)), Some(0));
    assert!(
        run.output().contains("[sim] INFO  tick"),
        "mode changes are logged"
    );
}

#[test]
fn bad_sim_params_stop_the_launch_before_anything_starts() {
    let graph = unique_graph("badsim");
    let _clean = CleanGraph(graph.clone());
    let file = write_graph(
        &graph,
        &format!("[graph]\nname = \"{graph}\"\n[[node]]\nname = \"sim\"\nkind = \"sim\"\nparams = {{ model = \"nowhere/g1.xml\" }}\n"),
    );
    let out = daji().arg("launch").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("key `node[0].params.model`"), "{err}");
    assert!(
        err.contains("nowhere/g1.xml: model file not found"),
        "{err}"
    );

    let file = write_graph(
        &graph,
        &format!(
            "[graph]\nname = \"{graph}\"\n[[node]]\nname = \"sim\"\nkind = \"sim\"\nparams = {{ model = \"{}\", joints = {{ left_kne_joint = {{ armature = 0.01 }} }} }}\n",
            g1_model().display()
        ),
    );
    let out = daji().arg("launch").arg(&file).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("params.joints names joint 'left_kne_joint'"),
        "{err}"
    );
}

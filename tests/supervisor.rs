//! `daji launch` end to end: real node processes over real iceoryx2.

mod common;

use std::time::{Duration, Instant};

use common::*;

fn demo_graph(graph: &str) -> String {
    format!(
        r#"
[graph]
name = "{graph}"
[supervisor]
sigint_timeout_s = 3.0
sigterm_timeout_s = 2.0
[[node]]
name = "talker"
kind = "demo-talker"
respawn = "on-failure"
respawn_delay_s = 0.1
respawn_max_retries = 3
params = {{ rate_hz = 100.0 }}
[[node]]
name = "listener"
kind = "demo-listener"
depends_on = ["talker"]
respawn = "always"
params = {{ report_every_s = 0.5 }}
"#
    )
}

fn node_pid(sup: u32, name: &str) -> Option<u32> {
    children(sup)
        .into_iter()
        .find(|(_, cmd)| cmd.contains(&format!("--name {name}")))
        .map(|(p, _)| p)
}

#[test]
fn sigkilled_node_respawns_within_a_second_and_sigint_stops_everything() {
    let graph = unique_graph("resp");
    let file = write_graph(&graph, &demo_graph(&graph));
    let mut run = Launched::start(&file, &[]);
    let sup = run.child.id();

    assert!(
        run.wait_for("listener is ready", Duration::from_secs(20))
            .is_some(),
        "graph did not start:\n{}",
        run.output()
    );
    // Data flows between the two processes.
    assert!(
        run.wait_for("[listener] received", Duration::from_secs(5))
            .is_some(),
        "{}",
        run.output()
    );

    let talker = node_pid(sup, "talker").expect("talker process");
    let listener = node_pid(sup, "listener").expect("listener process");
    let mut every_pid = vec![talker, listener];

    let killed_at = Instant::now();
    unsafe { libc::kill(talker as i32, libc::SIGKILL) };
    let back = run.wait_for("talker is ready again", Duration::from_secs(5));
    let back = back.unwrap_or_else(|| panic!("talker was not respawned:\n{}", run.output()));
    let took = back.saturating_duration_since(killed_at);
    assert!(took < Duration::from_secs(1), "respawn took {took:?}");
    let new_talker = node_pid(sup, "talker").expect("respawned talker process");
    assert_ne!(new_talker, talker);
    assert!(!alive(talker), "the killed talker was not reaped");
    every_pid.push(new_talker);

    // The listener keeps receiving from the new talker.
    let out_before = run.output().matches("[listener] received").count();
    assert!(run
        .wait_for("[listener] received", Duration::from_secs(3))
        .is_some());
    assert!(run.output().matches("[listener] received").count() > out_before);

    run.signal(libc::SIGINT);
    let code = run.wait_exit(Duration::from_secs(15));
    let out = run.output();
    assert_eq!(code, Some(0), "supervisor exit code; output:\n{out}");
    assert!(out.contains("SIGINT received, stopping the graph"), "{out}");
    assert!(out.contains("graph stopped"), "{out}");
    for pid in every_pid {
        assert!(
            !alive(pid),
            "node process {pid} still exists after shutdown"
        );
    }
    assert!(children(sup).is_empty(), "supervisor left children");
    let left = shm_files(&graph);
    assert!(
        left.is_empty(),
        "iceoryx2 files of the graph left in /dev/shm: {left:?}"
    );
}

#[test]
fn node_that_ignores_stop_requests_is_escalated_to_sigterm_then_sigkill() {
    let graph = unique_graph("esc");
    let text = demo_graph(&graph)
        .replace("sigint_timeout_s = 3.0", "sigint_timeout_s = 0.3")
        .replace("sigterm_timeout_s = 2.0", "sigterm_timeout_s = 0.3")
        .replace(
            "rate_hz = 100.0",
            "rate_hz = 100.0, fault_stop_delay_s = 60.0",
        );
    let file = write_graph(&graph, &text);
    let mut run = Launched::start(&file, &[]);
    assert!(
        run.wait_for("listener is ready", Duration::from_secs(20))
            .is_some(),
        "{}",
        run.output()
    );
    let sup = run.child.id();
    let talker = node_pid(sup, "talker").unwrap();
    let t0 = Instant::now();
    run.signal(libc::SIGTERM);
    let code = run.wait_exit(Duration::from_secs(15));
    let out = run.output();
    assert_eq!(code, Some(0), "{out}");
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "escalation took {:?}",
        t0.elapsed()
    );
    let i_term = out
        .find("sending SIGTERM to talker")
        .unwrap_or_else(|| panic!("{out}"));
    let i_kill = out
        .find("sending SIGKILL to talker")
        .unwrap_or_else(|| panic!("{out}"));
    assert!(i_term < i_kill, "{out}");
    assert!(
        out.contains("talker was killed by signal 9 (SIGKILL)"),
        "{out}"
    );
    assert!(!alive(talker));
    assert!(children(sup).is_empty());
    assert!(
        shm_files(&graph).is_empty(),
        "SIGKILLed node's files must be cleaned: {:?}",
        shm_files(&graph)
    );
}

#[test]
fn duration_bounds_a_run() {
    let graph = unique_graph("dur");
    let file = write_graph(&graph, &demo_graph(&graph));
    let t0 = Instant::now();
    let mut run = Launched::start(&file, &["--duration", "1.5"]);
    let code = run.wait_exit(Duration::from_secs(20));
    let out = run.output();
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("duration reached"), "{out}");
    assert!(t0.elapsed() >= Duration::from_millis(1500));
    assert!(shm_files(&graph).is_empty());
}

fn single_talker(graph: &str, params: &str, extra: &str) -> String {
    format!(
        r#"
[graph]
name = "{graph}"
[[node]]
name = "talker"
kind = "demo-talker"
{extra}
params = {{ {params} }}
"#
    )
}

#[test]
fn required_node_that_is_not_ready_in_time_fails_the_launch() {
    let graph = unique_graph("slow");
    let file = write_graph(
        &graph,
        &single_talker(
            &graph,
            "fault_start_delay_s = 10.0",
            "startup_timeout_s = 0.5",
        ),
    );
    let mut run = Launched::start(&file, &[]);
    let code = run.wait_exit(Duration::from_secs(20));
    let out = run.output();
    assert_eq!(code, Some(3), "{out}");
    assert!(
        out.contains("daji: error: required node talker did not report ready within 0.5 s"),
        "{out}"
    );
    assert!(children(run.child.id()).is_empty());
    assert!(shm_files(&graph).is_empty(), "{:?}", shm_files(&graph));
}

#[test]
fn required_node_that_crashes_before_ready_fails_the_launch() {
    let graph = unique_graph("crash0");
    let file = write_graph(
        &graph,
        &single_talker(&graph, "fault_crash_after_s = 0.0", ""),
    );
    let mut run = Launched::start(&file, &[]);
    let code = run.wait_exit(Duration::from_secs(20));
    let out = run.output();
    assert_eq!(code, Some(3), "{out}");
    assert!(
        out.contains("required node talker exited with code 1 before it was ready"),
        "{out}"
    );
    assert!(
        out.contains("[talker] daji: error: node talker: fault injection"),
        "the node's own error is forwarded:\n{out}"
    );
}

#[test]
fn optional_node_that_cannot_start_is_skipped() {
    let graph = unique_graph("opt");
    let text = format!(
        "{}\n[[node]]\nname = \"listener\"\nkind = \"demo-listener\"\n",
        single_talker(
            &graph,
            "fault_crash_after_s = 0.0",
            "required = false\nrespawn = \"never\""
        )
    );
    let file = write_graph(&graph, &text);
    let mut run = Launched::start(&file, &["--duration", "1.0"]);
    let code = run.wait_exit(Duration::from_secs(20));
    let out = run.output();
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains(
            "optional node talker exited with code 1 before it was ready; continuing without it"
        ),
        "{out}"
    );
    assert!(out.contains("listener is ready"), "{out}");
}

#[test]
fn crashing_required_node_exhausts_its_retries_and_stops_the_graph() {
    let graph = unique_graph("crash");
    let file = write_graph(
        &graph,
        &single_talker(
            &graph,
            "fault_crash_after_s = 0.3",
            "respawn_delay_s = 0.05\nrespawn_max_retries = 2",
        ),
    );
    let mut run = Launched::start(&file, &[]);
    let code = run.wait_exit(Duration::from_secs(20));
    let out = run.output();
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("restart 1 of 2") && out.contains("restart 2 of 2"),
        "{out}"
    );
    assert_eq!(
        out.matches("talker is ready").count(),
        3,
        "first start + 2 restarts:\n{out}"
    );
    assert!(out.contains("daji: error: required node talker exited with code 1 and reached respawn_max_retries (2)"), "{out}");
    assert!(shm_files(&graph).is_empty(), "{:?}", shm_files(&graph));
}

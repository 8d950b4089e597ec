//! The example node (`examples/latent_monitor.rs`) runs as a real process beside a real talker:
//! it joins the graph, receives chunks over iceoryx2 on the topic the graph file wires both
//! ports to (not their default), prints what it saw and finishes.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

#[test]
fn the_example_node_receives_chunks_and_finishes_by_itself() {
    let graph = unique_graph("example");
    let _clean = CleanGraph(graph.clone());
    let file = write_graph(
        &graph,
        &format!(
            r#"
[graph]
name = "{graph}"
[[node]]
name = "talker"
kind = "demo-talker"
params = {{ rate_hz = 100.0 }}
outputs = {{ chunks = "latents_b" }}
[[node]]
name = "monitor"
kind = "latent-monitor"
params = {{ exit_after = 20 }}
inputs = {{ chunks = "latents_b" }}
"#
        ),
    );
    let exe = std::path::Path::new(env!("CARGO_BIN_EXE_daji"))
        .parent()
        .unwrap()
        .join("examples/latent_monitor");
    assert!(
        exe.is_file(),
        "{} missing: a plain `cargo test` builds it (alone: cargo build --release --example latent_monitor)",
        exe.display()
    );
    let mut talker = daji()
        .args(["node", "demo-talker", "--graph"])
        .arg(&file)
        .args(["--name", "talker"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut monitor = Command::new(&exe)
        .arg(&file)
        .arg("monitor")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while monitor.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = talker.kill();
    let _ = talker.wait();
    let _ = monitor.kill();
    let out = monitor.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 20, "{text}");
    // The talker's latents follow a known pattern: check the printed norm of each chunk.
    for line in lines {
        let mut words = line.split_whitespace();
        assert_eq!(words.next(), Some("chunk"), "{line}");
        let index: u64 = words.next().unwrap().parse().unwrap();
        let norm: f32 = words.nth(1).unwrap().parse().unwrap();
        let expected = (0..daji_msgs::LATENT_DIM)
            .map(|d| daji_nodes::demo::pattern(index, 0, d).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!(
            (norm - expected).abs() < 1e-3,
            "{line}: expected {expected}"
        );
    }
}

//! `daji bench liveview`: what the live view costs the control path. One launch of the main
//! graph; phases of equal length with no client, with an independent Foxglove client reading
//! every channel, and with a client that subscribed to every channel and then stopped reading.
//! Per phase: state → command latency and command intervals (iceoryx2 stamps), states left
//! unanswered, the live view's CPU share and the messages the reading client got. As root it
//! runs in a private network namespace (the graph starts DDS).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use daji_msgs::{JointCommand, NodeStatus, RobotState};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::transport::{topics, Transport};

use super::common::{stats, us};
use super::graph::LaunchedGraph;

/// A phase's figures.
struct Phase {
    latency: Vec<u64>,
    intervals: Vec<u64>,
    states: usize,
    unanswered: usize,
    view_cpu: f64,
    client: Option<serde_json::Value>,
}

/// The live view process's CPU time (utime + stime), s.
fn cpu_s(pid: u32) -> f64 {
    let Ok(s) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    let after = s.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = 100.0; // USER_HZ
    let t = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (t(11) + t(12)) / tick
}

fn client(mode: &str, port: u16, seconds: u64) -> anyhow::Result<Child> {
    let root = daji_msgs::assets::root();
    Command::new("python3")
        .arg(root.join("tests/liveview/client.py"))
        .args([
            mode,
            &format!("ws://127.0.0.1:{port}"),
            &seconds.to_string(),
        ])
        .env("PYTHONPATH", root.join(".deps/liveclient/wheel"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| anyhow::anyhow!("python3 (the Foxglove client, scripts/setup.sh): {e}"))
}

pub fn run(graph: &Path, seconds: u64) -> anyhow::Result<()> {
    anyhow::ensure!(seconds >= 5, "--seconds ≥ 5");
    if super::common::in_private_netns()? {
        return Ok(());
    }
    println!(
        "liveview: {} live ({}), {seconds} s per phase; CPU: {} ({} cores)",
        graph.display(),
        if super::common::in_netns() {
            "private network namespace"
        } else {
            "DDS on loopback"
        },
        super::common::cpu_model(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    );
    let port = std::cell::Cell::new(8765u16);
    let g =
        LaunchedGraph::launch_edited(graph, "benchview", &[], &["sim", "act", "liveview"], |n| {
            if n.get("kind").and_then(|k| k.as_str()) == Some("liveview") {
                if let Some(p) = n
                    .get("params")
                    .and_then(|p| p.get("port"))
                    .and_then(|p| p.as_integer())
                {
                    port.set(p as u16);
                }
            }
        })?;
    let port = port.get();
    let t = Transport::new(&g.name, &format!("bench-view-{}", std::process::id()))?;
    let states = t.observer::<RobotState>(topics::ROBOT_STATE)?;
    let commands = t.observer::<JointCommand>(topics::JOINT_COMMAND)?;
    let status = t.subscriber::<NodeStatus>(topics::DIAGNOSTICS)?;
    let mut view_pid = None;
    let t0 = monotonic_ns();
    let mut act_up = false;
    while view_pid.is_none() || !act_up {
        status.wait(Duration::from_millis(200));
        while let Ok(Some(s)) = status.receive() {
            if s.kind() == "liveview" && s.cycles > 0 {
                view_pid = Some(s.pid);
            }
            act_up |= s.kind() == "act" && s.cycles > 0;
        }
        anyhow::ensure!(
            monotonic_ns() - t0 < 120_000_000_000,
            "the graph did not come up within 120 s (see {})",
            g.log.display()
        );
    }
    let pid = view_pid.expect("seen");
    std::thread::sleep(Duration::from_secs(3));
    let mut phases: Vec<(&str, Phase)> = Vec::new();
    for (label, mode) in [
        ("no client", None),
        ("a client reading every channel", Some("watch")),
        ("a client that stopped reading", Some("stall")),
        ("no client (again)", None),
    ] {
        let child = mode.map(|m| client(m, port, seconds)).transpose()?;
        // The client connects and subscribes before the phase is measured.
        std::thread::sleep(Duration::from_millis(1500));
        while states.receive()?.is_some() {}
        while commands.receive()?.is_some() {}
        let (cpu0, w0) = (cpu_s(pid), monotonic_ns());
        let end = w0 + (seconds.saturating_sub(2)) * 1_000_000_000;
        let mut state_stamp: BTreeMap<u64, u64> = BTreeMap::new();
        let mut answered: BTreeMap<u64, u64> = BTreeMap::new();
        let mut stamps = Vec::new();
        while monotonic_ns() < end {
            states.wait(Duration::from_millis(5));
            while let Ok(Some(s)) = states.receive() {
                state_stamp.insert(s.tick, s.header.stamp_ns);
            }
            while let Ok(Some(c)) = commands.receive() {
                answered.entry(c.state_tick).or_insert(c.header.stamp_ns);
                stamps.push(c.header.stamp_ns);
            }
        }
        let view_cpu = (cpu_s(pid) - cpu0) / ((monotonic_ns() - w0) as f64 / 1e9);
        // The commands of the last states may still be in flight.
        std::thread::sleep(Duration::from_millis(100));
        while let Ok(Some(c)) = commands.receive() {
            answered.entry(c.state_tick).or_insert(c.header.stamp_ns);
        }
        let client = match child {
            Some(c) => {
                let out = c.wait_with_output()?;
                anyhow::ensure!(
                    out.status.success(),
                    "the Foxglove client failed: {}",
                    String::from_utf8_lossy(&out.stderr)
                );
                Some(serde_json::from_slice(&out.stdout)?)
            }
            None => None,
        };
        stamps.sort_unstable();
        let latency: Vec<u64> = state_stamp
            .iter()
            .filter_map(|(tick, s)| answered.get(tick).map(|c| c.saturating_sub(*s)))
            .collect();
        phases.push((
            label,
            Phase {
                states: state_stamp.len(),
                unanswered: state_stamp.len().saturating_sub(latency.len()),
                latency,
                intervals: stamps.windows(2).map(|w| w[1] - w[0]).collect(),
                view_cpu,
                client,
            },
        ));
    }
    drop((states, commands, status, t));
    drop(g);
    println!(
        "{:<34} {:>26} {:>26} {:>11} {:>9} {:>16}",
        "",
        "state→command p50/p99/max µs",
        "command interval p50/p99/max ms",
        "unanswered",
        "view CPU",
        "client messages"
    );
    for (label, p) in &phases {
        let l = stats(p.latency.clone());
        let i = stats(p.intervals.clone());
        let got = p.client.as_ref().map_or("–".to_string(), |c| {
            c.get("count")
                .and_then(|c| c.as_object())
                .map(|m| {
                    m.values()
                        .filter_map(|v| v.as_u64())
                        .sum::<u64>()
                        .to_string()
                })
                .or_else(|| c.get("read_after").map(|v| format!("{v} after the stall")))
                .unwrap_or_default()
        });
        println!(
            "{label:<34} {:>26} {:>26} {:>11} {:>8.1}% {:>16}",
            format!("{:.0}/{:.0}/{:.0}", us(l.p50), us(l.p99), us(l.max)),
            format!(
                "{:.1}/{:.1}/{:.1}",
                us(i.p50) / 1e3,
                us(i.p99) / 1e3,
                us(i.max) / 1e3
            ),
            format!("{}/{}", p.unanswered, p.states),
            p.view_cpu * 100.0,
            got
        );
    }
    if let Some(r) = phases[1].1.client.as_ref().and_then(|c| c.get("rate_hz")) {
        println!("reading client's rates (Hz): {r}");
    }
    Ok(())
}

//! `daji bench control`: DAJI-Act's compute time and state → command latency in the live main
//! graph (realtime sim, the Act pair, Flow generating, ROS 2 bridge, recorder) on this
//! machine's cores, with the graph's plan for the control path (its nodes' `rt` settings,
//! Act's weight prewarm) and, as the baseline in the same run, without it (every `rt` removed,
//! `prewarm_us = 0`). Instructions change every few
//! seconds so that Flow also encodes text. As root it runs in a private network namespace.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use daji_control::act::hot_standby::STANDBY;
use daji_msgs::{Instruction, JointCommand, NodeStatus, RobotState};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::telemetry::percentile;
use daji_runtime::transport::{topics, Transport};

use super::graph::LaunchedGraph;

const PHRASES: [&str; 4] = [
    "walk forward",
    "turn left",
    "wave your right hand",
    "stand still",
];

/// Figures of one launch.
struct Figures {
    /// Per 10-s telemetry window of the active Act: (compute p50, compute p99), ns.
    windows: Vec<(u64, u64)>,
    /// State publish → command publish, every state of the measurement, ns.
    latency: Vec<u64>,
    /// States in the measurement, and those no command answered.
    states: usize,
    unanswered: usize,
    /// The active Act's RT bits and Flow's.
    act_rt: u32,
    flow_rt: u32,
    /// Flow's chunk compute p50 (its own telemetry), ns.
    flow_p50: u64,
}

fn measure(graph: &Path, plan: bool, seconds: u64) -> anyhow::Result<Figures> {
    let tag = if plan { "benchctlplan" } else { "benchctlbase" };
    let g = LaunchedGraph::launch_edited(graph, tag, &[], &["sim", "act", "flow"], |n| {
        if !plan {
            n.remove("rt");
            if n.get("kind").and_then(|k| k.as_str()) == Some("act") {
                if let Some(p) = n.get_mut("params").and_then(|p| p.as_table_mut()) {
                    p.insert("prewarm_us".into(), 0.into());
                }
            }
        }
    })?;
    let t = Transport::new(&g.name, &format!("bench-control-{}", std::process::id()))?;
    let states = t.observer::<RobotState>(topics::ROBOT_STATE)?;
    let commands = t.observer::<JointCommand>(topics::JOINT_COMMAND)?;
    let status = t.subscriber::<NodeStatus>(topics::DIAGNOSTICS)?;
    let say = t.publisher::<Instruction>(topics::INSTRUCTION)?;
    // Up when the active Act and Flow both report.
    let mut last: BTreeMap<String, NodeStatus> = BTreeMap::new();
    let t0 = monotonic_ns();
    let active = |last: &BTreeMap<String, NodeStatus>| {
        last.values()
            .find(|s| s.kind() == "act" && !s.message().starts_with(STANDBY) && s.cycles > 0)
            .copied()
    };
    loop {
        status.wait(Duration::from_millis(200));
        while let Ok(Some(s)) = status.receive() {
            last.insert(s.name(), *s);
        }
        let flow_up = last.values().any(|s| s.kind() == "flow" && s.cycles > 0);
        if active(&last).is_some() && flow_up {
            break;
        }
        anyhow::ensure!(
            monotonic_ns() - t0 < 120_000_000_000,
            "the graph did not come up within 120 s (see {})",
            g.log.display()
        );
    }
    // Warm-up, then the measurement: instruction changes, states and commands, and the
    // active Act's telemetry window each time it has turned over.
    let warm_end = monotonic_ns() + 3_000_000_000;
    let end = warm_end + seconds * 1_000_000_000;
    let window_ns = daji_runtime::telemetry::WINDOW as u64 * 20_000_000 + 500_000_000;
    let mut next_window = warm_end + window_ns;
    let mut next_say = monotonic_ns();
    let (mut said, mut windows) = (0, Vec::new());
    let mut state_stamp: BTreeMap<u64, u64> = BTreeMap::new();
    let mut answered: BTreeMap<u64, u64> = BTreeMap::new();
    while monotonic_ns() < end {
        let now = monotonic_ns();
        if now >= next_say {
            let text = PHRASES[said % PHRASES.len()];
            let i = Instruction::new(daji_msgs::now_ns(), text, 0, 0)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            say.publish(&i)?;
            said += 1;
            next_say = now + 5_000_000_000;
        }
        states.wait(Duration::from_millis(5));
        while let Ok(Some(s)) = states.receive() {
            if now >= warm_end {
                state_stamp.insert(s.tick, s.header.stamp_ns);
            }
        }
        while let Ok(Some(c)) = commands.receive() {
            answered.entry(c.state_tick).or_insert(c.header.stamp_ns);
        }
        while let Ok(Some(s)) = status.receive() {
            last.insert(s.name(), *s);
        }
        if now >= next_window {
            if let Some(a) = active(&last) {
                windows.push((a.compute.p50_ns, a.compute.p99_ns));
            }
            next_window += window_ns;
        }
    }
    // Commands of the last states may still be in flight.
    std::thread::sleep(Duration::from_millis(100));
    while let Ok(Some(c)) = commands.receive() {
        answered.entry(c.state_tick).or_insert(c.header.stamp_ns);
    }
    if windows.is_empty() {
        if let Some(a) = active(&last) {
            windows.push((a.compute.p50_ns, a.compute.p99_ns));
        }
    }
    let latency: Vec<u64> = state_stamp
        .iter()
        .filter_map(|(tick, s)| answered.get(tick).map(|c| c.saturating_sub(*s)))
        .collect();
    let flow = last.values().find(|s| s.kind() == "flow");
    let figures = Figures {
        windows,
        states: state_stamp.len(),
        unanswered: state_stamp.len() - latency.len(),
        latency,
        act_rt: active(&last).map_or(0, |a| a.rt_flags),
        flow_rt: flow.map_or(0, |f| f.rt_flags),
        flow_p50: flow.map_or(0, |f| f.compute.p50_ns),
    };
    drop((states, commands, status, say, t));
    drop(g);
    Ok(figures)
}

pub fn run(graph: &Path, seconds: u64) -> anyhow::Result<()> {
    anyhow::ensure!(seconds >= 5, "--seconds ≥ 5");
    if super::common::in_private_netns()? {
        return Ok(());
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "control: {} live ({}), {seconds} s per run after 3 s warm-up; CPU: {} ({cores} cores), kernels {}",
        graph.display(),
        if super::common::in_netns() {
            "private network namespace"
        } else {
            "DDS on loopback"
        },
        super::common::cpu_model(),
        daji_control::nn::kernel_name()
    );
    let runs = [
        ("without the plan (no rt, no prewarm)", false),
        ("with the graph's scheduling plan", true),
    ];
    println!(
        "{:<36} {:>22} {:>28} {:>11} {:>8} {:>12}",
        "",
        "Act compute p50/p99 µs",
        "state→command p50/p99/max µs",
        "unanswered",
        "RT act/flow",
        "Flow chunk ms"
    );
    for (label, plan) in runs {
        let f = measure(graph, plan, seconds)?;
        let mut lat = f.latency.clone();
        lat.sort_unstable();
        let p50 = {
            let mut v: Vec<u64> = f.windows.iter().map(|w| w.0).collect();
            v.sort_unstable();
            percentile(&v, 0.5)
        };
        let p99 = f.windows.iter().map(|w| w.1).max().unwrap_or(0);
        println!(
            "{label:<36} {:>22} {:>28} {:>11} {:>8} {:>12.1}",
            format!("{:.0}/{:.0}", p50 as f64 / 1e3, p99 as f64 / 1e3),
            format!(
                "{:.0}/{:.0}/{:.0}",
                percentile(&lat, 0.5) as f64 / 1e3,
                percentile(&lat, 0.99) as f64 / 1e3,
                lat.last().copied().unwrap_or(0) as f64 / 1e3
            ),
            format!("{}/{}", f.unanswered, f.states),
            format!("{}/{}", f.act_rt, f.flow_rt),
            f.flow_p50 as f64 / 1e6
        );
    }
    println!(
        "(Act compute: the active Act's own telemetry, median p50 and worst p99 of its 10-s windows; \
         RT bits: 1 FIFO, 2 mlock, 4 affinity, 8 best-effort; goal Act compute p99 ≤ 500 µs)"
    );
    std::process::exit(0)
}

//! `daji bench e2e`: end-to-end instruction latency on the realtime DAJI graph (MuJoCo G1 +
//! DAJI-Act + DAJI-Flow + ROS 2 bridge, launched by the supervisor): an instruction published
//! on ROS 2 `/daji/instruction` → the first control tick whose joint command comes from a
//! latent of that instruction (Act's `ExecutedIntent` carries the chunk's instruction id).
//! Baseline in the same run: the same switches sent on iceoryx2 (`daji say` without --ros),
//! which leaves out DDS. As root it runs in a private network namespace with only loopback.

use std::path::Path;

use super::graph::{LaunchedGraph, RosInstructions};
use std::time::{Duration, Instant};

use daji_control::intent::IntentSource;
use daji_msgs::{ExecutedIntent, Instruction};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::telemetry::percentile;
use daji_runtime::transport::{topics, Transport};

const WARMUP: usize = 2;

/// Distinct instructions, cycled (each switch changes the text).
const PHRASES: [&str; 6] = [
    "walk forward",
    "turn left",
    "stand still",
    "wave your right hand",
    "walk in a circle",
    "raise both arms",
];

pub fn run(graph: &Path, switches: usize, gap_s: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        switches > 0 && gap_s >= 0.5,
        "--switches > 0 and --gap ≥ 0.5 s"
    );
    if super::common::in_private_netns()? {
        return Ok(());
    }
    // No recorder: the benchmark should not leave bags.
    let g = LaunchedGraph::launch(
        graph,
        "benche2e",
        &["recorder"],
        &["sim", "act", "flow", "ros2"],
    )?;
    let (name, log) = (g.name.clone(), g.log.clone());
    println!(
        "e2e: {} launched as graph {name} (realtime; log {}), {}",
        graph.display(),
        log.display(),
        if super::common::in_netns() {
            "in a private network namespace (loopback only)"
        } else {
            "DDS restricted to loopback"
        }
    );
    let t = Transport::new(&name, &format!("bench-e2e-{}", std::process::id()))?;
    let executed = t.subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)?;
    let iox = t.publisher::<Instruction>(topics::INSTRUCTION)?;
    // The graph is up once Act executes chunks from Flow.
    let t0 = Instant::now();
    loop {
        anyhow::ensure!(
            t0.elapsed() < Duration::from_secs(120),
            "no chunk executed within 120 s of the launch (see {})",
            log.display()
        );
        if let Ok(Some(e)) = executed.receive() {
            if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                break;
            }
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    println!("graph running after {:.1} s", t0.elapsed().as_secs_f64());
    let ros = RosInstructions::connect("bench_e2e", 10)?;

    let mut current = 0u64;
    let drain = |current: &mut u64| {
        while let Ok(Some(e)) = executed.receive() {
            if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                *current = e.instruction_id;
            }
        }
    };
    let mut lat: [Vec<u64>; 2] = [Vec::new(), Vec::new()];
    let mut lost = [0usize; 2];
    for i in 0..2 * (switches + WARMUP) {
        let path = i % 2; // 0: ROS 2, 1: iceoryx2
        let text = PHRASES[i % PHRASES.len()];
        drain(&mut current);
        let before = current;
        let start = monotonic_ns();
        if path == 0 {
            ros.say(text)?;
        } else {
            let id = daji_msgs::now_ns();
            iox.publish(&Instruction::new(id, text, 0, 0).map_err(|e| anyhow::anyhow!("{e}"))?)?;
        }
        let mut got = None;
        while monotonic_ns() - start < 3_000_000_000 {
            match executed.receive() {
                Ok(Some(e)) => {
                    if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                        current = e.instruction_id;
                        if e.instruction_id != before {
                            got = Some(monotonic_ns() - start);
                            break;
                        }
                    }
                }
                _ => std::thread::sleep(Duration::from_micros(500)),
            }
        }
        if i >= 2 * WARMUP {
            match got {
                Some(ns) => lat[path].push(ns),
                None => lost[path] += 1,
            }
        }
        // The gap is jittered over one chunk (300 ms) so that the switches land at every phase
        // of the chunk clock (a gap of a whole number of chunks would always hit the same one).
        let gap = ((gap_s + 0.3 * ((i as f64 * 0.618_034) % 1.0)) * 1e9) as u64;
        let left = gap - (monotonic_ns() - start).min(gap);
        std::thread::sleep(Duration::from_nanos(left));
    }
    println!(
        "{:<40} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6}",
        "instruction → first command from it", "p50 ms", "p95 ms", "p99 ms", "max ms", "n", "lost"
    );
    let mut p95 = [0.0; 2];
    for (k, label) in [
        "ROS 2 /daji/instruction (std_msgs/String)",
        "iceoryx2 (daji say, baseline)",
    ]
    .iter()
    .enumerate()
    {
        let v = &mut lat[k];
        v.sort_unstable();
        let ms = |q: f64| percentile(v, q) as f64 / 1e6;
        p95[k] = ms(0.95);
        println!(
            "{label:<40} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8} {:>6}",
            ms(0.5),
            ms(0.95),
            ms(0.99),
            v.last().copied().unwrap_or(0) as f64 / 1e6,
            v.len(),
            lost[k]
        );
    }
    println!(
        "ROS 2 adds {:+.1} ms at p95 over iceoryx2. Goal p95 ≤ 400 ms: {} ({:.1} ms). The new text reaches the chunk after the one executing (chunks last 300 ms), so ≤ 300 ms of the latency is waiting for the chunk boundary.",
        p95[0] - p95[1],
        if p95[0] <= 400.0 && lost[0] == 0 { "met" } else { "NOT met" },
        p95[0]
    );
    // Stop the graph, then leave without tearing down the DDS participant from under its
    // spinner thread (RustDDS logs an error per endpoint otherwise).
    // The observer's ports close first, so that the graph leaves no file in /dev/shm.
    drop((executed, iox, t));
    drop(g);
    std::process::exit(0)
}

//! `daji bench e2e`: end-to-end instruction latency on the realtime DAJI graph (MuJoCo G1 +
//! DAJI-Act + DAJI-Flow + ROS 2 bridge, launched by the supervisor): an instruction published
//! on ROS 2 `/daji/instruction` → the first control tick whose joint command comes from a
//! latent of that instruction (Act's `ExecutedIntent` carries the chunk's instruction id), and
//! → the first visible change of the joint velocities; with DAJI-Flow's immediate switch and,
//! as the baseline in the same run, its boundary switch; each over ROS 2 and over iceoryx2
//! (`daji say` without --ros, which leaves out DDS). As root it runs in a private network namespace with only loopback.

use std::path::Path;

use super::graph::{LaunchedGraph, RosInstructions};
use std::time::{Duration, Instant};

use daji_control::intent::IntentSource;
use std::collections::VecDeque;

use daji_msgs::{ExecutedIntent, Instruction, RobotState, NUM_JOINTS};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::telemetry::percentile;
use daji_runtime::transport::{topics, Transport};

const WARMUP: usize = 2;

/// The stop among [`PHRASES`].
const STOP: &str = "stand still";

/// Distinct instructions, cycled (each switch changes the text).
const PHRASES: [&str; 6] = [
    "walk forward",
    "turn left",
    "stand still",
    "wave your right hand",
    "walk in a circle",
    "raise both arms",
];

/// One measured switch: publish → first command from the new instruction, → joint velocity
/// changed; whether the hand-over was frame 0 of a chunk (no frame skipped).
struct Switched {
    command_ns: u64,
    moved_ns: Option<u64>,
    exact: bool,
    /// To "stand still" (a stop, the critical case).
    stop: bool,
}

/// A joint velocity change Δq̇ (RMS over the joints, from the hand-over state) at least this,
/// rad/s, counts as visible.
const VISIBLE_RAD_S: f64 = 0.1;

pub fn run(graph: &Path, switches: usize, gap_s: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        switches > 0 && gap_s >= 0.5,
        "--switches > 0 and --gap ≥ 0.5 s"
    );
    if super::common::in_private_netns()? {
        return Ok(());
    }
    let mut rows = Vec::new();
    for mode in ["immediate", "boundary"] {
        rows.push((mode, measure(graph, mode, switches, gap_s)?));
    }
    println!(
        "{:<50} {:>20} {:>20} {:>6} {:>7} {:>5}",
        "switch, instruction path",
        "→ command p50/95/99",
        "→ moved p50/95/99",
        "n",
        "exact",
        "lost"
    );
    let mut p95 = [[0.0; 2]; 2];
    for (m, (mode, measured)) in rows.iter().enumerate() {
        let stops: Vec<&Switched> = measured
            .iter()
            .flat_map(|(g, _)| g)
            .filter(|s| s.stop)
            .collect();
        for (k, path) in [
            "ROS 2 /daji/instruction",
            "iceoryx2 (daji say)",
            "stops only (both paths)",
        ]
        .iter()
        .enumerate()
        {
            let (got, lost): (Vec<&Switched>, usize) = match measured.get(k) {
                Some((g, l)) => (g.iter().collect(), *l),
                None => (stops.clone(), 0),
            };
            let ms = |v: &mut Vec<u64>, q: f64| percentile(v, q) as f64 / 1e6;
            let mut cmd: Vec<u64> = got.iter().map(|s| s.command_ns).collect();
            let mut moved: Vec<u64> = got.iter().filter_map(|s| s.moved_ns).collect();
            cmd.sort_unstable();
            moved.sort_unstable();
            if k < 2 {
                p95[m][k] = ms(&mut cmd, 0.95);
            }
            println!(
                "{:<50} {:>20} {:>20} {:>6} {:>7} {:>5}",
                format!("{mode}, {path}"),
                format!(
                    "{:.0}/{:.0}/{:.0} ms",
                    ms(&mut cmd, 0.5),
                    ms(&mut cmd, 0.95),
                    ms(&mut cmd, 0.99)
                ),
                format!(
                    "{:.0}/{:.0}/{:.0} ms",
                    ms(&mut moved, 0.5),
                    ms(&mut moved, 0.95),
                    ms(&mut moved, 0.99)
                ),
                got.len(),
                got.iter().filter(|s| s.exact).count(),
                lost
            );
        }
    }
    let imm_p50 = {
        let mut v: Vec<u64> = rows[0].1[0].0.iter().map(|s| s.command_ns).collect();
        v.sort_unstable();
        percentile(&v, 0.5) as f64 / 1e6
    };
    println!(
        "(→ command: publish → the first control tick whose latent comes from the new instruction; → moved: → the first state whose joint velocities differ from the hand-over state's by ≥ {VISIBLE_RAD_S} rad/s RMS; exact: the hand-over was frame 0 of a chunk, nothing skipped; stops: the switches to {STOP:?})"
    );
    println!(
        "immediate over ROS 2: p50 {imm_p50:.0} ms, p95 {:.0} ms (goal p50 ≤ 100, p95 ≤ 150: {}); boundary p95 {:.0} ms; ROS 2 adds {:+.1} ms at p95 over iceoryx2 (immediate).",
        p95[0][0],
        if imm_p50 <= 100.0 && p95[0][0] <= 150.0 && rows[0].1[0].1 == 0 { "met" } else { "NOT met" },
        p95[1][0],
        p95[0][0] - p95[0][1]
    );
    // Leave without tearing down DDS participants from under their spinner threads (RustDDS
    // logs an error per endpoint otherwise).
    std::process::exit(0)
}

/// Launches `graph` with the flow node's `switch` set to `mode` and measures `switches`
/// switches per instruction path: (ROS 2, iceoryx2), each (measured, lost).
fn measure(
    graph: &Path,
    mode: &str,
    switches: usize,
    gap_s: f64,
) -> anyhow::Result<[(Vec<Switched>, usize); 2]> {
    // No recorder: the benchmark should not leave bags.
    let g = LaunchedGraph::launch_edited(
        graph,
        &format!("benche2e{}", &mode[..3]),
        &["recorder"],
        &["sim", "act", "flow", "ros2"],
        |n| {
            if n.get("kind").and_then(|k| k.as_str()) == Some("flow") {
                if let Some(p) = n.get_mut("params").and_then(|p| p.as_table_mut()) {
                    p.insert("switch".into(), mode.into());
                }
            }
        },
    )?;
    let (name, log) = (g.name.clone(), g.log.clone());
    println!(
        "e2e ({mode} switch): {} launched as graph {name} (realtime; log {}), {}",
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
    let states = t.subscriber::<RobotState>(topics::ROBOT_STATE)?;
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
    let ros = RosInstructions::connect(&format!("bench_e2e_{mode}"), 10)?;

    let mut current = 0u64;
    // Joint velocities by tick, the recent ones.
    let mut qd: VecDeque<(u64, [f32; NUM_JOINTS])> = VecDeque::new();
    let take_states = |qd: &mut VecDeque<(u64, [f32; NUM_JOINTS])>| {
        while let Ok(Some(s)) = states.receive() {
            if qd.len() == 256 {
                qd.pop_front();
            }
            qd.push_back((s.tick, s.joints.dq));
        }
    };
    let mut got: [Vec<Switched>; 2] = [Vec::new(), Vec::new()];
    let mut lost = [0usize; 2];
    for i in 0..2 * (switches + WARMUP) {
        let path = i % 2; // 0: ROS 2, 1: iceoryx2
        let text = PHRASES[i % PHRASES.len()];
        while let Ok(Some(e)) = executed.receive() {
            if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                current = e.instruction_id;
            }
        }
        take_states(&mut qd);
        let before = current;
        let start = monotonic_ns();
        if path == 0 {
            ros.say(text)?;
        } else {
            let id = daji_msgs::now_ns();
            iox.publish(&Instruction::new(id, text, 0, 0).map_err(|e| anyhow::anyhow!("{e}"))?)?;
        }
        let mut handover: Option<(u64, u64, bool)> = None; // (tick, ns, frame 0)
        let mut moved = None;
        while monotonic_ns() - start < 3_000_000_000 && moved.is_none() {
            let mut idle = true;
            while let Ok(Some(e)) = executed.receive() {
                idle = false;
                if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                    current = e.instruction_id;
                    if handover.is_none() && e.instruction_id != before {
                        handover = Some((e.tick, monotonic_ns() - start, e.frame == 0));
                    }
                }
            }
            take_states(&mut qd);
            if let Some((tick, ..)) = handover {
                let base = qd.iter().find(|(k, _)| *k == tick).map(|(_, v)| *v);
                if let Some(base) = base {
                    let changed = qd.iter().filter(|(k, _)| *k > tick).any(|(_, v)| {
                        let ss: f64 = (0..NUM_JOINTS)
                            .map(|j| ((v[j] - base[j]) as f64).powi(2))
                            .sum();
                        (ss / NUM_JOINTS as f64).sqrt() >= VISIBLE_RAD_S
                    });
                    if changed {
                        moved = Some(monotonic_ns() - start);
                    }
                }
                if monotonic_ns() - start > handover.map_or(0, |h| h.1) + 1_000_000_000 {
                    break;
                }
            }
            if idle {
                std::thread::sleep(Duration::from_micros(500));
            }
        }
        if i >= 2 * WARMUP {
            match handover {
                Some((_, ns, exact)) => got[path].push(Switched {
                    command_ns: ns,
                    moved_ns: moved,
                    exact,
                    stop: text == STOP,
                }),
                None => lost[path] += 1,
            }
        }
        // The gap is jittered over one chunk (300 ms) so that the switches land at every phase
        // of the chunk clock (a gap of a whole number of chunks would always hit the same one).
        let gap = ((gap_s + 0.3 * ((i as f64 * 0.618_034) % 1.0)) * 1e9) as u64;
        let left = gap - (monotonic_ns() - start).min(gap);
        std::thread::sleep(Duration::from_nanos(left));
    }
    // The observer's ports close first, so that the graph leaves no file in /dev/shm.
    drop((executed, states, iox, t));
    drop(g);
    // The DDS participant is left to the process exit.
    std::mem::forget(ros);
    let [a, b] = got;
    Ok([(a, lost[0]), (b, lost[1])])
}

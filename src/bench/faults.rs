//! `daji bench faults`: the realtime DAJI graph (launched by the supervisor) under faults, with
//! the robot walking: SIGKILL of the active DAJI-Act (the hot standby takes over), SIGKILL of
//! DAJI-Flow (respawned, resumes the instruction), an instruction flood on ROS 2, and as the
//! baseline SIGKILL of both Acts at once (a graph without a standby). Per fault: trials, robot
//! up, the longest interval between joint commands, states no command answered, time until the
//! graph is whole again, messages lost. As root it runs in a private network namespace.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use daji_control::intent::IntentSource;
use daji_msgs::{
    ExecutedIntent, Instruction, IntentChunk, JointCommand, NodeHealth, NodeStatus, RobotState,
};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::transport::{topics, Subscriber, Transport};

use super::graph::{LaunchedGraph, RosInstructions};

/// The pelvis above this is "up" (standing the G1's is ≈ 0.75 m; fallen < 0.3 m).
const UP_Z: f32 = 0.5;
use daji_control::act::hot_standby::STANDBY;

/// What the observer saw, stamped on the monotonic clock when it was taken in.
#[derive(Default)]
struct Record {
    /// (time, tick, pelvis z)
    states: Vec<(u64, u64, f32)>,
    /// (publish stamp (wall ns), state tick)
    commands: Vec<(u64, u64)>,
    /// (time, instruction id)
    chunks: Vec<(u64, u64)>,
    /// The newest executed intent from a chunk: (time, instruction id).
    executed: Option<(u64, u64)>,
    /// Every instruction that reached iceoryx2: (time, id).
    instructions: Vec<(u64, u64)>,
    /// name → (time seen, pid, kind, health, message)
    nodes: BTreeMap<String, (u64, u32, String, Option<NodeHealth>, String)>,
    /// (time, name, pid, message) of every status, in order.
    status_log: Vec<(u64, String, u32, String)>,
    /// pid → (time seen, uptime then).
    uptime: BTreeMap<u32, (u64, u64)>,
    /// Times of the ticks Act answered without a chunk's latent (held, stop, none).
    without_chunk: Vec<u64>,
}

/// A node killed before it has run this long counts as a quick failure in a row for the
/// supervisor (its respawn delay doubles); the trials kill each Act only after it.
const STABLE_NS: u64 = 10_500_000_000;

/// The `act` processes alive now (reported in the last 1.5 s, not killed): (name, pid, message).
fn live_acts(r: &Record, killed: &[u32]) -> Vec<(String, u32, String)> {
    let now = monotonic_ns();
    r.nodes
        .iter()
        .filter(|(_, (seen, pid, kind, h, _))| {
            kind == "act"
                && now - seen < 1_500_000_000
                && !killed.contains(pid)
                && !matches!(h, Some(NodeHealth::Stopping) | None)
        })
        .map(|(n, (_, pid, _, _, m))| (n.clone(), *pid, m.clone()))
        .collect()
}

/// The active Act (name, pid), once it has run `min_uptime_ns`, while a standby runs beside it.
fn pair(r: &Record, killed: &[u32], min_uptime_ns: u64) -> Option<(String, u32)> {
    let acts = live_acts(r, killed);
    let active = acts.iter().find(|a| !a.2.starts_with(STANDBY))?;
    let (seen, up) = r.uptime.get(&active.1).copied()?;
    let ran = up + monotonic_ns().saturating_sub(seen);
    (ran >= min_uptime_ns && acts.iter().any(|a| a.2.starts_with(STANDBY)))
        .then(|| (active.0.clone(), active.1))
}

struct Observer {
    states: Subscriber<RobotState>,
    commands: Subscriber<JointCommand>,
    chunks: Subscriber<IntentChunk>,
    executed: Subscriber<ExecutedIntent>,
    instructions: Subscriber<Instruction>,
    status: Subscriber<NodeStatus>,
    rec: Record,
}

impl Observer {
    fn new(t: &Transport) -> anyhow::Result<Self> {
        Ok(Self {
            states: t.observer::<RobotState>(topics::ROBOT_STATE)?,
            commands: t.observer::<JointCommand>(topics::JOINT_COMMAND)?,
            chunks: t.observer::<IntentChunk>(topics::INTENT_CHUNK)?,
            executed: t.observer::<ExecutedIntent>(topics::EXECUTED_INTENT)?,
            instructions: t.observer::<Instruction>(topics::INSTRUCTION)?,
            status: t.subscriber::<NodeStatus>(topics::DIAGNOSTICS)?,
            rec: Record::default(),
        })
    }

    /// Takes in everything queued.
    fn pump(&mut self) {
        let now = monotonic_ns();
        let r = &mut self.rec;
        while let Ok(Some(s)) = self.states.receive() {
            r.states.push((now, s.tick, s.privileged.base_pos[2]));
        }
        while let Ok(Some(c)) = self.commands.receive() {
            r.commands.push((c.header.stamp_ns, c.state_tick));
        }
        while let Ok(Some(c)) = self.chunks.receive() {
            r.chunks.push((now, c.instruction_id));
        }
        while let Ok(Some(e)) = self.executed.receive() {
            if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                r.executed = Some((now, e.instruction_id));
            } else {
                r.without_chunk.push(now);
            }
        }
        while let Ok(Some(i)) = self.instructions.receive() {
            r.instructions.push((now, i.id));
        }
        while let Ok(Some(s)) = self.status.receive() {
            let (name, msg) = (s.name(), s.message());
            r.status_log.push((now, name.clone(), s.pid, msg.clone()));
            r.uptime.insert(s.pid, (now, s.uptime_ns));
            r.nodes
                .insert(name, (now, s.pid, s.kind(), s.health(), msg));
        }
    }

    /// Pumps for `d`, every millisecond.
    fn watch(&mut self, d: Duration) {
        let end = monotonic_ns() + d.as_nanos() as u64;
        while monotonic_ns() < end {
            self.pump();
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Pumps until `f` holds (then its value) or `timeout` passes.
    fn until<T>(
        &mut self,
        timeout: Duration,
        mut f: impl FnMut(&Record) -> Option<T>,
    ) -> Option<T> {
        let end = monotonic_ns() + timeout.as_nanos() as u64;
        while monotonic_ns() < end {
            self.pump();
            if let Some(v) = f(&self.rec) {
                return Some(v);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        None
    }

    /// The number before `word` in the newest status line of the node of kind `kind` (the
    /// bridge's "in N", Flow's "N instructions superseded").
    fn status_count(&self, kind: &str, after: &str, before: &str) -> Option<u64> {
        let (_, (_, _, _, _, m)) = self.rec.nodes.iter().find(|(_, n)| n.2 == kind)?;
        let tail = match after {
            "" => m.as_str(),
            a => m.split_once(a)?.1,
        };
        let head = match before {
            "" => tail,
            b => tail.split_once(b)?.0,
        };
        head.split_whitespace()
            .last()?
            .trim_start_matches('(')
            .parse()
            .ok()
    }

    /// The lowest pelvis height seen in [from, to].
    fn min_z(&self, from: u64, to: u64) -> f32 {
        self.rec
            .states
            .iter()
            .filter(|s| s.0 >= from && s.0 <= to)
            .map(|s| s.2)
            .fold(f32::INFINITY, f32::min)
    }

    /// The longest interval between two commands published in [from, to] (wall stamps; the
    /// window is on the monotonic clock, mapped through the current offset).
    fn longest_command_gap(&self, from: u64, to: u64) -> u64 {
        let off = daji_msgs::now_ns() as i128 - monotonic_ns() as i128;
        let (a, b) = ((from as i128 + off) as u64, (to as i128 + off) as u64);
        let mut stamps: Vec<u64> = self
            .rec
            .commands
            .iter()
            .map(|c| c.0)
            .filter(|&t| t >= a && t <= b)
            .collect();
        stamps.sort_unstable();
        stamps.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0)
    }

    /// States in [from, to] that no command answered.
    fn unanswered(&self, from: u64, to: u64) -> usize {
        let answered: std::collections::HashSet<u64> =
            self.rec.commands.iter().map(|c| c.1).collect();
        self.rec
            .states
            .iter()
            .filter(|s| s.0 >= from && s.0 <= to && !answered.contains(&s.1))
            .count()
    }
}

fn kill(pid: u32) {
    // SAFETY: kill has no memory-safety preconditions.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
}

/// One fault's figures.
#[derive(Debug, Default, serde::Serialize)]
struct Outcome {
    fault: String,
    trials: usize,
    robot_up: usize,
    lowest_pelvis_m: f32,
    longest_command_gap_ms: f64,
    unanswered_states: usize,
    /// Until the graph is whole again (a standby running; chunks executing), worst trial.
    back_to_healthy_s: f64,
    messages_lost: usize,
    /// What else the fault's acceptance needs (the instruction resumed, the last executed…).
    ok: bool,
    note: String,
}

/// Pseudo-random phase in [0, 1) for trial `i` (golden-ratio sequence: every phase, no RNG).
fn phase(i: usize) -> f64 {
    (0.5 + i as f64 * 0.618_034) % 1.0
}

fn say(t: &daji_runtime::transport::Publisher<Instruction>, text: &str) -> anyhow::Result<u64> {
    let id = daji_msgs::now_ns();
    t.publish(&Instruction::new(id, text, 0, 0).map_err(|e| anyhow::anyhow!("{e}"))?)?;
    Ok(id)
}

/// Kills the active Act `trials` times at spread phases of the control period.
fn kill_active_act(
    o: &mut Observer,
    trials: usize,
    killed: &mut Vec<u32>,
) -> anyhow::Result<Outcome> {
    let mut out = Outcome {
        fault: "SIGKILL the active act".into(),
        trials,
        lowest_pelvis_m: f32::INFINITY,
        ok: true,
        ..Default::default()
    };
    for i in 0..trials {
        // Both members up, one standing by.
        let (name, pid) = o
            .until(Duration::from_secs(30), |r| pair(r, killed, STABLE_NS))
            .ok_or_else(|| anyhow::anyhow!("trial {i}: no active Act with a standby beside it"))?;
        o.watch(Duration::from_nanos((phase(i) * 20e6) as u64));
        let at = monotonic_ns();
        kill(pid);
        killed.push(pid);
        o.watch(Duration::from_secs(3));
        let end = monotonic_ns();
        // A new process of the killed node's name standing by.
        let respawned = o
            .until(Duration::from_secs(5), |r| {
                r.status_log
                    .iter()
                    .find(|s| s.0 > at && s.1 == name && s.2 != pid && s.3.starts_with(STANDBY))
                    .map(|s| s.0)
            })
            .map(|t| (t - at) as f64 / 1e9);
        let z = o.min_z(at, end);
        let gap = o.longest_command_gap(at - 500_000_000, end);
        // The last 100 ms may hold states whose commands are still on their way.
        let lost = o.unanswered(at, end - 100_000_000);
        println!(
            "  trial {i}: killed {name} (pid {pid}) at phase {:.2}: lowest pelvis {z:.3} m, \
             longest command interval {:.1} ms, {lost} states unanswered, new standby after {}",
            phase(i),
            gap as f64 / 1e6,
            respawned.map_or("—".into(), |s| format!("{s:.2} s"))
        );
        out.robot_up += usize::from(z > UP_Z);
        out.lowest_pelvis_m = out.lowest_pelvis_m.min(z);
        out.longest_command_gap_ms = out.longest_command_gap_ms.max(gap as f64 / 1e6);
        out.unanswered_states += lost;
        match respawned {
            Some(s) => out.back_to_healthy_s = out.back_to_healthy_s.max(s),
            None => out.ok = false,
        }
    }
    out.note = "a new standby within 2 s of each kill".into();
    out.ok &= out.back_to_healthy_s <= 2.0;
    Ok(out)
}

/// Kills Flow while the robot walks; the respawned Flow should carry on with the instruction.
fn kill_flow(o: &mut Observer, trials: usize) -> anyhow::Result<Outcome> {
    let mut out = Outcome {
        fault: "SIGKILL flow".into(),
        trials,
        lowest_pelvis_m: f32::INFINITY,
        ok: true,
        ..Default::default()
    };
    for i in 0..trials {
        let pid = o
            .until(Duration::from_secs(30), |r| {
                let f = r.nodes.get("flow")?;
                (f.3 == Some(NodeHealth::Ok)).then_some(f.1)
            })
            .ok_or_else(|| anyhow::anyhow!("trial {i}: flow is not running"))?;
        let before = o.rec.executed.map(|e| e.1);
        o.watch(Duration::from_nanos((phase(i) * 300e6) as u64));
        let at = monotonic_ns();
        kill(pid);
        // Chunks from the respawned Flow.
        let back = o.until(Duration::from_secs(60), |r| {
            r.chunks.iter().find(|c| c.0 > at + 50_000_000).map(|c| c.0)
        });
        o.watch(Duration::from_secs(2));
        let end = monotonic_ns();
        let z = o.min_z(at, end);
        let after = o
            .rec
            .executed
            .filter(|e| e.0 > back.unwrap_or(u64::MAX))
            .map(|e| e.1);
        let resumed = before.is_some() && after == before;
        println!(
            "  trial {i}: killed flow (pid {pid}): lowest pelvis {z:.3} m, chunks again after {}, \
             instruction {}",
            back.map_or("—".into(), |t| format!("{:.2} s", (t - at) as f64 / 1e9)),
            if resumed { "resumed" } else { "NOT resumed" }
        );
        out.robot_up += usize::from(z > UP_Z);
        out.lowest_pelvis_m = out.lowest_pelvis_m.min(z);
        out.longest_command_gap_ms = out
            .longest_command_gap_ms
            .max(o.longest_command_gap(at, end) as f64 / 1e6);
        out.unanswered_states += o.unanswered(at, end - 100_000_000);
        match back {
            Some(t) => out.back_to_healthy_s = out.back_to_healthy_s.max((t - at) as f64 / 1e9),
            None => out.ok = false,
        }
        out.ok &= resumed;
    }
    out.note = "the respawned Flow executes the same instruction".into();
    Ok(out)
}

/// `n` instructions on ROS 2 as fast as the bridge takes them; the last must be executed.
fn flood(o: &mut Observer, ros: &RosInstructions, n: usize) -> anyhow::Result<Outcome> {
    const TEXTS: [&str; 4] = ["turn left", "walk backward", "turn right", "walk forward"];
    let bridge_in = o.status_count("ros2", "in ", " dropped").unwrap_or(0);
    let at = monotonic_ns();
    let mut retries = 0usize;
    for i in 0..n {
        // The last one is "walk forward": the robot keeps walking if it wins.
        let text = TEXTS[(i + TEXTS.len() - n % TEXTS.len()) % TEXTS.len()];
        let mut tries = 0;
        while let Err(e) = ros.say(text) {
            tries += 1;
            anyhow::ensure!(tries < 1000, "publishing instruction {i}: {e}");
            o.pump();
            std::thread::sleep(Duration::from_micros(200));
        }
        retries += tries;
        if i % 8 == 0 {
            o.pump();
        }
    }
    let sent_s = (monotonic_ns() - at) as f64 / 1e9;
    o.watch(Duration::from_secs(2));
    // The bridge's count of messages taken from DDS (its status line, once a second).
    let arrived = o
        .status_count("ros2", "in ", " dropped")
        .map_or(0, |n| n.saturating_sub(bridge_in) as usize);
    let superseded = o.status_count("flow", "", " instructions superseded");
    let last = o.rec.instructions.last().map(|i| i.1);
    let executed = o.rec.executed.map(|e| e.1);
    o.watch(Duration::from_secs(2));
    let end = monotonic_ns();
    let chunk_gap = o
        .rec
        .chunks
        .iter()
        .filter(|c| c.0 >= at && c.0 <= end)
        .map(|c| c.0)
        .collect::<Vec<_>>()
        .windows(2)
        .map(|w| w[1] - w[0])
        .max()
        .unwrap_or(u64::MAX);
    let z = o.min_z(at, end);
    let last_executed = last.is_some() && executed == last;
    // Every tick of the flood window answered with a chunk's latent: no chunk came too late.
    let uncovered = o
        .rec
        .without_chunk
        .iter()
        .filter(|&&t| t >= at && t <= end)
        .count();
    println!(
        "  {n} instructions sent in {sent_s:.2} s ({retries} publish retries); the bridge took {arrived} \
         from DDS (its reader keeps the newest {}); Flow superseded {} in all; longest interval \
         between chunks {:.0} ms; {uncovered} ticks without a chunk's latent; last instruction {}",
        daji_ros2::Ros2Params::default().depth,
        superseded.map_or("?".into(), |n| n.to_string()),
        chunk_gap as f64 / 1e6,
        if last_executed { "executed" } else { "NOT executed" }
    );
    Ok(Outcome {
        fault: format!("{n} instructions on ROS 2 in {sent_s:.1} s"),
        trials: 1,
        robot_up: usize::from(z > UP_Z),
        lowest_pelvis_m: z,
        longest_command_gap_ms: o.longest_command_gap(at, end) as f64 / 1e6,
        unanswered_states: o.unanswered(at, end - 100_000_000),
        back_to_healthy_s: 0.0,
        messages_lost: n.saturating_sub(arrived),
        ok: last_executed && uncovered == 0,
        note: format!(
            "every tick had a chunk's latent ({uncovered} without; longest chunk interval {:.0} ms, \
             a chunk lasts 300 ms), the last instruction executed; lost: dropped by DDS keep-last \
             before the bridge",
            chunk_gap as f64 / 1e6
        ),
    })
}

/// The baseline: both Acts killed at once, as a graph without a standby loses its only Act.
fn kill_both_acts(o: &mut Observer, killed: &mut Vec<u32>) -> anyhow::Result<Outcome> {
    let acts = live_acts(&o.rec, killed);
    anyhow::ensure!(
        acts.len() == 2,
        "baseline: expected two act processes, found {acts:?}"
    );
    let at = monotonic_ns();
    for a in &acts {
        kill(a.1);
        killed.push(a.1);
    }
    // Whole again: commands flow (stamped after the kill) and the pair has formed.
    let wall_at = daji_msgs::now_ns();
    let back = o.until(Duration::from_secs(15), |r| {
        let flowing = r
            .commands
            .last()
            .is_some_and(|c| c.0 > wall_at + 100_000_000);
        (flowing && pair(r, killed, 0).is_some()).then(monotonic_ns)
    });
    o.watch(Duration::from_secs(3));
    let end = monotonic_ns();
    let z = o.min_z(at, end);
    let gap = o.longest_command_gap(at - 500_000_000, end);
    println!(
        "  killed both acts (pids {}): lowest pelvis {z:.3} m, longest command interval {:.0} ms",
        acts.iter()
            .map(|a| a.1.to_string())
            .collect::<Vec<_>>()
            .join(", "),
        gap as f64 / 1e6
    );
    Ok(Outcome {
        fault: "SIGKILL both acts (no standby: baseline)".into(),
        trials: 1,
        robot_up: usize::from(z > UP_Z),
        lowest_pelvis_m: z,
        longest_command_gap_ms: gap as f64 / 1e6,
        unanswered_states: o.unanswered(at, end - 100_000_000),
        back_to_healthy_s: back.map_or(f64::NAN, |t| (t - at) as f64 / 1e9),
        messages_lost: 0,
        ok: back.is_some(),
        note: "the graph recovers (both respawned, one active)".into(),
    })
}

pub fn run(
    graph: &Path,
    trials: usize,
    flood_n: usize,
    json: Option<PathBuf>,
) -> anyhow::Result<()> {
    anyhow::ensure!(trials > 0, "--trials > 0");
    if super::common::in_private_netns()? {
        return Ok(());
    }
    let g = LaunchedGraph::launch(
        graph,
        "benchfaults",
        &["recorder"],
        &["sim", "act", "flow", "ros2"],
    )?;
    println!(
        "faults: {} launched as graph {} (realtime; log {}), {}",
        graph.display(),
        g.name,
        g.log.display(),
        if super::common::in_netns() {
            "in a private network namespace (loopback only)"
        } else {
            "DDS restricted to loopback"
        }
    );
    // A writer history as deep as the flood: DDS drops none of it before the bridge reads it.
    let ros = RosInstructions::connect("bench_faults", flood_n.max(10))?;
    // The observer's ports close before the graph stops, so that no file of it is left.
    let results = {
        let t = Transport::new(&g.name, &format!("bench-faults-{}", std::process::id()))?;
        let mut o = Observer::new(&t)?;
        let iox = t.publisher::<Instruction>(topics::INSTRUCTION)?;
        o.until(Duration::from_secs(120), |r| r.executed)
            .ok_or_else(|| {
                anyhow::anyhow!("no chunk executed within 120 s (see {})", g.log.display())
            })?;
        say(&iox, "walk forward")?;
        o.watch(Duration::from_secs(4));
        println!("walking; act processes: {:?}", live_acts(&o.rec, &[]));

        let mut killed = Vec::new();
        let mut results = vec![kill_active_act(&mut o, trials, &mut killed)?];
        results.push(flood(&mut o, &ros, flood_n)?);
        o.watch(Duration::from_secs(2));
        results.push(kill_flow(&mut o, trials.min(3))?);
        results.push(kill_both_acts(&mut o, &mut killed)?);
        results
    };
    println!(
        "{:<42} {:>6} {:>9} {:>10} {:>13} {:>11} {:>11} {:>5}  ok",
        "fault",
        "trials",
        "robot up",
        "lowest z m",
        "longest cmd ms",
        "unanswered",
        "healthy s",
        "lost",
    );
    for r in &results {
        println!(
            "{:<42} {:>6} {:>8.0}% {:>10.3} {:>13.1} {:>11} {:>11.2} {:>5}  {} ({})",
            r.fault,
            r.trials,
            100.0 * r.robot_up as f64 / r.trials as f64,
            r.lowest_pelvis_m,
            r.longest_command_gap_ms,
            r.unanswered_states,
            r.back_to_healthy_s,
            r.messages_lost,
            if r.ok { "yes" } else { "NO" },
            r.note
        );
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&results)?)?;
    }
    drop(g);
    // Leave without tearing down the DDS participant from under its spinner thread.
    std::process::exit(0)
}

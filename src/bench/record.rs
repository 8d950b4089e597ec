//! `daji bench record`: the bag writer's throughput (messages/s, MB/s, cost per message) with
//! zstd, lz4 and no compression, against plain buffered file writes of the same CDR bytes (the
//! floor); then the recorder's CPU share while it records a running graph at 50 Hz.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};

use daji_msgs::{ExecutedIntent, IntentChunk, JointCommand, Message, NodeStatus, RobotState};
use daji_recorder::bag::{self, BagOptions, BagWriter, Compression};
use daji_runtime::telemetry::percentile;
use daji_runtime::transport::topics;

/// One second of a running graph per 50 ticks: state, command, executed intent each tick, a
/// chunk every 15 ticks, a status per node per 50 ticks (CDR, with its channel).
fn synthetic(ticks: usize) -> Vec<(usize, Vec<u8>)> {
    let ch = |t| bag::channel_by_daji_topic(t).expect("channel table");
    let (cs, cj, ce, cc, cd) = (
        ch(topics::ROBOT_STATE),
        ch(topics::JOINT_COMMAND),
        ch(topics::EXECUTED_INTENT),
        ch(topics::INTENT_CHUNK),
        ch(topics::DIAGNOSTICS),
    );
    let mut out = Vec::new();
    for k in 0..ticks {
        let t = k as f32 * 0.02;
        let mut s = RobotState::zeroed();
        s.header = daji_msgs::Header::new::<RobotState>(
            k as u64,
            1_700_000_000_000_000_000 + k as u64 * 20_000_000,
        );
        s.tick = k as u64;
        s.robot_time_ns = k as u64 * 20_000_000;
        for i in 0..29 {
            s.joints.q[i] = (t * (1.0 + i as f32 * 0.1)).sin() * 0.3;
            s.joints.dq[i] = (t * (1.0 + i as f32 * 0.1)).cos() * 0.9;
            s.joints.tau[i] = (t * 0.7 + i as f32).sin() * 5.0;
        }
        s.imu.quat_wxyz = [1.0, 0.01 * t.sin(), 0.02 * t.cos(), 0.0];
        out.push((cs, bag::to_cdr(&s.to_ros())));
        let mut c = JointCommand::zeroed();
        c.header = s.header;
        c.header.format = JointCommand::FORMAT;
        c.state_tick = s.tick;
        for (i, m) in c.motors.iter_mut().enumerate() {
            m.q = s.joints.q[i] + 0.01;
            m.kp = 100.0;
            m.kd = 2.0;
        }
        out.push((cj, bag::to_cdr(&c.to_ros())));
        let mut e = ExecutedIntent::zeroed();
        e.header = daji_msgs::Header::new::<ExecutedIntent>(k as u64, s.header.stamp_ns);
        e.tick = s.tick;
        for (i, v) in e.latent.iter_mut().enumerate() {
            *v = (t + i as f32).sin();
        }
        out.push((ce, bag::to_cdr(&e.to_ros())));
        if k % 15 == 0 {
            let mut chunk = IntentChunk::zeroed();
            chunk.header = daji_msgs::Header::new::<IntentChunk>(k as u64 / 15, s.header.stamp_ns);
            for (r, row) in chunk.latents.iter_mut().enumerate() {
                for (i, v) in row.iter_mut().enumerate() {
                    *v = (t + (r * 64 + i) as f32 * 0.37).sin();
                }
            }
            out.push((cc, bag::to_cdr(&chunk.to_ros())));
        }
        if k % 50 == 0 {
            for n in ["sim", "act", "flow", "ros2"] {
                let st = NodeStatus::new(n, n, 1);
                out.push((
                    cd,
                    bag::to_cdr(&daji_msgs::ros::DiagnosticArray {
                        header: Default::default(),
                        status: vec![st.to_ros()],
                    }),
                ));
            }
        }
    }
    out
}

struct Row {
    label: String,
    msgs_per_s: f64,
    mb_per_s: f64,
    p50_ns: u64,
    p99_ns: u64,
    file_mb: f64,
}

fn dir_bytes(d: &Path) -> u64 {
    std::fs::read_dir(d)
        .map(|r| {
            r.flatten()
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

pub fn run(ticks: usize, graph: &Path, seconds: f64) -> anyhow::Result<()> {
    let msgs = synthetic(ticks);
    let bytes: usize = msgs.iter().map(|(_, b)| b.len()).sum();
    println!(
        "record: {} messages ({:.1} MB of CDR) = {:.0} s of a 50 Hz graph (state, command, executed intent, chunks, status)",
        msgs.len(),
        bytes as f64 / 1e6,
        ticks as f64 / 50.0
    );
    let tmp = std::env::temp_dir().join(format!("daji-bench-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let mut rows = Vec::new();
    let mut channels: Vec<usize> = msgs.iter().map(|(c, _)| *c).collect();
    channels.sort_unstable();
    channels.dedup();

    // Floor: the same bytes appended to one buffered file.
    {
        std::fs::create_dir_all(&tmp)?;
        let mut f = std::io::BufWriter::new(std::fs::File::create(tmp.join("raw.bin"))?);
        let mut lat = Vec::with_capacity(msgs.len());
        let t0 = Instant::now();
        for (_, b) in &msgs {
            let a = Instant::now();
            f.write_all(b)?;
            lat.push(a.elapsed().as_nanos() as u64);
        }
        f.flush()?;
        f.get_ref().sync_all()?;
        let el = t0.elapsed().as_secs_f64();
        lat.sort_unstable();
        rows.push(Row {
            label: "raw file writes (baseline)".into(),
            msgs_per_s: msgs.len() as f64 / el,
            mb_per_s: bytes as f64 / 1e6 / el,
            p50_ns: percentile(&lat, 0.5),
            p99_ns: percentile(&lat, 0.99),
            file_mb: bytes as f64 / 1e6,
        });
        std::fs::remove_dir_all(&tmp)?;
    }
    for comp in [Compression::Zstd, Compression::Lz4, Compression::None] {
        let dir = tmp.join(format!("{comp:?}").to_lowercase());
        let mut w = BagWriter::create(
            &dir,
            channels.clone(),
            BagOptions {
                compression: comp,
                ..BagOptions::default()
            },
        )?;
        let mut lat = Vec::with_capacity(msgs.len());
        let t0 = Instant::now();
        for (k, (c, b)) in msgs.iter().enumerate() {
            let a = Instant::now();
            w.write(*c, k as u64, k as u64, b)?;
            // The recorder writes its chunk every 0.5 s of a 50 Hz graph: ≈ every 75 messages.
            if k % 75 == 74 {
                w.flush()?;
            }
            lat.push(a.elapsed().as_nanos() as u64);
        }
        w.finish()?;
        let el = t0.elapsed().as_secs_f64();
        lat.sort_unstable();
        rows.push(Row {
            label: format!("MCAP, {comp:?}")
                .to_lowercase()
                .replace("mcap", "MCAP"),
            msgs_per_s: msgs.len() as f64 / el,
            mb_per_s: bytes as f64 / 1e6 / el,
            p50_ns: percentile(&lat, 0.5),
            p99_ns: percentile(&lat, 0.99),
            file_mb: dir_bytes(&dir) as f64 / 1e6,
        });
    }
    let _ = std::fs::remove_dir_all(&tmp);
    println!(
        "{:<28} {:>12} {:>9} {:>12} {:>12} {:>9}",
        "writer", "messages/s", "MB/s", "p50 µs/msg", "p99 µs/msg", "file MB"
    );
    for r in &rows {
        println!(
            "{:<28} {:>12.0} {:>9.1} {:>12.2} {:>12.2} {:>9.2}",
            r.label,
            r.msgs_per_s,
            r.mb_per_s,
            r.p50_ns as f64 / 1e3,
            r.p99_ns as f64 / 1e3,
            r.file_mb
        );
    }
    let need = msgs.len() as f64 / (ticks as f64 / 50.0);
    println!("a 50 Hz graph produces ≈{need:.0} messages/s: the slowest writer above has {:.0}× headroom", rows.iter().map(|r| r.msgs_per_s).fold(f64::INFINITY, f64::min) / need);

    if seconds > 0.0 {
        cpu_share(graph, seconds)?;
    }
    Ok(())
}

fn cpu_ticks(pid: u32) -> anyhow::Result<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    let rest = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Fields after the name: state(0) … utime(11) stime(12).
    Ok(f[11].parse::<u64>()? + f[12].parse::<u64>()?)
}

/// Launches `graph`, records it with `daji record` for `seconds`, and reads the recorder's CPU
/// time from /proc.
fn cpu_share(graph: &Path, seconds: f64) -> anyhow::Result<()> {
    let g = daji_runtime::config::Graph::load(graph, &daji_nodes::check_node)?;
    anyhow::ensure!(
        !g.config.nodes.iter().any(|n| n.kind == "ros2"),
        "{}: pick a graph without a ros2 node (this benchmark starts it on the host)",
        graph.display()
    );
    let exe = std::env::current_exe()?;
    // A copy of the graph under a name of its own, stopped and cleaned when it goes out of scope.
    let launched = super::graph::LaunchedGraph::launch(graph, "benchrecord", &[], &[])?;
    std::thread::sleep(Duration::from_secs(8));
    let dir = std::env::temp_dir().join(format!("daji-bench-record-cpu-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rec = std::process::Command::new(&exe)
        .args(["record", "--graph", &launched.name, "--out"])
        .arg(&dir)
        .args(["--duration", &format!("{}", seconds + 1.0)])
        .stdout(std::process::Stdio::piped())
        .spawn()?;
    std::thread::sleep(Duration::from_secs(1));
    let hz = 100.0; // USER_HZ
    let c0 = cpu_ticks(rec.id())?;
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let c1 = cpu_ticks(rec.id())?;
    let el = t0.elapsed().as_secs_f64();
    let out = rec.wait_with_output()?;
    drop(launched);
    let summary = String::from_utf8_lossy(&out.stdout);
    println!(
        "recorder CPU while recording {} (zstd): {:.2} % of one core over {el:.0} s ({})",
        graph.display(),
        (c1 - c0) as f64 / hz / el * 100.0,
        summary.trim()
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

//! `daji bench …`: measured speed of the runtime's building blocks, each against a baseline
//! measured in the same run on the same machine.

use std::io::Read;
use std::ops::ControlFlow;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use clap::Subcommand;
use daji_msgs::{IntentChunk, Message};
use daji_runtime::executor::{monotonic_ns, run_periodic, sleep_until, PeriodicOptions, Schedule};
use daji_runtime::telemetry::{percentile, Telemetry};
use daji_runtime::transport::{self, event_loop, Transport};

#[derive(Subcommand)]
pub enum BenchCmd {
    /// Latency of a 3.8 KB IntentChunk between two processes: iceoryx2 with event wake-up vs a
    /// Unix socket.
    Transport {
        #[arg(long, default_value_t = 10_000)]
        samples: usize,
        /// Publication rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate_hz: f64,
    },
    /// Period error of a periodic task while another process burns a core: daji's absolute-
    /// deadline executor vs a relative-sleep loop.
    Executor {
        /// Seconds for each of the two loops.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        #[arg(long, default_value_t = 50.0)]
        rate_hz: f64,
        /// Do not start the core-burning process.
        #[arg(long)]
        no_load: bool,
        /// Also request SCHED_FIFO at this priority for the measured loops.
        #[arg(long)]
        fifo: Option<u32>,
    },
    /// Lockstep control ticks per second of the simulated G1, against raw `mj_step` on the same
    /// model and trajectory.
    Sim {
        /// Control ticks per measurement.
        #[arg(long, default_value_t = 2000)]
        ticks: u64,
        /// Graph file whose `sim` node parameters to use (model, dt, decimation).
        #[arg(long, default_value = "configs/g1_lockstep.toml")]
        graph: std::path::PathBuf,
    },
    /// ONNX policy call and full lockstep tick (observation + policy + physics) of a graph's
    /// onnx-policy on its sim.
    Policy {
        #[arg(long, default_value = "configs/teacher-walk.toml")]
        graph: std::path::PathBuf,
        #[arg(long, default_value_t = 2000)]
        ticks: usize,
    },
    /// One DAJI-Act tick (observation + E_prop + 2 DDIM calls + post-processing) with the
    /// paper-size network, against the numpy reference on the same weights.
    Act {
        /// Model manifest (default: a seeded paper-size model written to a temp folder).
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        #[arg(long, default_value = "configs/g1_lockstep.toml")]
        graph: std::path::PathBuf,
        #[arg(long, default_value_t = 5000)]
        ticks: usize,
        #[arg(long, default_value_t = 500)]
        reference_ticks: usize,
    },
    /// DAJI-Flow chunk latency (small and paper presets), text encoding and instruction-switch
    /// latency.
    Flow {
        #[arg(long, default_value_t = 50)]
        chunks: usize,
        #[arg(long, default_value_t = 5)]
        paper_chunks: usize,
    },
    /// IntentChunk between two processes over ROS 2 (ros2-client / RustDDS, loopback, reliable,
    /// CDR) against iceoryx2, in the same run. As root it runs in a private network namespace.
    Ros2 {
        #[arg(long, default_value_t = 5000)]
        samples: usize,
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
    },
    /// End to end on the realtime DAJI graph: instruction on ROS 2 /daji/instruction → first
    /// joint command from a latent of it, over many switches, against the same switches on
    /// iceoryx2. As root it runs in a private network namespace.
    E2e {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Switches measured per path (after 2 warm-up ones).
        #[arg(long, default_value_t = 50)]
        switches: usize,
        /// Seconds between switches (plus a jitter of up to one chunk, 0.3 s).
        #[arg(long, default_value_t = 1.5)]
        gap: f64,
    },
    /// DAJI-Act's compute time and state → command latency in the live main graph, with the
    /// graph's scheduling plan and without it, in one run. As root it runs in a private
    /// network namespace.
    Control {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Measured seconds per run.
        #[arg(long, default_value_t = 30)]
        seconds: u64,
    },
    /// The realtime DAJI graph under faults while the robot walks: SIGKILL of the active
    /// DAJI-Act (hot standby), of DAJI-Flow, an instruction flood on ROS 2, and both Acts at
    /// once as the baseline. As root it runs in a private network namespace.
    Faults {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Kills of the active Act (Flow: at most 3).
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// Instructions in the flood.
        #[arg(long, default_value_t = 2000)]
        flood: usize,
        /// Also write the figures as JSON.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
    /// Bag writer throughput (zstd, lz4, none) against plain file writes, and the recorder's
    /// CPU share while it records a running graph.
    Record {
        /// Ticks of synthetic 50 Hz graph traffic.
        #[arg(long, default_value_t = 15_000)]
        ticks: usize,
        /// Graph to launch and record for the CPU share (no ros2 node).
        #[arg(long, default_value = "configs/g1_act.toml")]
        graph: std::path::PathBuf,
        /// Seconds of recording for the CPU share (0: skip).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
    },
    /// (internal) subscriber side of the transport benchmark.
    #[command(hide = true)]
    TransportSub {
        #[arg(long)]
        mode: String,
        #[arg(long)]
        graph: String,
        #[arg(long)]
        samples: usize,
    },
    /// (internal) burns one core until killed.
    #[command(hide = true)]
    Burn,
}

pub(crate) const WARMUP: usize = 200;

const NETNS_ENV: &str = "DAJI_BENCH_NETNS";

/// Whether this process runs in the private network namespace [`in_private_netns`] made.
pub fn in_netns() -> bool {
    std::env::var_os(NETNS_ENV).is_some()
}

/// A benchmark that starts DDS: as root, re-runs this very command in a private network
/// namespace with only loopback (with a multicast route on it) and returns `true` once it has
/// finished there; otherwise (not root, or already inside) returns `false` and the caller goes
/// on, with DDS restricted to loopback.
pub fn in_private_netns() -> anyhow::Result<bool> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || in_netns() {
        return Ok(false);
    }
    let status = std::process::Command::new("unshare")
        .args(["-n", "sh", "-c"])
        .arg("ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\"")
        .arg(std::env::current_exe()?)
        .args(std::env::args_os().skip(1))
        .env(NETNS_ENV, "1")
        .status()?;
    anyhow::ensure!(
        status.success(),
        "benchmark in the private network namespace failed"
    );
    Ok(true)
}

pub fn run(cmd: BenchCmd) -> ExitCode {
    daji_runtime::signal::install();
    let r = match cmd {
        BenchCmd::Transport { samples, rate_hz } => bench_transport(samples, rate_hz),
        BenchCmd::Executor {
            duration,
            rate_hz,
            no_load,
            fifo,
        } => bench_executor(duration, rate_hz, no_load, fifo),
        BenchCmd::Sim { ticks, graph } => crate::bench_sim::run(ticks, &graph),
        BenchCmd::Policy { graph, ticks } => crate::bench_policy::run(&graph, ticks),
        BenchCmd::Act {
            model,
            graph,
            ticks,
            reference_ticks,
        } => {
            // candle sizes its thread pool from this on first use: one thread, like the
            // native path and the reference.
            std::env::set_var("RAYON_NUM_THREADS", "1");
            crate::bench_act::run(model, &graph, ticks, reference_ticks)
        }
        BenchCmd::Flow {
            chunks,
            paper_chunks,
        } => {
            if std::env::var_os("RAYON_NUM_THREADS").is_none() {
                std::env::set_var("RAYON_NUM_THREADS", "1");
            }
            crate::bench_flow::run(chunks, paper_chunks)
        }
        BenchCmd::Ros2 { samples, rate_hz } => crate::bench_ros2::run(samples, rate_hz),
        BenchCmd::E2e {
            graph,
            switches,
            gap,
        } => crate::bench_e2e::run(&graph, switches, gap),
        BenchCmd::Control { graph, seconds } => crate::bench_control::run(&graph, seconds),
        BenchCmd::Faults {
            graph,
            trials,
            flood,
            json,
        } => crate::bench_faults::run(&graph, trials, flood, json),
        BenchCmd::Record {
            ticks,
            graph,
            seconds,
        } => crate::bench_record::run(ticks, &graph, seconds),
        BenchCmd::TransportSub {
            mode,
            graph,
            samples,
        } => transport_sub(&mode, &graph, samples),
        BenchCmd::Burn => burn(),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji bench: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

pub(crate) struct Stats {
    n: usize,
    p50: u64,
    p99: u64,
    max: u64,
}

/// The CPU's model name (from /proc/cpuinfo), for bench headers: figures differ by CPU.
pub(crate) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

pub(crate) fn stats(mut v: Vec<u64>) -> Stats {
    v.sort_unstable();
    Stats {
        n: v.len(),
        p50: percentile(&v, 0.5),
        p99: percentile(&v, 0.99),
        max: v.last().copied().unwrap_or(0),
    }
}

pub(crate) fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

pub(crate) fn spawn_self(args: &[&str], fd3: Option<i32>) -> anyhow::Result<Child> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.arg("bench")
        .args(args)
        .stdout(Stdio::piped())
        .stdin(Stdio::null());
    // SAFETY: async-signal-safe calls only.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            if let Some(fd) = fd3 {
                if libc::dup2(fd, 3) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    Ok(cmd.spawn()?)
}

/// Reads the child's first stdout line (its "ready" or result line).
pub(crate) fn read_line(child: &mut Child) -> anyhow::Result<String> {
    let out = child
        .stdout
        .as_mut()
        .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut line = Vec::new();
    let mut byte = [0u8; 1];
    while out.read(&mut byte)? == 1 && byte[0] != b'\n' {
        line.push(byte[0]);
    }
    Ok(String::from_utf8_lossy(&line).into_owned())
}

fn bench_transport(samples: usize, rate_hz: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        samples > 0 && rate_hz > 0.0 && rate_hz <= 100_000.0,
        "samples > 0 and 0 < rate_hz ≤ 100000"
    );
    let graph = format!("bench{}", std::process::id());
    let total = samples + WARMUP;
    let period = (1e9 / rate_hz) as u64;
    let size = std::mem::size_of::<IntentChunk>();
    println!(
        "transport: IntentChunk ({size} bytes), {samples} samples after {WARMUP} warm-up, {rate_hz} Hz, process → process"
    );

    let iox = measure_iceoryx2(&graph, total, period)?;

    // Baseline: the same bytes over a Unix SOCK_SEQPACKET socket, blocking read in the child.
    let mut fds = [0; 2];
    // SAFETY: valid array for two descriptors.
    anyhow::ensure!(
        unsafe {
            libc::socketpair(
                libc::AF_UNIX,
                libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC,
                0,
                fds.as_mut_ptr(),
            )
        } == 0,
        "socketpair: {}",
        std::io::Error::last_os_error()
    );
    // SAFETY: fresh descriptors from socketpair.
    let (ours, theirs) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    let mut child = spawn_self(
        &[
            "transport-sub",
            "--mode",
            "uds",
            "--graph",
            &graph,
            "--samples",
            &total.to_string(),
        ],
        Some(theirs.as_raw_fd()),
    )?;
    drop(theirs);
    anyhow::ensure!(
        read_line(&mut child)? == "ready",
        "socket subscriber did not start"
    );
    let mut msg = IntentChunk::zeroed();
    let mut next = monotonic_ns() + 10_000_000;
    for i in 0..total {
        sleep_until(next);
        next += period;
        msg.header.seq = i as u64;
        msg.header.stamp_ns = daji_msgs::now_ns();
        msg.chunk_index = i as u64;
        msg.latents[0][0] = i as f32;
        // SAFETY: IntentChunk is plain old data; we send its bytes.
        let bytes = unsafe { std::slice::from_raw_parts(&msg as *const _ as *const u8, size) };
        // SAFETY: valid buffer and descriptor.
        let n = unsafe { libc::send(ours.as_raw_fd(), bytes.as_ptr().cast(), size, 0) };
        anyhow::ensure!(
            n == size as isize,
            "send: {}",
            std::io::Error::last_os_error()
        );
    }
    let uds = read_line(&mut child)?;
    child.wait()?;

    println!(
        "{:<28} {:>9} {:>9} {:>9} {:>8} {:>6}",
        "path", "p50 µs", "p99 µs", "max µs", "samples", "lost"
    );
    for (label, line) in [
        ("iceoryx2 + WaitSet (daji)", &iox),
        ("unix socket (baseline)", &uds),
    ] {
        let f: Vec<u64> = line
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        anyhow::ensure!(f.len() == 5, "{label}: unexpected result line {line:?}");
        println!(
            "{label:<28} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>6}",
            us(f[1]),
            us(f[2]),
            us(f[3]),
            f[0],
            f[4]
        );
    }
    let p50: f64 = iox
        .split_whitespace()
        .nth(1)
        .and_then(|x| x.parse::<u64>().ok())
        .map_or(f64::NAN, us);
    println!(
        "goal: iceoryx2 p50 ≤ 20 µs: {}",
        if p50 <= 20.0 { "met" } else { "NOT met" }
    );
    Ok(())
}

/// IntentChunk publisher here, iceoryx2 subscriber (WaitSet on its listener) in a child process;
/// the child's result line.
pub(crate) fn measure_iceoryx2(graph: &str, total: usize, period: u64) -> anyhow::Result<String> {
    let t = Transport::new(graph, "bench-pub")?;
    let publisher = t.publisher::<IntentChunk>("bench_chunk")?;
    let mut child = spawn_self(
        &[
            "transport-sub",
            "--mode",
            "iceoryx2",
            "--graph",
            graph,
            "--samples",
            &total.to_string(),
        ],
        None,
    )?;
    anyhow::ensure!(
        read_line(&mut child)? == "ready",
        "subscriber did not start"
    );
    daji_runtime::executor::set_min_timer_slack();
    let mut next = monotonic_ns() + 10_000_000;
    for i in 0..total {
        sleep_until(next);
        next += period;
        publisher.publish_with(|c| {
            c.chunk_index = i as u64;
            c.latents[0][0] = i as f32;
        })?;
    }
    let iox = read_line(&mut child)?;
    child.wait()?;
    drop(publisher);
    drop(t);
    let _ = transport::remove_graph_files(graph);
    Ok(iox)
}

/// Child side: receives `samples` messages, prints `count p50 p99 max lost` (ns) of the
/// post-warm-up latencies (receive time − publication stamp).
fn transport_sub(mode: &str, graph: &str, samples: usize) -> anyhow::Result<()> {
    let mut lat = Vec::with_capacity(samples);
    let mut received = 0usize;
    let idle_limit = Duration::from_secs(3);
    match mode {
        "iceoryx2" => {
            let t = Transport::new(graph, "bench-sub")?;
            let sub = t.subscriber::<IntentChunk>("bench_chunk")?;
            println!("ready");
            let mut last = Instant::now();
            event_loop(&[sub.listener()], Duration::from_millis(200), |_| {
                while let Ok(Some(c)) = sub.receive() {
                    let now = daji_msgs::now_ns();
                    if received >= WARMUP {
                        lat.push(now.saturating_sub(c.header.stamp_ns));
                    }
                    received += 1;
                    last = Instant::now();
                }
                if received >= samples || last.elapsed() > idle_limit {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            })?;
        }
        "uds" => {
            println!("ready");
            let size = std::mem::size_of::<IntentChunk>();
            let mut msg = IntentChunk::zeroed();
            // SAFETY: fd 3 was set up by the parent for us.
            let fd = unsafe { OwnedFd::from_raw_fd(3) };
            let tv = libc::timeval {
                tv_sec: 3,
                tv_usec: 0,
            };
            // SAFETY: valid option buffer.
            unsafe {
                libc::setsockopt(
                    fd.as_raw_fd(),
                    libc::SOL_SOCKET,
                    libc::SO_RCVTIMEO,
                    (&tv as *const libc::timeval).cast(),
                    std::mem::size_of::<libc::timeval>() as u32,
                )
            };
            while received < samples {
                // SAFETY: msg is plain old data of `size` bytes.
                let n = unsafe {
                    libc::recv(
                        fd.as_raw_fd(),
                        (&mut msg as *mut IntentChunk).cast(),
                        size,
                        0,
                    )
                };
                if n != size as isize {
                    break;
                }
                let now = daji_msgs::now_ns();
                if received >= WARMUP {
                    lat.push(now.saturating_sub(msg.header.stamp_ns));
                }
                received += 1;
            }
        }
        "ros2" => {
            received = crate::bench_ros2::subscribe(samples, &mut lat)?;
        }
        m => anyhow::bail!("unknown mode {m}"),
    }
    let lost = samples.saturating_sub(received);
    let s = stats(lat);
    println!("{} {} {} {} {lost}", s.n, s.p50, s.p99, s.max);
    Ok(())
}

fn burn() -> anyhow::Result<()> {
    let mut x = 0u64;
    while daji_runtime::signal::requested().is_none() {
        for _ in 0..1_000_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
    }
    Ok(())
}

/// Runs daji's executor for `cycles` periods; (wake error, interval jitter, misses, spin share).
fn measure_executor(
    graph: &str,
    period: u64,
    cycles: usize,
    spin_max_ns: u64,
) -> anyhow::Result<(Vec<u64>, Vec<u64>, u64, f64)> {
    let t = Transport::new(graph, "bench-exec")?;
    let mut tel = Telemetry::new(&t, "bench-exec", "bench")?;
    let mut err = Vec::with_capacity(cycles);
    let mut jitter = Vec::with_capacity(cycles);
    let mut prev_wake = None::<u64>;
    let opts = PeriodicOptions {
        period_ns: period,
        spin_max_ns,
    };
    let report = run_periodic(opts, &mut tel, |tick, _| {
        err.push(tick.wake_ns.saturating_sub(tick.release_ns));
        if let Some(p) = prev_wake {
            jitter.push((tick.wake_ns - p).abs_diff(period));
        }
        prev_wake = Some(tick.wake_ns);
        if err.len() >= cycles {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    anyhow::ensure!(daji_runtime::signal::requested().is_none(), "interrupted");
    let spin_share = report.spin_ns as f64 / (report.cycles.max(1) * period) as f64;
    Ok((err, jitter, tel.status.deadline_misses, spin_share))
}

fn bench_executor(
    duration: f64,
    rate_hz: f64,
    no_load: bool,
    fifo: Option<u32>,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        duration > 0.0 && rate_hz > 0.0 && rate_hz <= 10_000.0,
        "duration > 0, 0 < rate_hz ≤ 10000"
    );
    let period = (1e9 / rate_hz) as u64;
    let cycles = (duration * rate_hz) as usize;
    let mut burner = if no_load {
        None
    } else {
        Some(spawn_self(&["burn"], None)?)
    };
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let spin_default = daji_runtime::config::RtConfig::default().spin_max_us as u64 * 1000;
    println!(
        "executor: {rate_hz} Hz task, {duration} s per loop, {} on a {cpus}-CPU machine{}",
        if no_load {
            "no load"
        } else {
            "one core burned by another process"
        },
        fifo.map_or(String::new(), |p| format!(", SCHED_FIFO {p} requested"))
    );
    if let Some(p) = fifo {
        let a = daji_runtime::executor::apply_rt(&daji_runtime::config::RtConfig {
            fifo_priority: Some(p),
            lock_memory: true,
            ..Default::default()
        });
        if !a.warnings.is_empty() {
            println!("  (real-time settings refused: {})", a.warnings.join("; "));
        }
    }
    let graph = format!("bench{}", std::process::id());
    let spun = measure_executor(&graph, period, cycles, spin_default);
    let slept = spun.and_then(|s| measure_executor(&graph, period, cycles, 0).map(|p| (s, p)));
    let _ = transport::remove_graph_files(&graph);
    let (spun, slept) = slept?;

    // Baseline: work, then sleep one period (relative), as a naive loop does.
    let mut b_err = Vec::with_capacity(cycles);
    let mut b_jitter = Vec::with_capacity(cycles);
    let mut sched = Schedule::new(period, 0);
    let start = monotonic_ns() + period;
    sleep_until(start);
    let mut prev = start;
    for k in 0..cycles {
        let wake = monotonic_ns();
        let ideal = start + k as u64 * period;
        b_err.push(wake.saturating_sub(ideal));
        if k > 0 {
            b_jitter.push((wake - prev).abs_diff(period));
        }
        prev = wake;
        sched.finish(ideal, monotonic_ns());
        std::thread::sleep(Duration::from_nanos(period));
        if daji_runtime::signal::requested().is_some() {
            break;
        }
    }
    if let Some(b) = burner.as_mut() {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(b.id() as i32, libc::SIGTERM) };
        let _ = b.wait();
    }

    println!(
        "{:<40} {:>10} {:>10} {:>10} {:>13} {:>7} {:>9}",
        "loop", "err p50 µs", "err p99 µs", "err max µs", "jitter p99 µs", "misses", "spin CPU"
    );
    let row = |label: &str, e: Vec<u64>, j: Vec<u64>, misses: u64, spin: f64| {
        let (e, j) = (stats(e), stats(j));
        println!(
            "{label:<40} {:>10.1} {:>10.1} {:>10.1} {:>13.1} {:>7} {:>8.1}%",
            us(e.p50),
            us(e.p99),
            us(e.max),
            us(j.p99),
            misses,
            spin * 100.0
        );
        e
    };
    let d = row(
        &format!(
            "daji executor (abs. sleep + ≤{} µs spin)",
            spin_default / 1000
        ),
        spun.0,
        spun.1,
        spun.2,
        spun.3,
    );
    row(
        "daji executor, sleep only (spin_max_us=0)",
        slept.0,
        slept.1,
        slept.2,
        slept.3,
    );
    row(
        "relative sleep loop (baseline)",
        b_err,
        b_jitter,
        sched.deadline_misses,
        0.0,
    );
    println!("(err = wake-up − scheduled release on the absolute grid; misses = releases passed before the cycle ended;");
    println!(" the baseline drifts by its compute and wake-up latency every cycle)");
    println!(
        "goal: daji p99 ≤ 200 µs and 0 misses: {}",
        if us(d.p99) <= 200.0 && spun.2 == 0 {
            "met"
        } else {
            "NOT met"
        }
    );
    Ok(())
}

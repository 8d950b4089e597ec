//! `daji bench executor`: wake-up error and jitter of daji's periodic executor, idle and with
//! a core burnt.

use std::ops::ControlFlow;
use std::time::Duration;

use daji_runtime::executor::{monotonic_ns, run_periodic, sleep_until, PeriodicOptions, Schedule};
use daji_runtime::telemetry::Telemetry;
use daji_runtime::transport::{self, Transport};

use super::common::{spawn_self, stats, us};

pub(super) fn burn() -> anyhow::Result<()> {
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

pub(super) fn run(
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

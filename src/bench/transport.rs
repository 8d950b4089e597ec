//! `daji bench transport`: one 3.8 KB chunk from process to process over iceoryx2, sleeping on
//! the event and polling for the sample that is due (`rt.arrival_spin_us`), against a Unix
//! socket, in the same run.

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};

use daji_msgs::{IntentChunk, Message};
use daji_runtime::executor::{monotonic_ns, sleep_until};
use daji_runtime::transport::{self, Transport};

use super::common::{read_line, spawn_self, us, Received, WARMUP};

pub(super) fn run(samples: usize, rate_hz: f64, arrival_spin_us: u32) -> anyhow::Result<()> {
    anyhow::ensure!(
        samples > 0 && rate_hz > 0.0 && rate_hz <= 100_000.0,
        "samples > 0 and 0 < rate_hz ≤ 100000"
    );
    let graph = format!("bench{}", std::process::id());
    let total = samples + WARMUP;
    let period = (1e9 / rate_hz) as u64;
    let size = std::mem::size_of::<IntentChunk>();
    // A subscriber that polls must not share the publisher's CPU: the first two CPUs this
    // process may use (a cpuset need not start at 0), each subscriber confirming its own.
    // Neither is pinned unless the publisher is.
    let cpus = match daji_runtime::executor::allowed_cpus()[..] {
        [a, b, ..] => daji_runtime::executor::pin_to_cpu(a).map(|a| (a, b)),
        _ => None,
    };
    let sub_cpu = cpus.map(|(_, b)| b);
    let pinned = match cpus {
        Some((a, b)) => format!("publisher on CPU {a}, subscriber on CPU {b}"),
        None => "publisher and subscriber not pinned apart".to_string(),
    };
    println!(
        "transport: IntentChunk ({size} bytes), {samples} samples after {WARMUP} warm-up, {rate_hz} Hz, process → process ({pinned}); CPU: {}",
        super::common::cpu_model()
    );

    let iox = measure_iceoryx2(&graph, total, period, 0, sub_cpu)?;
    let spun = measure_iceoryx2(&graph, total, period, arrival_spin_us, sub_cpu)?;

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
    let total_arg = total.to_string();
    let mut args = vec!["transport-sub", "--mode", "uds", "--graph", &graph];
    args.extend(["--samples", &total_arg]);
    let cpu_arg = sub_cpu.map(|c| c.to_string());
    args.extend(cpu_arg.iter().flat_map(|c| ["--cpu", c.as_str()]));
    let mut child = spawn_self(&args, Some(theirs.as_raw_fd()))?;
    drop(theirs);
    subscriber_ready(&mut child, sub_cpu)?;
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
        "{:<34} {:>9} {:>9} {:>9} {:>8} {:>6} {:>9}",
        "path", "p50 µs", "p99 µs", "max µs", "samples", "lost", "polling"
    );
    let spin_label = format!("iceoryx2, arrival spin {arrival_spin_us} µs");
    let mut rows = Vec::new();
    for (label, line) in [
        ("iceoryx2, sleeping on the event", &iox),
        (spin_label.as_str(), &spun),
        ("unix socket (baseline)", &uds),
    ] {
        let r = Received::parse(label, line)?;
        println!(
            "{label:<34} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>6} {:>8.1}%",
            us(r.p50_ns),
            us(r.p99_ns),
            us(r.max_ns),
            r.count,
            r.lost,
            r.spin_share * 100.0
        );
        rows.push(r);
    }
    let ratio = |r: &Received| r.p50_ns as f64 / rows[2].p50_ns as f64;
    let (sleeping, spinning) = (ratio(&rows[0]), ratio(&rows[1]));
    println!(
        "iceoryx2 / socket p50: sleeping {sleeping:.2}×, arrival spin {spinning:.2}× (goal ≤ 0.8×: {}); \
         polling = share of the subscriber's run spent polling for due samples",
        if spinning <= 0.8 { "met" } else { "NOT met" }
    );
    Ok(())
}

/// IntentChunk publisher here, iceoryx2 subscriber (asleep on its listener, polling up to
/// `arrival_spin_us` for a due sample, on `sub_cpu` if given) in a child process; the child's
/// result line.
pub(crate) fn measure_iceoryx2(
    graph: &str,
    total: usize,
    period: u64,
    arrival_spin_us: u32,
    sub_cpu: Option<usize>,
) -> anyhow::Result<String> {
    let t = Transport::new(graph, "bench-pub")?;
    let publisher = t.publisher::<IntentChunk>("bench_chunk")?;
    let (total_arg, spin_arg) = (total.to_string(), arrival_spin_us.to_string());
    let mut args = vec!["transport-sub", "--mode", "iceoryx2", "--graph", graph];
    args.extend(["--samples", &total_arg, "--arrival-spin-us", &spin_arg]);
    let cpu_arg = sub_cpu.map(|c| c.to_string());
    args.extend(cpu_arg.iter().flat_map(|c| ["--cpu", c.as_str()]));
    let mut child = spawn_self(&args, None)?;
    subscriber_ready(&mut child, sub_cpu)?;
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

/// Waits for a `transport-sub` child's ready line, which lists the CPUs it runs on: an error
/// unless that is `cpu` alone, when it was asked to move there (a poller sharing the
/// publisher's CPU measures the scheduler, not the transport).
fn subscriber_ready(child: &mut std::process::Child, cpu: Option<usize>) -> anyhow::Result<()> {
    let line = read_line(child)?;
    let cpus = line
        .strip_prefix("ready ")
        .ok_or_else(|| anyhow::anyhow!("subscriber did not start (it said {line:?})"))?;
    if let Some(c) = cpu {
        anyhow::ensure!(
            cpus == format!("{:?}", [c]),
            "the subscriber runs on CPUs {cpus}, not on CPU {c} alone: not pinned"
        );
    }
    Ok(())
}

//! The receiving child process of `daji bench transport` and `daji bench ros2`: one per
//! transport (iceoryx2, Unix socket, ROS 2), each printing its latencies on one line.

use std::ops::ControlFlow;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::time::{Duration, Instant};

use daji_msgs::{IntentChunk, Message};
use daji_runtime::arrival::ArrivalSpin;
use daji_runtime::transport::{event_loop_spinning, Transport};

use super::common::{stats, WARMUP};

/// Child side: receives `samples` messages, prints `count p50 p99 max lost spin_share` (ns,
/// and the share of the run spent polling) of the post-warm-up latencies (receive time −
/// publication stamp).
pub(super) fn run(
    mode: &str,
    graph: &str,
    samples: usize,
    arrival_spin_us: u32,
    cpu: Option<usize>,
) -> anyhow::Result<()> {
    let mut spin = ArrivalSpin::new(1, arrival_spin_us as u64 * 1000);
    daji_runtime::executor::set_min_timer_slack();
    if let Some(c) = cpu {
        daji_runtime::executor::pin_to_cpu(c);
    }
    // "ready", then the CPUs this subscriber runs on, for the parent to check its pinning.
    let ready = format!("ready {:?}", daji_runtime::executor::allowed_cpus());
    let started = Instant::now();
    let mut lat = Vec::with_capacity(samples);
    let mut received = 0usize;
    let idle_limit = Duration::from_secs(3);
    match mode {
        "iceoryx2" => {
            let t = Transport::new(graph, "bench-sub")?;
            let sub = t.subscriber::<IntentChunk>("bench_chunk")?;
            println!("{ready}");
            let mut last = Instant::now();
            let wait = Duration::from_millis(200);
            event_loop_spinning(&[&sub], wait, &mut spin, |_| {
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
                    ControlFlow::Continue(wait)
                }
            })?;
        }
        "uds" => {
            println!("{ready}");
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
            received = super::ros2::subscribe(samples, &mut lat)?;
        }
        m => anyhow::bail!("unknown mode {m}"),
    }
    let lost = samples.saturating_sub(received);
    let spin_share = spin.spin_ns as f64 / started.elapsed().as_nanos() as f64;
    let s = stats(lat);
    println!(
        "{} {} {} {} {lost} {spin_share:.4}",
        s.n, s.p50, s.p99, s.max
    );
    Ok(())
}

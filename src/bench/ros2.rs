//! `daji bench ros2`: a 3.8 KB IntentChunk from one process to another over ROS 2 (the bridge's
//! path: `to_ros`, CDR, RustDDS reliable on loopback, `from_ros`) against iceoryx2 in the same
//! run. As root the benchmark re-executes itself in a private network namespace with only
//! loopback; otherwise DDS is restricted to loopback (the bridge's default).

use std::time::Duration;

use daji_msgs::ros::IntentChunkMsg;
use daji_msgs::{IntentChunk, Message};
use daji_ros2::dds::{self, Network};
use daji_runtime::executor::{monotonic_ns, sleep_until};
use futures::StreamExt;

use super::common::{read_line, spawn_self, us, Received, WARMUP};

const TOPIC: &str = "/daji/bench_intent";

fn endpoint() -> anyhow::Result<(ros2_client::Context, ros2_client::Node)> {
    let ctx = dds::context(0, &Network::Loopback)?;
    let node = dds::node(&ctx, &format!("bench_{}", std::process::id()))?;
    Ok((ctx, node))
}

pub fn run(samples: usize, rate_hz: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        samples > 0 && rate_hz > 0.0 && rate_hz <= 20_000.0,
        "samples > 0 and 0 < rate_hz ≤ 20000"
    );
    if super::common::in_private_netns()? {
        return Ok(());
    }
    let total = samples + WARMUP;
    let period = (1e9 / rate_hz) as u64;
    println!(
        "ros2: IntentChunk ({} bytes; 15 × 64 latents as daji_msgs/msg/IntentChunk in CDR), {samples} samples after {WARMUP} warm-up, {rate_hz} Hz, process → process, {}",
        std::mem::size_of::<IntentChunk>(),
        if super::common::in_netns() {
            "in a private network namespace (loopback only)"
        } else {
            "DDS restricted to loopback"
        }
    );
    let graph = format!("benchros{}", std::process::id());
    let iox = super::transport::measure_iceoryx2(&graph, total, period, 0, None)?;

    let (_ctx, mut node) = endpoint()?;
    let qos = dds::qos(true, 64);
    let publisher = dds::publisher::<IntentChunkMsg>(&mut node, TOPIC, &qos)?;
    let mut child = spawn_self(
        &[
            "transport-sub",
            "--mode",
            "ros2",
            "--graph",
            &graph,
            "--samples",
            &total.to_string(),
        ],
        None,
    )?;
    anyhow::ensure!(
        read_line(&mut child)? == "ready",
        "ROS 2 subscriber did not start"
    );
    // Discovery (SPDP/SEDP) on loopback: give the two participants time to match.
    std::thread::sleep(Duration::from_secs(2));
    daji_runtime::executor::set_min_timer_slack();
    let mut msg = IntentChunk::zeroed();
    let mut failed = 0usize;
    let mut next = monotonic_ns() + 10_000_000;
    for i in 0..total {
        sleep_until(next);
        next += period;
        msg.chunk_index = i as u64;
        msg.header.seq = i as u64;
        msg.latents[0][0] = i as f32;
        msg.header.stamp_ns = daji_msgs::now_ns();
        if publisher.publish(msg.to_ros()).is_err() {
            failed += 1;
        }
    }
    let ros = read_line(&mut child)?;
    child.wait()?;

    println!(
        "{:<34} {:>9} {:>9} {:>9} {:>8} {:>6}",
        "path", "p50 µs", "p99 µs", "max µs", "samples", "lost"
    );
    let mut p50 = [0.0; 2];
    for (k, (label, line)) in [
        ("iceoryx2, sleeping (same host)", &iox),
        ("ROS 2 (ros2-client, RustDDS)", &ros),
    ]
    .into_iter()
    .enumerate()
    {
        let r = Received::parse(label, line)?;
        p50[k] = us(r.p50_ns);
        println!(
            "{label:<34} {:>9.1} {:>9.1} {:>9.1} {:>8} {:>6}",
            us(r.p50_ns),
            us(r.p99_ns),
            us(r.max_ns),
            r.count,
            r.lost
        );
    }
    if failed > 0 {
        println!("ROS 2 publish refused (reliable window full): {failed}");
    }
    println!(
        "ROS 2 / iceoryx2 p50: {:.1}×. Use ROS 2 for intents only between hosts; the chunk lasts 300 ms.",
        p50[1] / p50[0]
    );
    Ok(())
}

/// Child side: receives `samples` chunks over ROS 2; post-warm-up latencies into `lat`.
pub fn subscribe(samples: usize, lat: &mut Vec<u64>) -> anyhow::Result<usize> {
    let (_ctx, mut node) = endpoint()?;
    let qos = dds::qos(true, 64);
    let sub = dds::subscription::<IntentChunkMsg>(&mut node, TOPIC, &qos)?;
    println!("ready");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()?;
    let mut received = 0usize;
    rt.block_on(async {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        while received < samples {
            match tokio::time::timeout(Duration::from_secs(5), stream.next()).await {
                Ok(Some(Ok((m, _)))) => {
                    let Ok(c) = IntentChunk::from_ros(&m) else {
                        continue;
                    };
                    let now = daji_msgs::now_ns();
                    if received >= WARMUP {
                        lat.push(now.saturating_sub(c.header.stamp_ns));
                    }
                    received += 1;
                }
                Ok(Some(Err(_))) => {}
                _ => break,
            }
        }
    });
    Ok(received)
}

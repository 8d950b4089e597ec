//! Smoke-test nodes for the runtime itself, like ROS 2's demo talker/listener: a periodic
//! publisher of intent chunks and an event-driven subscriber that checks what arrives.
//! They exercise the real transport, executor, telemetry and supervision between processes.

use std::ops::ControlFlow;
use std::time::Duration;

use daji_msgs::{IntentChunk, NodeHealth};
use daji_runtime::executor::{run_periodic, PeriodicOptions};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};
use daji_runtime::{executor, signal};
use serde::Deserialize;

use daji_runtime::kind::{check_params, NodeKind};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TalkerParams {
    /// Publication rate, Hz.
    pub rate_hz: f64,
    pub topic: String,
    /// Fault injection, for testing supervision: seconds before reporting ready (a slow model
    /// load), 0 = none.
    pub fault_start_delay_s: f64,
    /// Exit with code 1 this many seconds after start (before ready when it is shorter than
    /// the start delay; 0 = at once). Negative = never.
    pub fault_crash_after_s: f64,
    /// Keep running this long after a stop request (a node that is slow to stop).
    pub fault_stop_delay_s: f64,
}

impl Default for TalkerParams {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            topic: topics::INTENT_CHUNK.into(),
            fault_start_delay_s: 0.0,
            fault_crash_after_s: -1.0,
            fault_stop_delay_s: 0.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ListenerParams {
    pub topic: String,
    /// Seconds between summary log lines.
    pub report_every_s: f64,
}

impl Default for ListenerParams {
    fn default() -> Self {
        Self {
            topic: topics::INTENT_CHUNK.into(),
            report_every_s: 1.0,
        }
    }
}

pub const TALKER: NodeKind = NodeKind {
    name: "demo-talker",
    about: "publishes IntentChunk at a fixed rate (runtime smoke test)",
    check: |f, i, p| {
        check_params::<TalkerParams>(f, i, p)?;
        let t: TalkerParams = daji_runtime::config::parse_params(f, i, p)?;
        if !(t.rate_hz.is_finite() && t.rate_hz > 0.0 && t.rate_hz <= 10_000.0) {
            return Err(daji_runtime::config::ConfigError {
                file: f.to_path_buf(),
                key: format!("node[{i}].params.rate_hz"),
                position: None,
                message: format!("expected a rate in (0, 10000] Hz, found {}", t.rate_hz),
            });
        }
        Ok(())
    },
    run: run_talker,
};

pub const LISTENER: NodeKind = NodeKind {
    name: "demo-listener",
    about: "subscribes to IntentChunk and reports rate, gaps and latency (runtime smoke test)",
    check: check_params::<ListenerParams>,
    run: run_listener,
};

/// The latent pattern of chunk `index`: deterministic, so a listener can verify content.
pub fn pattern(index: u64, frame: usize, dim: usize) -> f32 {
    ((index as f32) * 0.1 + frame as f32 * 0.01 + dim as f32 * 0.001).sin()
}

fn run_talker(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: TalkerParams = ctx.params()?;
    let t0 = executor::monotonic_ns();
    let crash_at =
        (p.fault_crash_after_s >= 0.0).then(|| t0 + (p.fault_crash_after_s * 1e9) as u64);
    let crash = || -> anyhow::Result<()> {
        anyhow::bail!(
            "fault injection: crashing after {} s as configured",
            p.fault_crash_after_s
        )
    };
    let publisher = ctx.transport.publisher::<IntentChunk>(&p.topic)?;
    let ready_at = t0 + (p.fault_start_delay_s * 1e9) as u64;
    while executor::monotonic_ns() < ready_at && signal::requested().is_none() {
        if crash_at.is_some_and(|c| executor::monotonic_ns() >= c) {
            return crash();
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    if crash_at.is_some_and(|c| executor::monotonic_ns() >= c) {
        return crash();
    }
    ctx.ready();
    let period_ns = (1e9 / p.rate_hz) as u64;
    let mut result = Ok(());
    let mut crashed = false;
    let mut stop_requested_at = None;
    loop {
        run_periodic(
            PeriodicOptions::new(p.rate_hz, &ctx.config.rt),
            &mut ctx.telemetry,
            |tick, _| {
                if crash_at.is_some_and(|c| tick.wake_ns >= c) {
                    crashed = true;
                    return ControlFlow::Break(());
                }
                if let Some(at) = stop_requested_at {
                    if tick.wake_ns >= at + (p.fault_stop_delay_s * 1e9) as u64 {
                        return ControlFlow::Break(());
                    }
                }
                let sent = publisher.publish_with(|c| {
                    c.chunk_index = tick.index;
                    c.first_frame_ns = c.header.stamp_ns + period_ns;
                    for (f, row) in c.latents.iter_mut().enumerate() {
                        for (d, v) in row.iter_mut().enumerate() {
                            *v = pattern(tick.index, f, d);
                        }
                    }
                });
                match sent {
                    Ok(_) => ControlFlow::Continue(()),
                    Err(e) => {
                        result = Err(e);
                        ControlFlow::Break(())
                    }
                }
            },
        );
        if crashed {
            return crash();
        }
        // A stop request ended run_periodic; a slow-stopping node keeps going (ignoring further
        // signals) for fault_stop_delay_s.
        let delay_ns = (p.fault_stop_delay_s * 1e9) as u64;
        if signal::requested().is_some() && delay_ns > 0 && result.is_ok() {
            let now = executor::monotonic_ns();
            let at = *stop_requested_at.get_or_insert_with(|| {
                log::info!(
                    "stop requested; stopping in {} s (fault_stop_delay_s)",
                    p.fault_stop_delay_s
                );
                now
            });
            if now < at + delay_ns {
                signal::clear();
                continue;
            }
        }
        break;
    }
    ctx.telemetry
        .set_health(NodeHealth::Stopping, "shutting down");
    ctx.telemetry.maybe_publish(true);
    Ok(result?)
}

fn run_listener(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: ListenerParams = ctx.params()?;
    let sub = ctx.transport.subscriber::<IntentChunk>(&p.topic)?;
    ctx.ready();
    let report_ns = (p.report_every_s * 1e9) as u64;
    let (mut received, mut gaps, mut bad_content, mut last_seq) = (0u64, 0u64, 0u64, None::<u64>);
    let mut last_report = executor::monotonic_ns();
    let mut error = None;
    event_loop(&[sub.listener()], Duration::from_millis(100), |_| {
        loop {
            let t0 = executor::monotonic_ns();
            match sub.receive() {
                Ok(Some(c)) => {
                    let now = daji_msgs::now_ns();
                    if let Some(prev) = last_seq {
                        // A restarted talker starts again at 0; count only forward jumps.
                        if c.header.seq > prev + 1 {
                            gaps += c.header.seq - prev - 1;
                        }
                    }
                    last_seq = Some(c.header.seq);
                    if c.latents[14][63] != pattern(c.chunk_index, 14, 63) {
                        bad_content += 1;
                    }
                    received += 1;
                    ctx.telemetry
                        .period_error
                        .record(now.saturating_sub(c.header.stamp_ns));
                    ctx.telemetry.record_compute(executor::monotonic_ns() - t0);
                }
                Ok(None) => break,
                Err(e) => {
                    log::warn!("{e}");
                    ctx.telemetry.set_health(NodeHealth::Error, &e.to_string());
                    error = Some(e);
                    break;
                }
            }
        }
        let now = executor::monotonic_ns();
        if now - last_report >= report_ns {
            last_report = now;
            let lat = ctx.telemetry.period_error.stats();
            println!(
                "received {received} chunks, last seq {}, {gaps} lost, {bad_content} corrupt, latency p50 {:.1} µs",
                last_seq.map_or("-".into(), |s| s.to_string()),
                lat.p50_ns as f64 / 1e3
            );
        }
        ctx.keep_running()
    })?;
    match error {
        Some(e) => Err(e.into()),
        None => Ok(()),
    }
}

//! Smoke-test nodes for the runtime itself, like ROS 2's demo talker/listener: a periodic
//! publisher of intent chunks and an event-driven subscriber that checks what arrives.
//! They exercise the real transport, executor, telemetry and supervision between processes.

use std::path::Path;
use std::time::Duration;

use daji_msgs::IntentChunk;
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::node::NodeContext;
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::transport::{topics, Publisher, Subscriber};
use daji_runtime::wiring::Port;
use daji_runtime::{executor, signal};
use serde::Deserialize;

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

pub const TALKER: NodeKind = node_kind::<Talker>(
    "demo-talker",
    "publishes IntentChunk at a fixed rate (runtime smoke test)",
);

pub const LISTENER: NodeKind = node_kind::<Listener>(
    "demo-listener",
    "subscribes to IntentChunk and reports rate, gaps and latency (runtime smoke test)",
);

/// The latent pattern of chunk `index`: deterministic, so a listener can verify content.
pub fn pattern(index: u64, frame: usize, dim: usize) -> f32 {
    ((index as f32) * 0.1 + frame as f32 * 0.01 + dim as f32 * 0.001).sin()
}

pub struct Talker {
    p: TalkerParams,
    period_ns: u64,
    crash_at: Option<u64>,
}

impl Talker {
    fn crash(&self) -> anyhow::Error {
        anyhow::anyhow!(
            "fault injection: crashing after {} s as configured",
            self.p.fault_crash_after_s
        )
    }

    fn crashed(&self) -> bool {
        self.crash_at.is_some_and(|c| executor::monotonic_ns() >= c)
    }

    fn publish(&self, out: &Publisher<IntentChunk>, index: u64) -> anyhow::Result<()> {
        let period_ns = self.period_ns;
        out.publish_with(|c| {
            c.chunk_index = index;
            c.first_frame_ns = c.header.stamp_ns + period_ns;
            for (f, row) in c.latents.iter_mut().enumerate() {
                for (d, v) in row.iter_mut().enumerate() {
                    *v = pattern(index, f, d);
                }
            }
        })?;
        Ok(())
    }
}

impl Node for Talker {
    type Params = TalkerParams;
    type Ports = Publisher<IntentChunk>;

    fn ports(p: &TalkerParams) -> Vec<Port> {
        vec![Port::output::<IntentChunk>("chunks", &p.topic)]
    }

    fn check(p: &TalkerParams, _: &Path) -> Result<(), ParamError> {
        if p.rate_hz.is_finite() && p.rate_hz > 0.0 && p.rate_hz <= 10_000.0 {
            Ok(())
        } else {
            let found = format!("expected a rate in (0, 10000] Hz, found {}", p.rate_hz);
            Err(ParamError::new("rate_hz", found))
        }
    }

    fn setup(p: TalkerParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, Self::Ports)> {
        let t0 = executor::monotonic_ns();
        let crash_at =
            (p.fault_crash_after_s >= 0.0).then(|| t0 + (p.fault_crash_after_s * 1e9) as u64);
        let publisher = ctx.output::<IntentChunk>("chunks")?;
        let ready_at = t0 + (p.fault_start_delay_s * 1e9) as u64;
        let period_ns = (1e9 / p.rate_hz) as u64;
        let talker = Talker {
            p,
            period_ns,
            crash_at,
        };
        while executor::monotonic_ns() < ready_at && signal::requested().is_none() {
            if talker.crashed() {
                return Err(talker.crash());
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if talker.crashed() {
            return Err(talker.crash());
        }
        Ok((talker, publisher))
    }

    fn trigger<'p>(&self, _: &'p Self::Ports) -> Trigger<'p> {
        Trigger::at_rate(self.p.rate_hz)
    }

    fn step(&mut self, out: &Self::Ports, step: &mut Step) -> anyhow::Result<()> {
        if self.crashed() {
            return Err(self.crash());
        }
        self.publish(out, step.tick.map_or(0, |t| t.index))
    }

    /// A slow-stopping node (fault injection) keeps publishing for `fault_stop_delay_s`,
    /// ignoring further stop requests.
    fn stop(&mut self, out: &Self::Ports, _: &mut NodeContext) -> anyhow::Result<()> {
        if self.p.fault_stop_delay_s <= 0.0 {
            return Ok(());
        }
        log::info!(
            "stop requested; stopping in {} s (fault_stop_delay_s)",
            self.p.fault_stop_delay_s
        );
        let until = executor::monotonic_ns() + (self.p.fault_stop_delay_s * 1e9) as u64;
        let mut index = 0;
        while executor::monotonic_ns() < until {
            signal::clear();
            self.publish(out, index)?;
            index += 1;
            std::thread::sleep(Duration::from_nanos(self.period_ns));
        }
        Ok(())
    }
}

pub struct Listener {
    report_ns: u64,
    received: u64,
    gaps: u64,
    bad_content: u64,
    last_seq: Option<u64>,
    last_report: u64,
}

impl Node for Listener {
    type Params = ListenerParams;
    type Ports = Subscriber<IntentChunk>;

    fn ports(p: &ListenerParams) -> Vec<Port> {
        vec![Port::input::<IntentChunk>("chunks", &p.topic)]
    }

    fn setup(p: ListenerParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, Self::Ports)> {
        let sub = ctx.input::<IntentChunk>("chunks")?;
        let listener = Listener {
            report_ns: (p.report_every_s * 1e9) as u64,
            received: 0,
            gaps: 0,
            bad_content: 0,
            last_seq: None,
            last_report: executor::monotonic_ns(),
        };
        Ok((listener, sub))
    }

    fn trigger<'p>(&self, sub: &'p Self::Ports) -> Trigger<'p> {
        Trigger::on(vec![sub])
    }

    fn step(&mut self, sub: &Self::Ports, step: &mut Step) -> anyhow::Result<()> {
        while let Some(c) = sub.receive()? {
            let now = daji_msgs::now_ns();
            if let Some(prev) = self.last_seq {
                // A restarted talker starts again at 0; count only forward jumps.
                if c.header.seq > prev + 1 {
                    self.gaps += c.header.seq - prev - 1;
                }
            }
            self.last_seq = Some(c.header.seq);
            if c.latents[14][63] != pattern(c.chunk_index, 14, 63) {
                self.bad_content += 1;
            }
            self.received += 1;
            step.telemetry
                .period_error
                .record(now.saturating_sub(c.header.stamp_ns));
        }
        let now = executor::monotonic_ns();
        if now - self.last_report >= self.report_ns {
            self.last_report = now;
            let lat = step.telemetry.period_error.stats();
            println!(
                "received {} chunks, last seq {}, {} lost, {} corrupt, latency p50 {:.1} µs",
                self.received,
                self.last_seq.map_or("-".into(), |s| s.to_string()),
                self.gaps,
                self.bad_content,
                lat.p50_ns as f64 / 1e3
            );
        }
        Ok(())
    }
}

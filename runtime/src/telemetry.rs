//! Per-node timing telemetry, published as `NodeStatus` on the diagnostics topic.
//!
//! Recording a sample is allocation-free (a ring buffer and a histogram), so it can sit on a
//! control loop's critical path; percentiles are computed only when a status is published (1 Hz).

use std::time::{Duration, Instant};

use daji_msgs::status::TimingStats;
use daji_msgs::{Histogram, NodeHealth, NodeStatus};

use crate::transport::{topics, Publisher, Transport, TransportError};

/// Samples kept for the percentiles: about 10 s at 50 Hz.
pub const WINDOW: usize = 512;

/// A series of durations: recent window for p50/p99, whole-life max and histogram.
pub struct TimingRecorder {
    ring: Box<[u64; WINDOW]>,
    len: usize,
    next: usize,
    max: u64,
    hist: Histogram,
    scratch: Box<[u64; WINDOW]>,
}

impl Default for TimingRecorder {
    fn default() -> Self {
        Self {
            ring: Box::new([0; WINDOW]),
            len: 0,
            next: 0,
            max: 0,
            hist: Histogram::default(),
            scratch: Box::new([0; WINDOW]),
        }
    }
}

impl TimingRecorder {
    pub fn record(&mut self, ns: u64) {
        self.ring[self.next] = ns;
        self.next = (self.next + 1) % WINDOW;
        self.len = (self.len + 1).min(WINDOW);
        self.max = self.max.max(ns);
        self.hist.record(ns);
    }

    pub fn count(&self) -> u64 {
        self.hist.counts.iter().sum()
    }

    /// p50 / p99 over the window, max and histogram over all samples.
    pub fn stats(&mut self) -> TimingStats {
        let n = self.len;
        let s = &mut self.scratch[..n];
        s.copy_from_slice(&self.ring[..n]);
        s.sort_unstable();
        TimingStats {
            p50_ns: percentile(s, 0.50),
            p99_ns: percentile(s, 0.99),
            max_ns: self.max,
            hist: self.hist,
        }
    }
}

/// The q-quantile of sorted samples (nearest rank); 0 for none.
pub fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// A node's status and the publisher that reports it once per `interval`.
pub struct Telemetry {
    pub status: NodeStatus,
    pub period_error: TimingRecorder,
    pub compute: TimingRecorder,
    /// Time the current cycle spent waiting for input (not compute); see [`Self::record_wait`].
    waited_ns: u64,
    publisher: Publisher<NodeStatus>,
    started: Instant,
    last_publish: Option<Instant>,
    interval: Duration,
}

impl Telemetry {
    pub fn new(transport: &Transport, name: &str, kind: &str) -> Result<Self, TransportError> {
        Ok(Self {
            status: NodeStatus::new(name, kind, std::process::id()),
            period_error: TimingRecorder::default(),
            compute: TimingRecorder::default(),
            waited_ns: 0,
            publisher: transport.publisher(topics::DIAGNOSTICS)?,
            started: Instant::now(),
            last_publish: None,
            interval: Duration::from_secs(1),
        })
    }

    pub fn set_health(&mut self, health: NodeHealth, message: &str) {
        self.status.health = health as u32;
        self.status.set_message(message);
    }

    /// Records one processed event or cycle's compute time (less what the cycle reported
    /// with [`Self::record_wait`]).
    pub fn record_compute(&mut self, ns: u64) {
        self.status.cycles += 1;
        self.compute
            .record(ns.saturating_sub(std::mem::take(&mut self.waited_ns)));
    }

    /// A cycle that sleeps for its input (a periodic task waiting for a fresh state) reports
    /// the sleep here, so the compute figures stay compute.
    pub fn record_wait(&mut self, ns: u64) {
        self.waited_ns += ns;
    }

    /// Publishes the status when the interval has passed (or `force`).
    pub fn maybe_publish(&mut self, force: bool) {
        let now = Instant::now();
        if !force && self.last_publish.is_some_and(|t| now - t < self.interval) {
            return;
        }
        self.last_publish = Some(now);
        self.status.uptime_ns = (now - self.started).as_nanos() as u64;
        self.status.period_error = self.period_error.stats();
        self.status.compute = self.compute.stats();
        if let Err(e) = self.publisher.publish(&self.status) {
            log::debug!("status not published: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(percentile(&v, 0.5), 50);
        assert_eq!(percentile(&v, 0.99), 99);
        assert_eq!(percentile(&v, 1.0), 100);
        assert_eq!(percentile(&[], 0.5), 0);
    }

    #[test]
    fn recorder_keeps_a_window_and_a_lifetime_max() {
        let mut r = TimingRecorder::default();
        r.record(1_000_000);
        for _ in 0..WINDOW {
            r.record(10_000);
        }
        let s = r.stats();
        assert_eq!(s.p99_ns, 10_000, "the early outlier left the window");
        assert_eq!(s.max_ns, 1_000_000, "but the max remembers it");
        assert_eq!(r.count(), WINDOW as u64 + 1);
    }
}

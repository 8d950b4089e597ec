//! `NodeStatus`: each node's health and timing telemetry, published on the diagnostics topic.

use crate::ros::{DiagnosticStatus, KeyValue};
use crate::{impl_message, read_fixed_str, write_fixed_str, Header, Message, ZeroCopySend};

/// Buckets of a [`Histogram`]: bucket 0 counts values < 1 µs, bucket i (1..15) counts
/// [2^(i-1), 2^i) µs, the last bucket everything from 2^14 µs (16.4 ms) up.
pub const HIST_BUCKETS: usize = 16;

/// A log2 histogram of durations in microseconds.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("daji/Histogram/v1")]
pub struct Histogram {
    pub counts: [u64; HIST_BUCKETS],
}

impl Histogram {
    /// The bucket a duration (ns) falls in.
    pub fn bucket_of(ns: u64) -> usize {
        let us = ns / 1000;
        if us == 0 {
            0
        } else {
            ((64 - us.leading_zeros()) as usize).min(HIST_BUCKETS - 1)
        }
    }
    pub fn record(&mut self, ns: u64) {
        self.counts[Self::bucket_of(ns)] += 1;
    }
    /// Upper edge of bucket `i` in µs (`None` for the open last bucket).
    pub fn upper_us(i: usize) -> Option<u64> {
        (i < HIST_BUCKETS - 1).then(|| 1u64 << i)
    }
}

/// Coarse health, as `diagnostic_msgs/DiagnosticStatus` levels plus start/stop.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NodeHealth {
    Ok = 0,
    Warn = 1,
    Error = 2,
    Starting = 3,
    Stopping = 4,
}

impl NodeHealth {
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::Ok,
            1 => Self::Warn,
            2 => Self::Error,
            3 => Self::Starting,
            4 => Self::Stopping,
            _ => return None,
        })
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Warn => "warn",
            Self::Error => "error",
            Self::Starting => "starting",
            Self::Stopping => "stopping",
        }
    }
}

/// Summary statistics of a timing series, ns.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("daji/TimingStats/v1")]
pub struct TimingStats {
    /// Over the recent window (the last few hundred cycles).
    pub p50_ns: u64,
    pub p99_ns: u64,
    /// Over the node's whole life.
    pub max_ns: u64,
    pub hist: Histogram,
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/NodeStatus/v1")]
pub struct NodeStatus {
    pub header: Header,
    pub pid: u32,
    /// A [`NodeHealth`] value.
    pub health: u32,
    pub name: [u8; 48],
    pub kind: [u8; 32],
    /// Nominal period of the node's periodic task, ns (0 when it is purely event driven).
    pub period_ns: u64,
    /// Time since the node started, ns.
    pub uptime_ns: u64,
    /// Cycles (or events) processed.
    pub cycles: u64,
    /// Cycles whose work finished after the next release time.
    pub deadline_misses: u64,
    /// Whole periods skipped because a cycle ran that long.
    pub skipped_periods: u64,
    /// |actual wake-up − scheduled release|.
    pub period_error: TimingStats,
    /// Time spent in the cycle's work.
    pub compute: TimingStats,
    /// Bit 0: SCHED_FIFO active; bit 1: memory locked; bit 2: CPU affinity applied.
    pub rt_flags: u32,
    pub sched_priority: u32,
    /// Free text: the last warning or error.
    pub message: [u8; 128],
}
impl_message!(
    NodeStatus,
    "daji/NodeStatus/v1",
    kind = 6,
    version = 1,
    queue = 64,
    history = 0
);

impl NodeStatus {
    pub fn new(name: &str, kind: &str, pid: u32) -> Self {
        let mut s = Self::zeroed();
        write_fixed_str(&mut s.name, name);
        write_fixed_str(&mut s.kind, kind);
        s.pid = pid;
        s.health = NodeHealth::Starting as u32;
        s
    }
    pub fn name(&self) -> String {
        read_fixed_str(&self.name)
    }
    pub fn kind(&self) -> String {
        read_fixed_str(&self.kind)
    }
    pub fn message(&self) -> String {
        read_fixed_str(&self.message)
    }
    pub fn set_message(&mut self, m: &str) {
        write_fixed_str(&mut self.message, m);
    }
    pub fn health(&self) -> Option<NodeHealth> {
        NodeHealth::from_u32(self.health)
    }

    /// ROS 2 mapping: one `diagnostic_msgs/DiagnosticStatus` entry of `/diagnostics`.
    pub fn to_ros(&self) -> DiagnosticStatus {
        let level = match self.health() {
            Some(NodeHealth::Ok) => 0,
            Some(NodeHealth::Warn) | Some(NodeHealth::Starting) | Some(NodeHealth::Stopping) => 1,
            Some(NodeHealth::Error) | None => 2,
        };
        let kv = |k: &str, v: String| KeyValue {
            key: k.into(),
            value: v,
        };
        let us = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
        DiagnosticStatus {
            level,
            name: format!("daji/{}", self.name()),
            message: self.message(),
            hardware_id: self.kind(),
            values: vec![
                kv("pid", self.pid.to_string()),
                kv(
                    "health",
                    self.health().map_or("invalid", |h| h.as_str()).into(),
                ),
                kv("period_us", us(self.period_ns)),
                kv("cycles", self.cycles.to_string()),
                kv("deadline_misses", self.deadline_misses.to_string()),
                kv("skipped_periods", self.skipped_periods.to_string()),
                kv("period_error_p50_us", us(self.period_error.p50_ns)),
                kv("period_error_p99_us", us(self.period_error.p99_ns)),
                kv("period_error_max_us", us(self.period_error.max_ns)),
                kv("compute_p50_us", us(self.compute.p50_ns)),
                kv("compute_p99_us", us(self.compute.p99_ns)),
                kv("compute_max_us", us(self.compute.max_ns)),
                kv("rt_flags", self.rt_flags.to_string()),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_buckets_are_log2_microseconds() {
        assert_eq!(Histogram::bucket_of(500), 0);
        assert_eq!(Histogram::bucket_of(1_000), 1);
        assert_eq!(Histogram::bucket_of(1_999), 1);
        assert_eq!(Histogram::bucket_of(2_000), 2);
        assert_eq!(Histogram::bucket_of(150_000), 8); // 150 µs in [128, 256)
        assert_eq!(Histogram::bucket_of(u64::MAX), HIST_BUCKETS - 1);
        assert_eq!(Histogram::upper_us(8), Some(256));
    }

    #[test]
    fn status_maps_to_diagnostics() {
        let mut s = NodeStatus::new("act", "daji-act", 77);
        s.health = NodeHealth::Warn as u32;
        s.deadline_misses = 3;
        s.set_message("late state");
        let d = s.to_ros();
        assert_eq!(d.level, 1);
        assert_eq!(d.name, "daji/act");
        assert_eq!(d.message, "late state");
        assert!(d
            .values
            .iter()
            .any(|kv| kv.key == "deadline_misses" && kv.value == "3"));
    }
}

//! What the bridge counts per topic (received, dropped, published, failed) and the wall
//! clock it stamps ROS 2 messages with.

use std::sync::atomic::{AtomicU64, Ordering};

/// Per-topic counters shared by both threads (telemetry and logs).
#[derive(Default)]
pub(crate) struct Counters {
    pub(crate) received: AtomicU64,
    pub(crate) dropped: AtomicU64,
    pub(crate) published: AtomicU64,
    pub(crate) publish_failed: AtomicU64,
}

impl Counters {
    /// Counts a dropped message; logs the first ten, then every hundredth.
    pub(crate) fn drop_msg(&self, topic: &str, why: &dyn std::fmt::Display) {
        let n = self.dropped.fetch_add(1, Ordering::Relaxed) + 1;
        if n <= 10 || n.is_multiple_of(100) {
            log::warn!("{topic}: dropped message #{n}: {why}");
        }
    }
}

pub(crate) fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

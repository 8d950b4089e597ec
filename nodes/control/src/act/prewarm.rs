//! Warming DAJI-Act's weights just before the next state arrives.
//!
//! An Act process idles about 19 of every 20 ms. Meanwhile other processes (and, on a VM, other
//! guests) evict its weights and page-table entries from the caches, so a state-triggered
//! tick that starts cold takes twice as long as a warm one (`daji bench act`, the paced row).
//! States come at the control rate, so the next arrival is predictable: reading the weights
//! (one value per cache line) `prewarm_us` before it moves that cost off the critical path.

/// When to warm: `lead_ns` before each predicted state arrival.
#[derive(Debug, Clone)]
pub struct Prewarm {
    lead_ns: u64,
    period_ns: u64,
    /// The next warm-up, monotonic ns (0: no state seen yet).
    next_ns: u64,
}

impl Prewarm {
    /// `lead_ns` 0 disables it.
    pub fn new(lead_ns: u64, period_ns: u64) -> Self {
        Self {
            lead_ns: lead_ns.min(period_ns / 2),
            period_ns,
            next_ns: 0,
        }
    }

    /// A state arrived at `ns`: the next one is due a period later.
    pub fn state_arrived(&mut self, ns: u64) {
        if self.lead_ns > 0 {
            self.next_ns = ns + self.period_ns - self.lead_ns;
        }
    }

    /// True once per predicted arrival, when it is time to warm (at most one period late: a
    /// state that did not come is not warmed for again and again).
    pub fn due(&mut self, now: u64) -> bool {
        if self.next_ns == 0 || now < self.next_ns {
            return false;
        }
        let late = now - self.next_ns < self.period_ns;
        self.next_ns = 0;
        late
    }

    /// How long until the next warm-up, if one is pending.
    pub fn wait_ns(&self, now: u64) -> Option<u64> {
        (self.next_ns > 0).then(|| self.next_ns.saturating_sub(now))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warms_once_a_lead_before_each_predicted_state() {
        let mut w = Prewarm::new(1_000_000, 20_000_000);
        assert!(!w.due(5), "nothing before the first state");
        assert_eq!(w.wait_ns(5), None);
        w.state_arrived(100_000_000);
        assert_eq!(w.wait_ns(110_000_000), Some(9_000_000));
        assert!(!w.due(118_999_999));
        assert!(w.due(119_000_000));
        assert!(!w.due(119_500_000), "once per state");
        w.state_arrived(120_000_000);
        assert!(
            !w.due(200_000_000),
            "a state that never came is not warmed for late"
        );
        let mut off = Prewarm::new(0, 20_000_000);
        off.state_arrived(100_000_000);
        assert!(!off.due(119_500_000) && off.wait_ns(0).is_none());
    }
}

//! Bounded spinning for a message that is due.
//!
//! Waking a sleeping process costs more than the zero-copy hand-over itself: an event
//! notification is a datagram, and the wake-up behind it takes longer than a Unix socket's
//! whole copy. On the control path of a lockstep graph every tick waits for an answer that
//! comes within tens of microseconds (the command answering a state, the next state after the
//! physics step), on a steady beat. An event loop with an [`ArrivalSpin`] predicts the next
//! arrival from the last ones and polls for it in a window of at most `rt.arrival_spin_us`
//! that ends just after it is due: it sleeps on the event until the window opens (a timed
//! wake-up that the message's own notification may pre-empt), then polls the queue in shared
//! memory, and sleeps on the event again when nothing came by the window's end. A topic
//! without a steady beat (instructions, chunks, an idle topic) predicts nothing and is never
//! spun on, and no window is longer than the cap.

/// Predicts the next arrival on one topic from the spacing of the previous ones.
#[derive(Debug, Clone, Default)]
pub struct ArrivalBeat {
    last_ns: Option<u64>,
    /// Moving averages of the interval and of its deviation.
    period_ns: f64,
    dev_ns: f64,
    intervals: u32,
}

impl ArrivalBeat {
    /// Weight of the newest interval in the moving averages.
    const ALPHA: f64 = 1.0 / 8.0;
    /// Intervals seen before anything is predicted.
    const WARMUP: u32 = 8;
    /// A beat is steady when its intervals deviate by less than this share of the period.
    const STEADY: f64 = 0.25;

    /// Records an arrival seen at `now_ns`.
    pub fn arrived(&mut self, now_ns: u64) {
        if let Some(last) = self.last_ns {
            let interval = now_ns.saturating_sub(last) as f64;
            if self.intervals == 0 {
                self.period_ns = interval;
                self.dev_ns = 0.0;
            } else {
                let err = interval - self.period_ns;
                self.period_ns += Self::ALPHA * err;
                self.dev_ns += Self::ALPHA * (err.abs() - self.dev_ns);
            }
            self.intervals = self.intervals.saturating_add(1);
        }
        self.last_ns = Some(now_ns);
    }

    /// The next arrival and the typical deviation from it, ns, when the beat is steady.
    pub fn next(&self) -> Option<(u64, u64)> {
        let last = self.last_ns?;
        (self.intervals >= Self::WARMUP && self.dev_ns < Self::STEADY * self.period_ns)
            .then(|| (last + self.period_ns as u64, self.dev_ns as u64))
    }
}

/// When to poll for the next message of one topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SpinWindow {
    /// Which topic (its index in the loop's list).
    pub topic: usize,
    /// Poll from then until `end_ns`, ns.
    pub start_ns: u64,
    pub end_ns: u64,
}

/// The spin policy of one event loop: a beat per topic.
#[derive(Debug, Clone)]
pub struct ArrivalSpin {
    max_ns: u64,
    beats: Vec<ArrivalBeat>,
    /// Time spent polling, ns, and arrivals caught while polling.
    pub spin_ns: u64,
    pub caught: u64,
}

impl ArrivalSpin {
    /// Polls at most `max_ns` for each predicted arrival of `topics` topics (0: never).
    pub fn new(topics: usize, max_ns: u64) -> Self {
        Self {
            max_ns,
            beats: vec![ArrivalBeat::default(); topics],
            spin_ns: 0,
            caught: 0,
        }
    }

    pub fn enabled(&self) -> bool {
        self.max_ns > 0
    }

    /// Records that topic `i` delivered at `now_ns`.
    pub fn arrived(&mut self, i: usize, now_ns: u64) {
        if let Some(b) = self.beats.get_mut(i) {
            b.arrived(now_ns);
        }
    }

    /// The next window still open at `now_ns`: for the topic due first, `max_ns` of polling
    /// that ends twice its deviation (at least 5 µs, at most half the window) past the
    /// predicted arrival.
    pub fn window(&self, now_ns: u64) -> Option<SpinWindow> {
        if !self.enabled() {
            return None;
        }
        self.beats
            .iter()
            .enumerate()
            .filter_map(|(topic, b)| {
                let (due, dev) = b.next()?;
                let end_ns = due + (2 * dev + 5_000).min(self.max_ns / 2);
                (end_ns > now_ns).then_some(SpinWindow {
                    topic,
                    start_ns: end_ns.saturating_sub(self.max_ns),
                    end_ns,
                })
            })
            .min_by_key(|w| w.end_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_beat_is_predicted_and_an_irregular_one_is_not() {
        let mut b = ArrivalBeat::default();
        for k in 0..20u64 {
            b.arrived(1_000_000 * k + (k % 3) * 2_000);
        }
        let (due, dev) = b.next().expect("steady 1 kHz beat");
        assert!((due as i64 - 20_000_000).abs() < 10_000, "due {due}");
        assert!(dev < 10_000, "dev {dev}");

        let mut irregular = ArrivalBeat::default();
        let mut t = 0;
        for k in 0..40u64 {
            t += if k % 2 == 0 { 100_000 } else { 5_000_000 };
            irregular.arrived(t);
        }
        assert_eq!(irregular.next(), None, "bursty arrivals are not spun on");

        let mut few = ArrivalBeat::default();
        for k in 0..5u64 {
            few.arrived(k * 1_000_000);
        }
        assert_eq!(few.next(), None, "nothing predicted before the warm-up");
    }

    #[test]
    fn each_window_is_capped_and_ends_just_after_the_message_is_due() {
        let mut s = ArrivalSpin::new(2, 50_000);
        for k in 0..20u64 {
            s.arrived(0, k * 1_000_000);
            s.arrived(1, 5_000_000 + k * 700_000);
        }
        // Topic 0 is due at 20 ms, topic 1 at 19 ms.
        let w = s.window(18_500_000).expect("topic 1 is due next");
        assert_eq!(w.topic, 1);
        assert!(w.end_ns > 19_000_000 && w.end_ns <= 19_025_000, "{w:?}");
        assert_eq!(w.end_ns - w.start_ns, 50_000, "the window is the cap");
        assert_eq!(
            s.window(18_980_000),
            Some(w),
            "the same window while it is open"
        );
        let w0 = s.window(19_100_000).expect("topic 1's window has passed");
        assert_eq!(w0.topic, 0);
        assert!(w0.start_ns > 19_900_000 && w0.end_ns > 20_000_000);
        assert_eq!(s.window(20_100_000), None, "nothing is due any more");
        assert_eq!(
            ArrivalSpin::new(2, 0).window(19_990_000),
            None,
            "0 turns it off"
        );
    }
}

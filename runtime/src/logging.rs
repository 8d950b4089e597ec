//! A small stderr logger: `LEVEL message`, level from `DAJI_LOG` (error, warn, info, debug,
//! trace; default info). Under `daji launch` every line is prefixed with the node's name.

use log::{Level, LevelFilter, Log, Metadata, Record};
use std::io::Write;

struct Stderr;

impl Log for Stderr {
    fn enabled(&self, m: &Metadata) -> bool {
        m.level() <= log::max_level()
    }
    fn log(&self, r: &Record) {
        if !self.enabled(r.metadata()) {
            return;
        }
        // iceoryx2 is chatty at info; only its warnings and errors reach the user.
        if r.target().starts_with("iceoryx2") && r.level() > Level::Warn {
            return;
        }
        // RustDDS / ros2-client warn about transient discovery states (a peer's locators not yet
        // confirmed); at the default level only their errors are shown.
        // Two teardown messages are reported as errors too: leaving a multicast group on an
        // interface that is gone, and a node outliving its spinner.
        let dds = r.target().starts_with("rustdds") || r.target().starts_with("ros2_client");
        if dds
            && log::max_level() < LevelFilter::Debug
            && (r.level() > Level::Error
                || r.args().to_string().starts_with("leave_multicast_group")
                || r.args().to_string().starts_with("Cannot notify spin task"))
        {
            return;
        }
        let _ = writeln!(std::io::stderr().lock(), "{:<5} {}", r.level(), r.args());
    }
    fn flush(&self) {}
}

static LOGGER: Stderr = Stderr;

pub fn init() {
    let level = match std::env::var("DAJI_LOG").as_deref() {
        Ok("error") => LevelFilter::Error,
        Ok("warn") => LevelFilter::Warn,
        Ok("debug") => LevelFilter::Debug,
        Ok("trace") => LevelFilter::Trace,
        _ => LevelFilter::Info,
    };
    if log::set_logger(&LOGGER).is_ok() {
        log::set_max_level(level);
    }
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Warn);
}

/// Lets a repeated log line through at most once per `period_ns`, counting the ones held back,
/// so a flood of messages (a script sending instructions in a loop) cannot flood the log or
/// spend the node's time on logging.
#[derive(Debug, Clone)]
pub struct RateLimited {
    period_ns: u64,
    last_ns: Option<u64>,
    held_back: u64,
}

impl RateLimited {
    pub fn new(period: std::time::Duration) -> Self {
        Self {
            period_ns: period.as_nanos() as u64,
            last_ns: None,
            held_back: 0,
        }
    }

    /// `Some(n)` when a line may be logged now (`n` lines were held back since the last one),
    /// `None` when this one is held back.
    pub fn allow(&mut self, now_ns: u64) -> Option<u64> {
        match self.last_ns {
            Some(t) if now_ns.saturating_sub(t) < self.period_ns => {
                self.held_back += 1;
                None
            }
            _ => {
                self.last_ns = Some(now_ns);
                Some(std::mem::take(&mut self.held_back))
            }
        }
    }
}

#[cfg(test)]
mod rate_tests {
    use super::RateLimited;
    use std::time::Duration;

    #[test]
    fn one_line_per_period_and_the_count_of_the_rest() {
        let mut r = RateLimited::new(Duration::from_secs(1));
        assert_eq!(r.allow(0), Some(0));
        assert_eq!(r.allow(1), None);
        assert_eq!(r.allow(999_999_999), None);
        assert_eq!(r.allow(1_000_000_000), Some(2));
        assert_eq!(r.allow(1_000_000_001), None);
        assert_eq!(r.allow(5_000_000_000), Some(1));
    }
}

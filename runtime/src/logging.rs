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

//! The periodic executor: releases a task at absolute deadlines on CLOCK_MONOTONIC.
//!
//! Sleeping with `clock_nanosleep(TIMER_ABSTIME)` to precomputed release times means the period
//! never drifts with the time spent computing. A cycle that finishes after the next release
//! counts as a deadline miss; releases that already passed are skipped (counted), never run in a
//! burst: a late control command is a wrong command.
//!
//! Timed sleeps on virtual machines and non-RT kernels wake 50-500 µs late. So the executor
//! sleeps until a margin before the release and spins (`spin_loop`) for the rest. The margin
//! tracks the recently observed wake-up lateness (a decaying maximum) and is capped by
//! `rt.spin_max_us` (0 = never spin), so the CPU cost stays a few percent of one core at 50 Hz.

use std::ops::ControlFlow;

use crate::config::{BestEffortPolicy, RtConfig};
use crate::signal;
use crate::telemetry::Telemetry;

pub use crate::clock::monotonic_ns;

/// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns`. Returns false when a signal interrupted it.
pub fn sleep_until(deadline_ns: u64) -> bool {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: valid timespec; remaining time is not needed with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        match r {
            0 => return true,
            libc::EINTR => {
                if signal::requested().is_some() {
                    return false;
                }
            }
            _ => return true,
        }
    }
}

/// Asks for 1 ns timer slack: Linux lets a normal thread's timed sleeps end up to 50 µs late by
/// default, which would be half of the executor's whole period-error budget.
pub fn set_min_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes a plain integer.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
}

/// What [`apply_rt`] managed to set.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RtApplied {
    pub fifo_priority: Option<u32>,
    /// SCHED_IDLE / SCHED_BATCH or a raised nice value took effect.
    pub best_effort: bool,
    pub memory_locked: bool,
    pub affinity: Option<Vec<usize>>,
    /// One line per setting that was asked for and could not be applied.
    pub warnings: Vec<String>,
}

impl RtApplied {
    /// `NodeStatus::rt_flags` bits.
    pub fn flags(&self) -> u32 {
        (self.fifo_priority.is_some() as u32)
            | (self.memory_locked as u32) << 1
            | (self.affinity.is_some() as u32) << 2
            | (self.best_effort as u32) << 3
    }
}

/// Applies the real-time settings to the calling thread/process. Each one that the system refuses
/// (no CAP_SYS_NICE, RLIMIT_MEMLOCK, a CPU that does not exist) is logged as a warning and skipped.
pub fn apply_rt(cfg: &RtConfig) -> RtApplied {
    let mut out = RtApplied::default();
    let os_err = || std::io::Error::last_os_error();
    if let Some(cpus) = &cfg.cpus {
        // SAFETY: cpu_set_t is plain data; sched_setaffinity reads it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus {
                libc::CPU_SET(c, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                out.affinity = Some(cpus.clone());
            } else {
                out.warnings
                    .push(format!("CPU affinity {cpus:?} not applied: {}", os_err()));
            }
        }
    }
    if cfg.lock_memory {
        // SAFETY: mlockall has no memory-safety preconditions.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            out.memory_locked = true;
        } else {
            out.warnings
                .push(format!("mlockall not applied: {}", os_err()));
        }
    }
    if let Some(prio) = cfg.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio as i32,
        };
        // SAFETY: valid sched_param pointer.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            out.fifo_priority = Some(prio);
        } else {
            out.warnings.push(format!(
                "SCHED_FIFO priority {prio} not applied: {}",
                os_err()
            ));
        }
    }
    if let Some(policy) = cfg.policy {
        let (id, name) = match policy {
            BestEffortPolicy::Idle => (libc::SCHED_IDLE, "SCHED_IDLE"),
            BestEffortPolicy::Batch => (libc::SCHED_BATCH, "SCHED_BATCH"),
        };
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: valid sched_param pointer.
        if unsafe { libc::sched_setscheduler(0, id, &param) } == 0 {
            out.best_effort = true;
        } else {
            out.warnings
                .push(format!("{name} not applied: {}", os_err()));
        }
    }
    if let Some(nice) = cfg.nice {
        // SAFETY: setpriority takes plain integers (who = 0: this thread, on Linux).
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } == 0 {
            out.best_effort |= nice > 0;
        } else {
            out.warnings
                .push(format!("nice {nice} not applied: {}", os_err()));
        }
    }
    for w in &out.warnings {
        log::warn!("{w}; running without it");
    }
    out
}

/// Pins the calling thread to CPU `cpu` (modulo the machine's CPUs) when the machine has more
/// than one; the CPU it runs on, if pinned. A sender and a receiver that poll must not share a
/// CPU (the poller would keep the sender waiting). Counts the machine's online CPUs, not the
/// ones this process may use: a child of a pinned parent inherits the parent's single CPU, and
/// must still be able to move off it.
pub fn pin_to_cpu(cpu: usize) -> Option<usize> {
    // SAFETY: sysconf takes a plain integer.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
    if n < 2 {
        return None;
    }
    let cfg = RtConfig {
        cpus: Some(vec![cpu % n]),
        ..Default::default()
    };
    apply_rt(&cfg).affinity.map(|c| c[0])
}

/// The CPUs the calling thread may run on now (its affinity mask; empty if unreadable).
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity fills it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// One release of a periodic task.
#[derive(Debug, Clone, Copy)]
pub struct Tick {
    /// Cycle number, counting skipped releases.
    pub index: u64,
    /// Scheduled release, CLOCK_MONOTONIC ns.
    pub release_ns: u64,
    /// When the task actually woke, CLOCK_MONOTONIC ns.
    pub wake_ns: u64,
}

/// Period bookkeeping without the sleeping: testable with synthetic times.
#[derive(Debug, Clone)]
pub struct Schedule {
    pub period_ns: u64,
    pub next_release_ns: u64,
    pub index: u64,
    pub deadline_misses: u64,
    pub skipped_periods: u64,
}

impl Schedule {
    pub fn new(period_ns: u64, first_release_ns: u64) -> Self {
        assert!(period_ns > 0, "period must be positive");
        Self {
            period_ns,
            next_release_ns: first_release_ns,
            index: 0,
            deadline_misses: 0,
            skipped_periods: 0,
        }
    }

    /// Accounts for a cycle released at `release_ns` whose work ended at `end_ns`, and sets the
    /// next release: the following grid point, or the first one after `end_ns` if it overran.
    pub fn finish(&mut self, release_ns: u64, end_ns: u64) {
        let mut next = release_ns + self.period_ns;
        self.index += 1;
        if end_ns > next {
            self.deadline_misses += 1;
            let skip = (end_ns - next).div_ceil(self.period_ns);
            self.skipped_periods += skip;
            self.index += skip;
            next += skip * self.period_ns;
        }
        self.next_release_ns = next;
    }
}

/// The sleep-then-spin margin: a decaying maximum of how late timed sleeps wake up.
#[derive(Debug, Clone)]
pub struct SpinMargin {
    est_ns: f64,
    max_ns: u64,
}

impl SpinMargin {
    /// Headroom above the estimate.
    const PAD_NS: u64 = 30_000;
    /// Per-cycle decay of the estimate (half-life ≈ 700 cycles): late wake-ups on a VM come in
    /// bursts seconds apart, so the margin must remember them that long.
    const DECAY: f64 = 0.999;

    pub fn new(max_ns: u64) -> Self {
        Self {
            est_ns: 0.0,
            max_ns,
        }
    }

    /// How long before a release to wake up.
    pub fn margin_ns(&self) -> u64 {
        if self.max_ns == 0 {
            0
        } else {
            (self.est_ns as u64 + Self::PAD_NS).min(self.max_ns)
        }
    }

    /// Records how late a timed sleep woke.
    pub fn observe(&mut self, late_ns: u64) {
        self.est_ns = (self.est_ns * Self::DECAY).max(late_ns as f64);
    }
}

/// Options of [`run_periodic`].
#[derive(Debug, Clone, Copy)]
pub struct PeriodicOptions {
    pub period_ns: u64,
    /// Longest spin before a release, ns (0 = pure sleep).
    pub spin_max_ns: u64,
}

impl PeriodicOptions {
    /// A task at `rate_hz` with the node's `rt.spin_max_us`.
    pub fn new(rate_hz: f64, rt: &RtConfig) -> Self {
        Self {
            period_ns: (1e9 / rate_hz) as u64,
            spin_max_ns: rt.spin_max_us as u64 * 1000,
        }
    }
}

/// Per-run counters of [`run_periodic`] beyond the telemetry.
#[derive(Debug, Clone, Copy, Default)]
pub struct PeriodicReport {
    pub cycles: u64,
    /// Total time spent spinning before releases, ns.
    pub spin_ns: u64,
}

/// Runs `task` every period until it breaks or shutdown is requested, recording period
/// error, compute time and misses in `telemetry` (published at 1 Hz after a cycle's work).
pub fn run_periodic(
    opts: PeriodicOptions,
    telemetry: &mut Telemetry,
    mut task: impl FnMut(&Tick, &mut Telemetry) -> ControlFlow<()>,
) -> PeriodicReport {
    let period_ns = opts.period_ns;
    telemetry.status.period_ns = period_ns;
    set_min_timer_slack();
    let mut spin = SpinMargin::new(opts.spin_max_ns);
    let mut report = PeriodicReport::default();
    let mut sched = Schedule::new(period_ns, monotonic_ns() + period_ns);
    while signal::requested().is_none() {
        let release_ns = sched.next_release_ns;
        let coarse_ns = release_ns.saturating_sub(spin.margin_ns());
        if !sleep_until(coarse_ns) {
            break;
        }
        let mut wake_ns = monotonic_ns();
        spin.observe(wake_ns.saturating_sub(coarse_ns));
        if wake_ns < release_ns {
            let spin_start = wake_ns;
            while wake_ns < release_ns {
                std::hint::spin_loop();
                wake_ns = monotonic_ns();
            }
            report.spin_ns += wake_ns - spin_start;
        }
        let tick = Tick {
            index: sched.index,
            release_ns,
            wake_ns,
        };
        let flow = task(&tick, telemetry);
        let end_ns = monotonic_ns();
        sched.finish(release_ns, end_ns);
        report.cycles += 1;
        telemetry
            .period_error
            .record(wake_ns.saturating_sub(release_ns));
        telemetry.record_compute(end_ns - wake_ns);
        telemetry.status.deadline_misses = sched.deadline_misses;
        telemetry.status.skipped_periods = sched.skipped_periods;
        telemetry.maybe_publish(false);
        if flow.is_break() {
            break;
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_thread_confined_to_one_cpu_still_moves_to_the_cpu_it_is_given() {
        let cpus = allowed_cpus();
        let [a, b, ..] = cpus[..] else {
            return; // one CPU: nothing to move to
        };
        std::thread::spawn(move || {
            assert_eq!(pin_to_cpu(a), Some(a));
            assert_eq!(allowed_cpus(), vec![a]);
            // What a child of a parent pinned to one CPU starts with: that CPU alone.
            assert_eq!(pin_to_cpu(b), Some(b), "moved off the inherited CPU");
            assert_eq!(allowed_cpus(), vec![b]);
        })
        .join()
        .unwrap();
    }

    #[test]
    fn on_time_cycles_keep_the_grid() {
        let mut s = Schedule::new(20, 100);
        s.finish(100, 105);
        assert_eq!(s.next_release_ns, 120);
        s.finish(120, 139);
        assert_eq!(s.next_release_ns, 140);
        assert_eq!((s.deadline_misses, s.skipped_periods, s.index), (0, 0, 2));
    }

    #[test]
    fn an_overrun_is_a_miss_and_skips_passed_releases() {
        let mut s = Schedule::new(20, 100);
        // ends at 165: releases 120, 140 and 160 have passed; next is 180.
        s.finish(100, 165);
        assert_eq!(s.next_release_ns, 180);
        assert_eq!(s.deadline_misses, 1);
        assert_eq!(s.skipped_periods, 3);
        assert_eq!(s.index, 4);
    }

    #[test]
    fn spin_margin_follows_lateness_and_is_capped() {
        let mut m = SpinMargin::new(1_000_000);
        assert_eq!(m.margin_ns(), 30_000);
        m.observe(200_000);
        assert_eq!(m.margin_ns(), 230_000);
        m.observe(50_000_000);
        assert_eq!(m.margin_ns(), 1_000_000, "capped at spin_max");
        for _ in 0..20_000 {
            m.observe(0);
        }
        assert_eq!(m.margin_ns(), 30_000, "an old outlier decays away");
        assert_eq!(SpinMargin::new(0).margin_ns(), 0, "spinning disabled");
    }

    #[test]
    fn sleep_until_reaches_the_deadline() {
        let t0 = monotonic_ns();
        assert!(sleep_until(t0 + 2_000_000));
        assert!(monotonic_ns() >= t0 + 2_000_000);
    }

    #[test]
    fn refused_rt_settings_fall_back_with_warnings() {
        // A CPU index far beyond any machine cannot be applied: a warning, no panic.
        let applied = apply_rt(&RtConfig {
            cpus: Some(vec![1000]),
            ..RtConfig::default()
        });
        assert!(applied.affinity.is_none());
        assert_eq!(applied.warnings.len(), 1);
        assert!(applied.warnings[0].contains("CPU affinity"));
    }

    #[test]
    fn a_best_effort_thread_runs_sched_idle_at_a_raised_nice() {
        // On a thread of its own: the settings stay with it.
        std::thread::spawn(|| {
            let applied = apply_rt(&RtConfig {
                policy: Some(BestEffortPolicy::Idle),
                nice: Some(5),
                ..RtConfig::default()
            });
            assert!(applied.warnings.is_empty(), "{:?}", applied.warnings);
            assert!(applied.best_effort && applied.flags() & 8 != 0);
            // SAFETY: plain queries of the calling thread.
            unsafe {
                assert_eq!(libc::sched_getscheduler(0), libc::SCHED_IDLE);
                *libc::__errno_location() = 0;
                assert_eq!(libc::getpriority(libc::PRIO_PROCESS, 0), 5);
            }
        })
        .join()
        .unwrap();
    }
}

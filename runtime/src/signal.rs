//! Shutdown requests: SIGINT and SIGTERM set a flag that every loop of the process checks.
//!
//! The handler only stores to an atomic (async-signal-safe); sleeping calls are interrupted
//! (no SA_RESTART), so loops notice a request promptly.

use std::sync::atomic::{AtomicI32, Ordering};

static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Installs the SIGINT/SIGTERM handlers (idempotent).
pub fn install() {
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a plain sigaction with a handler that only touches an atomic.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(sig, &sa, std::ptr::null_mut());
        }
    }
}

/// The signal that requested shutdown, if any.
pub fn requested() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// Requests shutdown from inside the process (as if SIGTERM arrived).
pub fn request() {
    SIGNAL.store(libc::SIGTERM, Ordering::SeqCst);
}

/// Forgets a shutdown request (a node that deliberately finishes work before stopping).
pub fn clear() {
    SIGNAL.store(0, Ordering::SeqCst);
}

//! The CLI as a shell user meets it: output into a closed pipe ends quietly.

mod common;

use std::os::fd::FromRawFd;
use std::os::unix::process::ExitStatusExt;
use std::process::Stdio;

use common::*;

/// A pipe whose reader is already gone: writing to it fails with EPIPE.
fn closed_pipe() -> Stdio {
    let mut fds = [0; 2];
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    unsafe { libc::close(fds[0]) };
    unsafe { Stdio::from_raw_fd(fds[1]) }
}

#[test]
fn printing_into_a_closed_pipe_ends_quietly() {
    for args in [&["nodes"][..], &["train", "behaviours"], &["--help"]] {
        let out = daji()
            .args(args)
            .stdout(closed_pipe())
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "daji {args:?}: {err}"
        );
        assert!(
            out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
            "daji {args:?}: {:?}",
            out.status
        );
    }
}

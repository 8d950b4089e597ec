//! What the benches share: the CPU's name, percentiles, child bench processes and the private
//! network namespace DDS benches run in.

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};

use daji_runtime::telemetry::percentile;

/// Samples each bench discards before measuring (caches, page faults, first-use allocation).
pub(crate) const WARMUP: usize = 200;

const NETNS_ENV: &str = "DAJI_BENCH_NETNS";

/// Whether this process runs in the private network namespace [`in_private_netns`] made.
pub(crate) fn in_netns() -> bool {
    std::env::var_os(NETNS_ENV).is_some()
}

/// A benchmark that starts DDS: as root, re-runs this very command in a private network
/// namespace with only loopback (with a multicast route on it) and returns `true` once it has
/// finished there; otherwise (not root, or already inside) returns `false` and the caller goes
/// on, with DDS restricted to loopback.
pub(crate) fn in_private_netns() -> anyhow::Result<bool> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || in_netns() {
        return Ok(false);
    }
    let status = std::process::Command::new("unshare")
        .args(["-n", "sh", "-c"])
        .arg("ip link set lo up && ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\"")
        .arg(std::env::current_exe()?)
        .args(std::env::args_os().skip(1))
        .env(NETNS_ENV, "1")
        .status()?;
    anyhow::ensure!(
        status.success(),
        "benchmark in the private network namespace failed"
    );
    Ok(true)
}

pub(crate) struct Stats {
    pub n: usize,
    pub p50: u64,
    pub p99: u64,
    pub max: u64,
}

/// The CPU's model name with its family and model numbers (from /proc/cpuinfo), for bench
/// headers: figures differ by CPU, and a VM's model name ("AMD EPYC") can hide its generation.
pub(crate) fn cpu_model() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        info.lines()
            .find(|l| l.split(':').next().map(str::trim) == Some(key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    match (field("model name"), field("cpu family"), field("model")) {
        (Some(name), Some(family), Some(model)) => format!("{name}, family {family} model {model}"),
        (Some(name), _, _) => name,
        _ => std::env::consts::ARCH.to_string(),
    }
}

pub(crate) fn stats(mut v: Vec<u64>) -> Stats {
    v.sort_unstable();
    Stats {
        n: v.len(),
        p50: percentile(&v, 0.5),
        p99: percentile(&v, 0.99),
        max: v.last().copied().unwrap_or(0),
    }
}

pub(crate) fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

pub(crate) fn spawn_self(args: &[&str], fd3: Option<i32>) -> anyhow::Result<Child> {
    let mut cmd = Command::new(std::env::current_exe()?);
    cmd.arg("bench")
        .args(args)
        .stdout(Stdio::piped())
        .stdin(Stdio::null());
    // SAFETY: async-signal-safe calls only.
    unsafe {
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            if let Some(fd) = fd3 {
                if libc::dup2(fd, 3) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        });
    }
    Ok(cmd.spawn()?)
}

/// Reads the child's first stdout line (its "ready" or result line).
pub(crate) fn read_line(child: &mut Child) -> anyhow::Result<String> {
    let out = child
        .stdout
        .as_mut()
        .ok_or_else(|| anyhow::anyhow!("no stdout"))?;
    let mut line = Vec::new();
    let mut byte = [0u8; 1];
    while out.read(&mut byte)? == 1 && byte[0] != b'\n' {
        line.push(byte[0]);
    }
    Ok(String::from_utf8_lossy(&line).into_owned())
}

/// What a receiving child reports: latencies after the warm-up (ns), messages lost, and the
/// share of its run spent polling for due messages.
pub(super) struct Received {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    pub lost: u64,
    pub spin_share: f64,
}

impl Received {
    /// Reads the child's result line.
    pub fn parse(label: &str, line: &str) -> anyhow::Result<Self> {
        let f: Vec<&str> = line.split_whitespace().collect();
        let int = |i: usize| f.get(i).and_then(|x| x.parse::<u64>().ok());
        match (int(0), int(1), int(2), int(3), int(4), f.get(5)) {
            (Some(count), Some(p50_ns), Some(p99_ns), Some(max_ns), Some(lost), Some(share)) => {
                Ok(Self {
                    count,
                    p50_ns,
                    p99_ns,
                    max_ns,
                    lost,
                    spin_share: share.parse()?,
                })
            }
            _ => anyhow::bail!("{label}: unexpected result line {line:?}"),
        }
    }
}

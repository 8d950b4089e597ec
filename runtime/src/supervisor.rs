//! `daji launch`: runs a graph's nodes as child processes and keeps them running.
//!
//! - Nodes start in dependency order; each counts as started when it reports ready (see
//!   [`crate::node`]) within its `startup_timeout_s`.
//! - A node that exits is restarted per its `respawn` policy after `respawn_delay_s`, doubled
//!   for each consecutive quick failure, at most `respawn_max_retries` times.
//! - SIGINT or SIGTERM to the supervisor (or `--duration`) stops the graph as ROS 2 launch does:
//!   SIGINT to every node, SIGTERM after `sigint_timeout_s`, SIGKILL after `sigterm_timeout_s`
//!   more; every child is reaped and the graph's stale iceoryx2 resources are removed.
//! - Each node runs in its own process group (a terminal's Ctrl-C reaches only the supervisor,
//!   which then stops the graph in order) and gets SIGTERM if the supervisor dies.
//! - Every line a node prints is forwarded prefixed with `[name]`.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::config::{Graph, NodeConfig, RespawnPolicy};
use crate::node::READY_FD_ENV;
use crate::{signal, transport};

/// Exit codes of `daji launch`.
pub mod exit {
    /// The graph ran and was stopped by a signal or `--duration`.
    pub const OK: i32 = 0;
    /// A required node failed while running and exhausted its restarts.
    pub const NODE_FAILED: i32 = 1;
    /// Bad command line or graph file; nothing was started.
    pub const CONFIG: i32 = 2;
    /// A required node could not be started.
    pub const START_FAILED: i32 = 3;
}

/// A run that ended badly.
#[derive(Debug)]
pub struct LaunchFailure {
    pub code: i32,
    pub reason: String,
}

pub struct LaunchOptions {
    /// The executable that runs nodes as `EXE node KIND --graph FILE --name NAME`.
    pub exe: PathBuf,
    /// Stop the graph after this long.
    pub duration: Option<Duration>,
}

/// A node run by the supervisor is considered healthy after this long; its backoff then resets.
const STABLE_AFTER: Duration = Duration::from_secs(10);
const POLL: Duration = Duration::from_millis(10);

struct Managed {
    idx: usize,
    child: Option<Child>,
    ready_pipe: Option<std::fs::File>,
    started_at: Instant,
    restarts: u32,
    consecutive_failures: u32,
    respawn_at: Option<Instant>,
    gave_up: bool,
}

fn describe(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("was killed by signal {s} ({})", signal_name(s)),
        _ => "ended".to_string(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        _ => "other",
    }
}

/// Forwards a child's output line by line with a `[name]` prefix.
fn forward(name: String, stream: impl Read + Send + 'static, to_stderr: bool) {
    std::thread::spawn(move || {
        let reader = BufReader::new(stream);
        for line in reader.split(b'\n') {
            let Ok(line) = line else { break };
            let line = String::from_utf8_lossy(&line);
            if to_stderr {
                let _ = writeln!(std::io::stderr().lock(), "[{name}] {line}");
            } else {
                let _ = writeln!(std::io::stdout().lock(), "[{name}] {line}");
            }
        }
    });
}

fn pipe() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0; 2];
    // SAFETY: fds is a valid 2-element array.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: pipe2 returned two fresh descriptors we now own.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

/// Unix seconds of the graph's launch: taken once per supervisor process.
fn graph_started_s() -> u64 {
    static STARTED: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    *STARTED.get_or_init(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs())
    })
}

/// Starts `node`; `restarts` is how many times it was started before (its `$DAJI_RESTARTS`).
fn spawn(
    graph: &Graph,
    exe: &PathBuf,
    node: &NodeConfig,
    restarts: u32,
) -> std::io::Result<(Child, std::fs::File)> {
    let (read_end, write_end) = pipe()?;
    let w = write_end.as_raw_fd();
    let mut cmd = Command::new(exe);
    cmd.arg("node")
        .arg(&node.kind)
        .arg("--graph")
        .arg(&graph.file)
        .arg("--name")
        .arg(&node.name)
        .env(READY_FD_ENV, "3")
        .env("DAJI_GRAPH", graph.name())
        .env("DAJI_NODE", &node.name)
        .env(crate::node::RESTARTS_ENV, restarts.to_string())
        .env(
            crate::node::GRAPH_STARTED_ENV,
            graph_started_s().to_string(),
        )
        .envs(&node.env)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::setpgid(0, 0) != 0 || libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::dup2(w, 3) < 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut child = cmd.spawn()?;
    drop(write_end);
    forward(node.name.clone(), child.stdout.take().unwrap(), false);
    forward(node.name.clone(), child.stderr.take().unwrap(), true);
    Ok((child, std::fs::File::from(read_end)))
}

/// Polls a readiness pipe: Some(true) ready, Some(false) closed without ready, None not yet.
fn poll_ready(pipe: &mut std::fs::File, timeout: Duration) -> Option<bool> {
    let mut pfd = libc::pollfd {
        fd: pipe.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd.
    let n = unsafe { libc::poll(&mut pfd, 1, timeout.as_millis() as libc::c_int) };
    if n <= 0 {
        return None;
    }
    let mut buf = [0u8; 16];
    match pipe.read(&mut buf) {
        Ok(0) | Err(_) => Some(false),
        Ok(k) => Some(buf[..k].starts_with(b"ready")),
    }
}

fn kill_group(child: &Child, sig: i32) {
    // SAFETY: signalling our own child's process group.
    unsafe { libc::kill(-(child.id() as i32), sig) };
}

pub struct Supervisor {
    graph: Graph,
    opts: LaunchOptions,
    nodes: Vec<Managed>,
}

impl Supervisor {
    pub fn new(graph: Graph, opts: LaunchOptions) -> Self {
        Self {
            graph,
            opts,
            nodes: Vec::new(),
        }
    }

    fn cfg(&self, m: usize) -> &NodeConfig {
        &self.graph.config.nodes[self.nodes[m].idx]
    }

    fn say(&self, msg: &str) {
        let _ = writeln!(std::io::stderr().lock(), "[daji] {msg}");
    }

    /// Runs the graph until a signal, `--duration`, or a required node's failure.
    pub fn run(mut self) -> Result<(), LaunchFailure> {
        signal::install();
        match transport::cleanup_stale(self.graph.name()) {
            Ok(0) => {}
            Ok(n) => self.say(&format!(
                "removed stale iceoryx2 resources of {n} dead node(s)"
            )),
            Err(e) => self.say(&format!("warning: stale resource cleanup failed: {e}")),
        }
        let t0 = Instant::now();
        let result = self.start_all().and_then(|()| self.supervise(t0));
        self.shutdown();
        result
    }

    fn start_all(&mut self) -> Result<(), LaunchFailure> {
        for &idx in &self.graph.start_order.clone() {
            let node = self.graph.config.nodes[idx].clone();
            self.say(&format!("starting {} ({})", node.name, node.kind));
            let started = Instant::now();
            let outcome = match spawn(&self.graph, &self.opts.exe, &node, 0) {
                Err(e) => Err(format!("could not be spawned: {e}")),
                Ok((child, pipe)) => {
                    self.nodes.push(Managed {
                        idx,
                        child: Some(child),
                        ready_pipe: Some(pipe),
                        started_at: started,
                        restarts: 0,
                        consecutive_failures: 0,
                        respawn_at: None,
                        gave_up: false,
                    });
                    self.await_ready(
                        self.nodes.len() - 1,
                        Duration::from_secs_f64(node.startup_timeout_s),
                    )
                }
            };
            match outcome {
                Ok(()) => self.say(&format!(
                    "{} is ready ({:.2} s)",
                    node.name,
                    started.elapsed().as_secs_f64()
                )),
                Err(why) if signal::requested().is_some() => {
                    return Err(LaunchFailure {
                        code: exit::OK,
                        reason: format!("interrupted while starting {}: {why}", node.name),
                    })
                }
                Err(why) if node.required => {
                    return Err(LaunchFailure {
                        code: exit::START_FAILED,
                        reason: format!("required node {} {why}", node.name),
                    })
                }
                Err(why) => self.say(&format!(
                    "optional node {} {why}; continuing without it",
                    node.name
                )),
            }
        }
        Ok(())
    }

    fn await_ready(&mut self, m: usize, timeout: Duration) -> Result<(), String> {
        let deadline = Instant::now() + timeout;
        loop {
            if signal::requested().is_some() {
                return Err("was not ready yet".into());
            }
            let pipe = self.nodes[m].ready_pipe.as_mut().expect("pipe");
            match poll_ready(pipe, POLL) {
                Some(true) => {
                    self.nodes[m].ready_pipe = None;
                    return Ok(());
                }
                Some(false) => {
                    self.nodes[m].ready_pipe = None;
                    let status = self.nodes[m].child.as_mut().and_then(|c| c.wait().ok());
                    self.nodes[m].child = None;
                    return Err(format!(
                        "{} before it was ready",
                        status.map_or("ended".to_string(), describe)
                    ));
                }
                None => {}
            }
            if Instant::now() >= deadline {
                return Err(format!(
                    "did not report ready within {:.1} s (startup_timeout_s)",
                    timeout.as_secs_f64()
                ));
            }
        }
    }

    fn supervise(&mut self, t0: Instant) -> Result<(), LaunchFailure> {
        loop {
            if let Some(sig) = signal::requested() {
                self.say(&format!(
                    "{} received, stopping the graph",
                    signal_name(sig)
                ));
                return Ok(());
            }
            if self.opts.duration.is_some_and(|d| t0.elapsed() >= d) {
                self.say("duration reached, stopping the graph");
                return Ok(());
            }
            for m in 0..self.nodes.len() {
                self.check_node(m)?;
            }
            std::thread::sleep(POLL);
        }
    }

    fn check_node(&mut self, m: usize) -> Result<(), LaunchFailure> {
        let now = Instant::now();
        // A respawned node reports ready asynchronously.
        if let Some(pipe) = self.nodes[m].ready_pipe.as_mut() {
            if let Some(ok) = poll_ready(pipe, Duration::ZERO) {
                self.nodes[m].ready_pipe = None;
                if ok {
                    let name = self.cfg(m).name.clone();
                    self.say(&format!("{name} is ready again"));
                }
            }
        }
        if let Some(at) = self.nodes[m].respawn_at {
            if now >= at {
                self.nodes[m].respawn_at = None;
                let node = self.cfg(m).clone();
                match spawn(
                    &self.graph,
                    &self.opts.exe,
                    &node,
                    self.nodes[m].restarts + 1,
                ) {
                    Ok((child, pipe)) => {
                        let mm = &mut self.nodes[m];
                        mm.child = Some(child);
                        mm.ready_pipe = Some(pipe);
                        mm.started_at = now;
                        mm.restarts += 1;
                    }
                    Err(e) => self.say(&format!("respawning {} failed: {e}", node.name)),
                }
            }
            return Ok(());
        }
        let Some(child) = self.nodes[m].child.as_mut() else {
            return Ok(());
        };
        let Ok(Some(status)) = child.try_wait() else {
            return Ok(());
        };
        self.nodes[m].child = None;
        self.nodes[m].ready_pipe = None;
        let node = self.cfg(m).clone();
        let ran = now - self.nodes[m].started_at;
        let failed = !status.success();
        self.say(&format!(
            "{} {} after {:.1} s",
            node.name,
            describe(status),
            ran.as_secs_f64()
        ));
        let wants = match node.respawn {
            RespawnPolicy::Never => false,
            RespawnPolicy::OnFailure => failed,
            RespawnPolicy::Always => true,
        };
        let mm = &mut self.nodes[m];
        if ran >= STABLE_AFTER {
            mm.consecutive_failures = 0;
        }
        if wants && mm.restarts < node.respawn_max_retries {
            let delay = (node.respawn_delay_s * 2f64.powi(mm.consecutive_failures.min(16) as i32))
                .min(node.respawn_delay_max_s);
            mm.consecutive_failures += 1;
            mm.respawn_at = Some(now + Duration::from_secs_f64(delay));
            let attempt = mm.restarts + 1;
            self.say(&format!(
                "respawning {} in {delay:.2} s (restart {attempt} of {})",
                node.name, node.respawn_max_retries
            ));
            return Ok(());
        }
        mm.gave_up = wants;
        if node.required && (failed || wants) {
            let why = if wants {
                format!(
                    "required node {} {} and reached respawn_max_retries ({})",
                    node.name,
                    describe(status),
                    node.respawn_max_retries
                )
            } else {
                format!(
                    "required node {} {} (respawn = never)",
                    node.name,
                    describe(status)
                )
            };
            return Err(LaunchFailure {
                code: exit::NODE_FAILED,
                reason: why,
            });
        }
        Ok(())
    }

    /// SIGINT → SIGTERM → SIGKILL, reaping every child, then stale-resource cleanup.
    fn shutdown(&mut self) {
        let sc = self.graph.config.supervisor.clone();
        for (sig, wait) in [
            (libc::SIGINT, sc.sigint_timeout_s),
            (libc::SIGTERM, sc.sigterm_timeout_s),
            (libc::SIGKILL, 5.0),
        ] {
            let alive: Vec<usize> = (0..self.nodes.len())
                .filter(|&m| self.nodes[m].child.is_some())
                .collect();
            if alive.is_empty() {
                break;
            }
            if sig != libc::SIGINT {
                let names: Vec<&str> = alive.iter().map(|&m| self.cfg(m).name.as_str()).collect();
                self.say(&format!(
                    "sending {} to {}",
                    signal_name(sig),
                    names.join(", ")
                ));
            }
            // Reverse start order: consumers stop before their producers.
            for &m in alive.iter().rev() {
                kill_group(self.nodes[m].child.as_ref().unwrap(), sig);
            }
            let deadline = Instant::now() + Duration::from_secs_f64(wait);
            loop {
                for m in 0..self.nodes.len() {
                    if let Some(c) = self.nodes[m].child.as_mut() {
                        if let Ok(Some(status)) = c.try_wait() {
                            let name = self.cfg(m).name.clone();
                            self.nodes[m].child = None;
                            if sig != libc::SIGINT || !status.success() {
                                self.say(&format!("{name} {}", describe(status)));
                            }
                        }
                    }
                }
                if self.nodes.iter().all(|m| m.child.is_none()) || Instant::now() >= deadline {
                    break;
                }
                std::thread::sleep(POLL);
            }
        }
        match transport::remove_graph_files(self.graph.name()) {
            Ok(0) => {}
            Ok(n) => self.say(&format!("removed stale iceoryx2 resources of {n} node(s)")),
            Err(e) => self.say(&format!("warning: stale resource cleanup failed: {e}")),
        }
        self.say("graph stopped");
    }
}

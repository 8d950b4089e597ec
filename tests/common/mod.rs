//! Helpers for the end-to-end tests: run the real `daji` binary, watch its output, inspect
//! processes and shared memory.
#![allow(dead_code)]

pub mod netns;

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

pub fn daji() -> Command {
    Command::new(env!("CARGO_BIN_EXE_daji"))
}

/// A graph name no other test (or test run) uses.
pub fn unique_graph(tag: &str) -> String {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{tag}{}x{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    )
}

/// The shipped G1 scene, absolute.
pub fn g1_model() -> PathBuf {
    daji_msgs::assets::g1_scene().canonicalize().unwrap()
}

/// A graph file's header and `sim` node (the G1 scene, `mode` = realtime or lockstep); the
/// caller appends its controller node.
pub fn sim_graph_head(graph: &str, mode: &str) -> String {
    format!(
        "[graph]\nname = \"{graph}\"\n[[node]]\nname = \"sim\"\nkind = \"sim\"\nrespawn = \"never\"\nparams = {{ model = \"{}\", mode = \"{mode}\" }}\n",
        g1_model().display()
    )
}

/// `daji echo TOPIC --graph GRAPH --count N --timeout S` with piped output.
pub fn spawn_echo(topic: &str, graph: &str, count: u32, timeout_s: u32) -> Child {
    daji()
        .args([
            "echo",
            topic,
            "--graph",
            graph,
            "--count",
            &count.to_string(),
            "--timeout",
            &timeout_s.to_string(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Removes a test graph's shared-memory files when dropped (declare it before any
/// `Transport` of the test, so that it drops after them).
pub struct CleanGraph(pub String);

impl Drop for CleanGraph {
    fn drop(&mut self) {
        let _ = daji_runtime::transport::remove_graph_files(&self.0);
    }
}

/// Writes `text` to a fresh graph file and returns its path.
pub fn write_graph(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join("daji-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// Files of `graph` in /dev/shm.
pub fn shm_files(graph: &str) -> Vec<String> {
    let prefix = format!("daji_{graph}_");
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// (pid, command line) of the direct children of `pid`.
pub fn children(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        // Fields after the parenthesised command name: state ppid ...
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
            continue;
        };
        let ppid: u32 = rest
            .split_whitespace()
            .nth(1)
            .and_then(|x| x.parse().ok())
            .unwrap_or(0);
        if ppid == pid {
            let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            out.push((p, cmd));
        }
    }
    out
}

/// True while `pid` exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !matches!(
            stat.rsplit_once(')')
                .and_then(|(_, r)| r.split_whitespace().next()),
            Some("Z") | Some("X")
        ),
        Err(_) => false,
    }
}

/// A running `daji launch` whose stdout and stderr lines arrive on a channel.
pub struct Launched {
    pub child: Child,
    pub lines: Receiver<(Instant, String)>,
    pub seen: Vec<String>,
}

impl Launched {
    pub fn start(graph_file: &std::path::Path, extra: &[&str]) -> Self {
        let mut cmd = daji();
        cmd.arg("launch").arg(graph_file).args(extra);
        Self::spawn(cmd)
    }

    /// Runs `cmd` (e.g. `daji launch` inside a network namespace) and collects its output.
    pub fn spawn(mut cmd: Command) -> Self {
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, rx) = channel();
        for stream in [
            Box::new(child.stdout.take().unwrap()) as Box<dyn std::io::Read + Send>,
            Box::new(child.stderr.take().unwrap()),
        ] {
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines().map_while(Result::ok) {
                    let _ = tx.send((Instant::now(), line));
                }
            });
        }
        Launched {
            child,
            lines: rx,
            seen: Vec::new(),
        }
    }

    /// Waits for a line containing `needle`; returns when it arrived.
    pub fn wait_for(&mut self, needle: &str, timeout: Duration) -> Option<Instant> {
        let deadline = Instant::now() + timeout;
        while let Some(left) = deadline.checked_duration_since(Instant::now()) {
            match self.lines.recv_timeout(left) {
                Ok((t, l)) => {
                    let hit = l.contains(needle);
                    self.seen.push(l);
                    if hit {
                        return Some(t);
                    }
                }
                Err(_) => break,
            }
        }
        None
    }

    pub fn output(&mut self) -> String {
        while let Ok((_, l)) = self.lines.try_recv() {
            self.seen.push(l);
        }
        self.seen.join("\n")
    }

    pub fn signal(&self, sig: i32) {
        unsafe { libc::kill(self.child.id() as i32, sig) };
    }

    /// Waits for the supervisor to exit; its exit code.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

impl Drop for Launched {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The shipped G1 URDF, absolute.
pub fn g1_urdf() -> PathBuf {
    daji_msgs::assets::g1_urdf().canonicalize().unwrap()
}

/// `daji KIND init --out DIR EXTRA…` (KIND = act or flow: a seeded, untrained model) into a
/// fresh folder named after `tag`; returns its manifest.
pub fn init_model(kind: &str, tag: &str, extra: &[&str]) -> PathBuf {
    let dir = std::env::temp_dir()
        .join("daji-tests")
        .join(format!("{kind}-model-{tag}-{}", std::process::id()));
    let out = daji()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([kind, "init", "--out"])
        .arg(&dir)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir.join("manifest.toml")
}

/// The repository root (tests run `daji` from there, as the README does).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh scratch path for this test process: `$TMP/daji-{tag}-{pid}` (removed first).
pub fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("daji-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `daji ARGS` from the repository root; panics with its output unless it succeeds.
pub fn run_ok(args: &[&str]) -> String {
    let out = daji().current_dir(repo()).args(args).output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "daji {}:\n{text}", args.join(" "));
    text
}

/// `daji eval ARGS --json FILE`, and the JSON it wrote.
pub fn eval_json(args: &[&str], tag: &str) -> serde_json::Value {
    let f = tmp(tag).with_extension("json");
    let mut a: Vec<&str> = args.to_vec();
    let fs = f.display().to_string();
    a.extend(["--json", &fs]);
    run_ok(&a);
    let v = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    let _ = std::fs::remove_file(&f);
    v
}

/// The summary row of scenario `name` in an eval JSON.
pub fn summary<'a>(v: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    v["summary"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["scenario"] == name)
        .unwrap_or_else(|| panic!("no {name} in {v}"))
}

/// `tests/bag/read_bag.py` (two independent MCAP readers from .deps/): its JSON line.
pub fn bag_readers(args: &[&str]) -> serde_json::Value {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new("python3")
        .arg(format!("{root}/tests/bag/read_bag.py"))
        .args(args)
        .env(
            "PYTHONPATH",
            format!("{root}/.deps/bagreaders/wheel:{root}/.deps/numpy/wheel"),
        )
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// `configs/g1_daji.toml` as graph `name`, its bag in `bag` (the copy lives beside the original
/// so its relative paths hold).
pub fn main_graph_copy(name: &str, bag: &std::path::Path) -> std::path::PathBuf {
    let original = repo().join("configs/g1_daji.toml");
    let mut doc: toml::Table =
        toml::from_str(&std::fs::read_to_string(&original).unwrap()).unwrap();
    doc["graph"]["name"] = name.into();
    for n in doc["node"].as_array_mut().unwrap() {
        if n["kind"].as_str() == Some("recorder") {
            n["params"]["out"] = bag.display().to_string().into();
        }
    }
    let file = repo().join(format!("configs/.{name}.toml"));
    std::fs::write(&file, toml::to_string(&doc).unwrap()).unwrap();
    file
}

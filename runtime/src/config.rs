//! Graph files: which nodes run, what they depend on, how they are supervised.
//!
//! ```toml
//! [graph]
//! name = "demo"                 # iceoryx2 prefix daji_demo_; [A-Za-z0-9_-], ≤ 32
//!
//! [supervisor]                  # optional; ROS 2 launch's escalation timeouts
//! sigint_timeout_s = 5.0
//! sigterm_timeout_s = 5.0
//!
//! [[node]]
//! name = "talker"
//! kind = "demo-talker"
//! depends_on = []               # started (and ready) before this node
//! required = true               # the graph fails when it cannot run
//! respawn = "on-failure"        # never | on-failure | always
//! respawn_delay_s = 0.2         # first delay, doubled per consecutive restart up to respawn_delay_max_s
//! respawn_max_retries = 5
//! startup_timeout_s = 30.0
//! rt = { fifo_priority = 80, lock_memory = true, cpus = [1], spin_max_us = 1000 }
//! # or, for a best-effort node: rt = { policy = "idle", nice = 10 }
//! params = { rate_hz = 50.0 }   # checked against the node kind's own parameters
//! ```
//!
//! Every error names the file, the key and what was expected, in one line.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphFile {
    pub graph: GraphSection,
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    #[serde(rename = "node", default)]
    pub nodes: Vec<NodeConfig>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSection {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Topics written outside this graph (a driver or test rig of your own, another graph):
    /// inputs on them need no producer among the graph's nodes.
    #[serde(default)]
    pub external: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// After SIGINT, how long a node has to exit before SIGTERM.
    pub sigint_timeout_s: f64,
    /// After SIGTERM, how long before SIGKILL.
    pub sigterm_timeout_s: f64,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            sigint_timeout_s: 5.0,
            sigterm_timeout_s: 5.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RespawnPolicy {
    /// Never restart.
    Never,
    /// Restart when the node exits with an error or is killed by a signal.
    #[default]
    OnFailure,
    /// Restart whenever it exits (unless the graph is shutting down).
    Always,
}

/// Optional real-time settings of a node's process; each falls back with a warning when the
/// system does not permit it.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RtConfig {
    /// SCHED_FIFO priority 1..=99.
    pub fifo_priority: Option<u32>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub lock_memory: bool,
    /// CPUs the process may run on.
    pub cpus: Option<Vec<usize>>,
    /// Longest spin before a periodic release, µs (see the executor); 0 = sleep only.
    pub spin_max_us: u32,
    /// A node woken by its input topics polls for at most this long, µs, around each message
    /// that is due on a steady beat (see `arrival`); 0 = sleep only. For the control path of
    /// a lockstep graph, where every tick waits for an answer.
    pub arrival_spin_us: u32,
    /// A best-effort node's scheduling class, so that it yields the CPU to the control path
    /// at once (neither needs a privilege): `idle` (SCHED_IDLE: runs only when nothing else
    /// wants the CPU) or `batch` (SCHED_BATCH: never preempts on wake-up).
    pub policy: Option<BestEffortPolicy>,
    /// Nice value −20..=19 (raising it needs no privilege; lowering it does).
    pub nice: Option<i32>,
}

/// See [`RtConfig::policy`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BestEffortPolicy {
    Idle,
    Batch,
}

impl Default for RtConfig {
    fn default() -> Self {
        Self {
            fifo_priority: None,
            lock_memory: false,
            cpus: None,
            spin_max_us: 1000,
            arrival_spin_us: 0,
            policy: None,
            nice: None,
        }
    }
}

fn default_true() -> bool {
    true
}
fn default_respawn_delay() -> f64 {
    0.2
}
fn default_respawn_delay_max() -> f64 {
    5.0
}
fn default_max_retries() -> u32 {
    5
}
fn default_startup_timeout() -> f64 {
    30.0
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeConfig {
    pub name: String,
    pub kind: String,
    #[serde(default)]
    pub depends_on: Vec<String>,
    #[serde(default = "default_true")]
    pub required: bool,
    #[serde(default)]
    pub respawn: RespawnPolicy,
    #[serde(default = "default_respawn_delay")]
    pub respawn_delay_s: f64,
    #[serde(default = "default_respawn_delay_max")]
    pub respawn_delay_max_s: f64,
    #[serde(default = "default_max_retries")]
    pub respawn_max_retries: u32,
    #[serde(default = "default_startup_timeout")]
    pub startup_timeout_s: f64,
    #[serde(default)]
    pub rt: RtConfig,
    #[serde(default)]
    pub params: toml::Table,
    /// Input ports read from another topic than their default (port → topic).
    #[serde(default)]
    pub inputs: BTreeMap<String, String>,
    /// Output ports written to another topic than their default (port → topic).
    #[serde(default)]
    pub outputs: BTreeMap<String, String>,
    /// Extra environment variables for the node's process.
    #[serde(default)]
    pub env: BTreeMap<String, String>,
}

/// A configuration error: file, key, what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    pub file: PathBuf,
    /// Dotted key path (`node[1].respawn`), empty for the whole file.
    pub key: String,
    /// 1-based line and column, when known.
    pub position: Option<(usize, usize)>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((l, c)) = self.position {
            write!(f, ":{l}:{c}")?;
        }
        if !self.key.is_empty() {
            write!(f, ": key `{}`", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for ConfigError {}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// Deserializes `text` into `T`, turning errors into a one-line [`ConfigError`] that carries
/// the key path (`prefix` + serde path) and, when toml knows it, the line.
pub fn parse_toml<T: DeserializeOwned>(
    file: &Path,
    text: &str,
    prefix: &str,
) -> Result<T, ConfigError> {
    let de = toml::Deserializer::new(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        let key = match (prefix, path.as_str()) {
            (p, ".") | (p, "") => p.trim_end_matches('.').to_string(),
            ("", s) => s.to_string(),
            (p, s) => format!("{p}{s}"),
        };
        ConfigError {
            file: file.to_path_buf(),
            key,
            position: inner.span().map(|s| line_col(text, s.start)),
            message: inner.message().replace('\n', " ").trim().to_string(),
        }
    })
}

/// Deserializes a node's `params` table into the node kind's parameter struct.
pub fn parse_params<T: DeserializeOwned>(
    file: &Path,
    index: usize,
    params: &toml::Table,
) -> Result<T, ConfigError> {
    let text = toml::to_string(params).map_err(|e| ConfigError {
        file: file.to_path_buf(),
        key: format!("node[{index}].params"),
        position: None,
        message: e.to_string(),
    })?;
    let mut e = match parse_toml::<T>(file, &text, &format!("node[{index}].params.")) {
        Ok(v) => return Ok(v),
        Err(e) => e,
    };
    // Positions refer to the re-serialized table, not the file: drop them.
    e.position = None;
    if e.key.is_empty() {
        e.key = format!("node[{index}].params");
    }
    Err(e)
}

/// A loaded and checked graph.
#[derive(Debug, Clone)]
pub struct Graph {
    pub file: PathBuf,
    pub config: GraphFile,
    /// Node indices in start order (dependencies first).
    pub start_order: Vec<usize>,
}

impl Graph {
    /// Reads, parses and checks a graph file. `check_node` validates a node's kind and params
    /// (the node registry), returning a [`ConfigError`] for the first problem.
    pub fn load(
        file: &Path,
        check_node: &dyn Fn(&Path, usize, &NodeConfig) -> Result<(), ConfigError>,
    ) -> Result<Self, ConfigError> {
        let err = |key: String, message: String| ConfigError {
            file: file.to_path_buf(),
            key,
            position: None,
            message,
        };
        let text = std::fs::read_to_string(file)
            .map_err(|e| err(String::new(), format!("cannot read the graph file: {e}")))?;
        let config: GraphFile = parse_toml(file, &text, "")?;
        if crate::transport::graph_config(&config.graph.name).is_err() {
            return Err(err(
                "graph.name".into(),
                format!(
                    "expected 1-32 characters of A-Z, a-z, 0-9, '_' or '-', found {:?}",
                    config.graph.name
                ),
            ));
        }
        for (k, v) in [
            (
                "supervisor.sigint_timeout_s",
                config.supervisor.sigint_timeout_s,
            ),
            (
                "supervisor.sigterm_timeout_s",
                config.supervisor.sigterm_timeout_s,
            ),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(err(
                    k.into(),
                    format!("expected a non-negative number of seconds, found {v}"),
                ));
            }
        }
        if config.nodes.is_empty() {
            return Err(err(
                "node".into(),
                "expected at least one [[node]] table".into(),
            ));
        }
        let mut index: HashMap<&str, usize> = HashMap::new();
        for (i, n) in config.nodes.iter().enumerate() {
            let key = |k: &str| format!("node[{i}].{k}");
            let ok_name = !n.name.is_empty()
                && n.name.len() <= 48
                && n.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
            if !ok_name {
                return Err(err(
                    key("name"),
                    format!(
                        "expected 1-48 characters of A-Z, a-z, 0-9, '_', '-' or '.', found {:?}",
                        n.name
                    ),
                ));
            }
            if let Some(j) = index.insert(&n.name, i) {
                return Err(err(
                    key("name"),
                    format!("node name {:?} is already used by node[{j}]", n.name),
                ));
            }
            for (k, v, min) in [
                ("respawn_delay_s", n.respawn_delay_s, 0.0),
                ("respawn_delay_max_s", n.respawn_delay_max_s, 0.0),
                ("startup_timeout_s", n.startup_timeout_s, 0.001),
            ] {
                if !(v.is_finite() && v >= min) {
                    return Err(err(
                        key(k),
                        format!("expected a number of seconds ≥ {min}, found {v}"),
                    ));
                }
            }
            if let Some(p) = n.rt.fifo_priority {
                if !(1..=99).contains(&p) {
                    return Err(err(
                        key("rt.fifo_priority"),
                        format!("expected 1..=99, found {p}"),
                    ));
                }
            }
            if n.rt.fifo_priority.is_some() && n.rt.policy.is_some() {
                return Err(err(
                    key("rt.policy"),
                    "a node is either real-time (fifo_priority) or best-effort (policy), not both"
                        .into(),
                ));
            }
            if let Some(v) = n.rt.nice {
                if !(-20..=19).contains(&v) {
                    return Err(err(key("rt.nice"), format!("expected -20..=19, found {v}")));
                }
            }
            if n.rt.spin_max_us > 100_000 {
                return Err(err(
                    key("rt.spin_max_us"),
                    format!("expected at most 100000 µs, found {}", n.rt.spin_max_us),
                ));
            }
            if n.rt.arrival_spin_us > 1000 {
                return Err(err(
                    key("rt.arrival_spin_us"),
                    format!("expected at most 1000 µs, found {}", n.rt.arrival_spin_us),
                ));
            }
            if let Some(cpus) = &n.rt.cpus {
                if cpus.is_empty() || cpus.iter().any(|&c| c >= 1024) {
                    return Err(err(
                        key("rt.cpus"),
                        format!("expected a non-empty list of CPU indices < 1024, found {cpus:?}"),
                    ));
                }
            }
            check_node(file, i, n)?;
        }
        for (i, n) in config.nodes.iter().enumerate() {
            for (d, dep) in n.depends_on.iter().enumerate() {
                if !index.contains_key(dep.as_str()) {
                    return Err(err(
                        format!("node[{i}].depends_on[{d}]"),
                        format!(
                            "node {:?} depends on {dep:?}, which is not a node of this graph",
                            n.name
                        ),
                    ));
                }
                if dep == &n.name {
                    return Err(err(
                        format!("node[{i}].depends_on[{d}]"),
                        format!("node {:?} depends on itself", n.name),
                    ));
                }
            }
        }
        let start_order = topo_order(&config.nodes, &index).map_err(|cycle| {
            let first = index[cycle[0].as_str()];
            err(
                format!("node[{first}].depends_on"),
                format!("dependency cycle: {}", cycle.join(" → ")),
            )
        })?;
        Ok(Graph {
            file: file.to_path_buf(),
            config,
            start_order,
        })
    }

    pub fn name(&self) -> &str {
        &self.config.graph.name
    }

    pub fn node(&self, name: &str) -> Option<(usize, &NodeConfig)> {
        self.config
            .nodes
            .iter()
            .enumerate()
            .find(|(_, n)| n.name == name)
    }
}

/// Kahn's algorithm, stable in declaration order; on a cycle returns its node names (closed).
fn topo_order(
    nodes: &[NodeConfig],
    index: &HashMap<&str, usize>,
) -> Result<Vec<usize>, Vec<String>> {
    let n = nodes.len();
    let mut indegree: Vec<usize> = nodes.iter().map(|x| x.depends_on.len()).collect();
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    while order.len() < n {
        let Some(next) = (0..n).find(|&i| !done[i] && indegree[i] == 0) else {
            // Follow unfinished dependencies until a node repeats: that loop is the cycle.
            let mut path = vec![(0..n).find(|&i| !done[i]).unwrap()];
            loop {
                let cur = *path.last().unwrap();
                let dep = nodes[cur]
                    .depends_on
                    .iter()
                    .map(|d| index[d.as_str()])
                    .find(|&j| !done[j])
                    .unwrap();
                if let Some(pos) = path.iter().position(|&p| p == dep) {
                    let mut cycle: Vec<String> =
                        path[pos..].iter().map(|&i| nodes[i].name.clone()).collect();
                    cycle.push(nodes[dep].name.clone());
                    return Err(cycle);
                }
                path.push(dep);
            }
        };
        done[next] = true;
        order.push(next);
        for (i, x) in nodes.iter().enumerate() {
            if !done[i] {
                indegree[i] -= x
                    .depends_on
                    .iter()
                    .filter(|d| index[d.as_str()] == next)
                    .count();
            }
        }
    }
    Ok(order)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<Graph, ConfigError> {
        let dir = std::env::temp_dir().join(format!("daji-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A file per call: tests run in parallel and some texts have the same length.
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        let file = dir.join(format!("g{n}.toml"));
        std::fs::write(&file, text).unwrap();
        Graph::load(&file, &|_, _, _| Ok(()))
    }

    const OK: &str = r#"
[graph]
name = "t"
[[node]]
name = "b"
kind = "k"
depends_on = ["a"]
[[node]]
name = "a"
kind = "k"
"#;

    #[test]
    fn start_order_puts_dependencies_first() {
        let g = load(OK).unwrap();
        assert_eq!(g.start_order, vec![1, 0]);
        assert_eq!(g.config.nodes[0].respawn, RespawnPolicy::OnFailure);
        assert!(g.config.nodes[0].required);
    }

    #[test]
    fn best_effort_settings_are_checked_by_key() {
        let with =
            |rt: &str| load(&OK.replace("name = \"a\"", &format!("name = \"a\"\nrt = {rt}")));
        let g = with(r#"{ policy = "idle", nice = 10 }"#).unwrap();
        assert_eq!(g.config.nodes[1].rt.policy, Some(BestEffortPolicy::Idle));
        let e = with(r#"{ policy = "idle", fifo_priority = 80 }"#)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("node[1].rt.policy") && e.contains("not both"),
            "{e}"
        );
        let e = with("{ nice = 40 }").unwrap_err().to_string();
        assert!(e.contains("rt.nice") && e.contains("-20..=19"), "{e}");
        let e = with(r#"{ policy = "lazy" }"#).unwrap_err().to_string();
        assert!(e.contains("lazy") && e.contains("idle"), "{e}");
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let e = load(&OK.replace(
            "kind = \"k\"\ndepends_on",
            "kind = \"k\"\nrespwn = \"always\"\ndepends_on",
        ))
        .unwrap_err();
        let s = e.to_string();
        assert!(s.contains("unknown field `respwn`"), "{s}");
        assert!(s.contains("node[0]"), "{s}");
        assert_eq!(e.position.map(|p| p.0), Some(7), "{s}");
    }

    #[test]
    fn wrong_type_and_bad_enum_are_named() {
        let e = load(&OK.replace("name = \"a\"", "name = \"a\"\nstartup_timeout_s = \"long\""))
            .unwrap_err();
        assert_eq!(e.key, "node[1].startup_timeout_s");
        assert!(e.message.contains("expected"), "{e}");
        let e =
            load(&OK.replace("name = \"a\"", "name = \"a\"\nrespawn = \"sometimes\"")).unwrap_err();
        assert_eq!(e.key, "node[1].respawn");
        assert!(e.message.contains("never"), "{e}");
    }

    #[test]
    fn cycles_and_missing_dependencies_are_refused() {
        let e = load(&OK.replace(
            "name = \"a\"\nkind = \"k\"",
            "name = \"a\"\nkind = \"k\"\ndepends_on = [\"b\"]",
        ))
        .unwrap_err();
        assert!(e.message.contains("dependency cycle: b → a → b"), "{e}");
        let e = load(&OK.replace("[\"a\"]", "[\"zz\"]")).unwrap_err();
        assert_eq!(e.key, "node[0].depends_on[0]");
        let e = load(&OK.replace("name = \"a\"", "name = \"b\"")).unwrap_err();
        assert!(e.message.contains("already used"), "{e}");
    }

    #[test]
    fn missing_file_is_one_clear_error() {
        let e = Graph::load(Path::new("/nonexistent/graph.toml"), &|_, _, _| Ok(())).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("/nonexistent/graph.toml: cannot read the graph file"),
            "{e}"
        );
    }

    #[test]
    fn params_errors_carry_the_params_path() {
        #[derive(Deserialize, Debug)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct P {
            rate_hz: f64,
        }
        let mut t = toml::Table::new();
        t.insert("rate_hz".into(), toml::Value::String("fast".into()));
        let e = parse_params::<P>(Path::new("g.toml"), 2, &t).unwrap_err();
        assert_eq!(e.key, "node[2].params.rate_hz");
        let mut t = toml::Table::new();
        t.insert("rate".into(), toml::Value::Float(1.0));
        let e = parse_params::<P>(Path::new("g.toml"), 2, &t).unwrap_err();
        assert!(e.key.starts_with("node[2].params"), "{e}");
        assert!(e.message.contains("unknown field `rate`"), "{e}");
    }
}

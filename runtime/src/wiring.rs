//! How a graph's nodes connect: each node kind declares its ports (name, direction, message
//! type, default topic); a graph file may rename a port's topic (`inputs = { port = "topic" }`,
//! `outputs = { … }`); [`wire`] resolves every port and checks the graph: an input nobody
//! writes, or one topic written by two nodes, is refused before anything starts.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use daji_msgs::Message;

use crate::config::{ConfigError, NodeConfig};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    In,
    Out,
}

/// One port of a node: what it reads or writes, and on which topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Port {
    pub name: &'static str,
    pub direction: Direction,
    /// The message's iceoryx2 type name (`daji/RobotState/v1`).
    pub message: &'static str,
    pub topic: String,
    /// An input that may come from outside the graph (`daji send`, `daji say`, the ROS 2
    /// bridge of another host): no producer in the graph is not an error.
    pub external: bool,
    /// An output another node of the graph writes too, on purpose (the hot-standby Act pair).
    pub shared: bool,
}

impl Port {
    pub fn input<M: Message>(name: &'static str, topic: &str) -> Self {
        Self::new::<M>(name, Direction::In, topic)
    }

    pub fn output<M: Message>(name: &'static str, topic: &str) -> Self {
        Self::new::<M>(name, Direction::Out, topic)
    }

    fn new<M: Message>(name: &'static str, direction: Direction, topic: &str) -> Self {
        Self {
            name,
            direction,
            message: M::TYPE_NAME,
            topic: topic.to_string(),
            external: false,
            shared: false,
        }
    }

    /// May be fed from outside the graph.
    pub fn external(mut self) -> Self {
        self.external = true;
        self
    }

    /// Written by several nodes of the graph on purpose.
    pub fn shared(mut self) -> Self {
        self.shared = true;
        self
    }
}

/// A resolved connection: `from` node's output port → `to` node's input port, on `topic`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Edge {
    pub topic: String,
    pub from: (String, &'static str),
    pub to: (String, &'static str),
}

impl fmt::Display for Edge {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}.{} → {}.{} ({})",
            self.from.0, self.from.1, self.to.0, self.to.1, self.topic
        )
    }
}

/// A node's declared ports with the graph file's renames applied (`node[index]`).
pub fn resolve(
    file: &Path,
    index: usize,
    node: &NodeConfig,
    mut ports: Vec<Port>,
) -> Result<Vec<Port>, ConfigError> {
    for (table, direction, renames) in [
        ("inputs", Direction::In, &node.inputs),
        ("outputs", Direction::Out, &node.outputs),
    ] {
        for (name, topic) in renames {
            let Some(p) = ports
                .iter_mut()
                .find(|p| p.direction == direction && p.name == name)
            else {
                let known: Vec<&str> = ports
                    .iter()
                    .filter(|p| p.direction == direction)
                    .map(|p| p.name)
                    .collect();
                return Err(ConfigError {
                    file: file.to_path_buf(),
                    key: format!("node[{index}].{table}.{name}"),
                    position: None,
                    message: format!(
                        "kind {:?} has no {} port {name:?}; its {table}: {}",
                        node.kind,
                        if direction == Direction::In {
                            "input"
                        } else {
                            "output"
                        },
                        if known.is_empty() {
                            "none".to_string()
                        } else {
                            known.join(", ")
                        }
                    ),
                });
            };
            p.topic = topic.clone();
        }
    }
    Ok(ports)
}

/// Connects the resolved ports of every node (`(index, config, ports)`): each input to the
/// outputs on its topic. Refused: an input that no node writes (unless the port or the graph,
/// `[graph] external = [topics]`, says it comes from outside); a topic that
/// two nodes write (unless both ports are `shared`); ports on one topic with different message
/// types.
pub fn wire(
    file: &Path,
    nodes: &[(usize, &NodeConfig, Vec<Port>)],
    external: &[String],
) -> Result<Vec<Edge>, ConfigError> {
    let err = |index: usize, key: String, message: String| ConfigError {
        file: file.to_path_buf(),
        key: format!("node[{index}].{key}"),
        position: None,
        message,
    };
    let mut writers: BTreeMap<&str, Vec<(usize, &NodeConfig, &Port)>> = BTreeMap::new();
    for (i, n, ports) in nodes {
        for p in ports.iter().filter(|p| p.direction == Direction::Out) {
            let w = writers.entry(p.topic.as_str()).or_default();
            if let Some((j, other, q)) = w.first() {
                if q.message != p.message {
                    return Err(err(
                        *i,
                        format!("outputs.{}", p.name),
                        format!(
                            "topic {:?} carries {} from node {:?} ({}) but {} here",
                            p.topic, q.message, other.name, j, p.message
                        ),
                    ));
                }
                if !(p.shared && q.shared) {
                    return Err(err(
                        *i,
                        format!("outputs.{}", p.name),
                        format!(
                            "node {:?} also writes topic {:?} (its port {:?}): one topic, one \
                             writer (rename one with `outputs = {{ {} = \"…\" }}`)",
                            other.name, p.topic, q.name, p.name
                        ),
                    ));
                }
            }
            w.push((*i, n, p));
        }
    }
    let mut edges = Vec::new();
    for (i, n, ports) in nodes {
        for p in ports.iter().filter(|p| p.direction == Direction::In) {
            match writers.get(p.topic.as_str()) {
                Some(w) => {
                    for (_, from, q) in w {
                        if q.message != p.message {
                            return Err(err(
                                *i,
                                format!("inputs.{}", p.name),
                                format!(
                                    "reads {} from topic {:?}, where node {:?} writes {}",
                                    p.message, p.topic, from.name, q.message
                                ),
                            ));
                        }
                        edges.push(Edge {
                            topic: p.topic.clone(),
                            from: (from.name.clone(), q.name),
                            to: (n.name.clone(), p.name),
                        });
                    }
                }
                None if p.external || external.contains(&p.topic) => {}
                None => {
                    return Err(err(
                        *i,
                        format!("inputs.{}", p.name),
                        format!(
                            "no node of the graph writes topic {:?} ({}) that node {:?} reads \
                             (one written outside the graph goes in `[graph] external`)",
                            p.topic, p.message, n.name
                        ),
                    ))
                }
            }
        }
    }
    Ok(edges)
}

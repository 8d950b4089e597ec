//! What a node process gets from the runtime: its config, its transport, its telemetry, and
//! the readiness report to the supervisor.
//!
//! Readiness protocol: the supervisor passes a pipe's write end as file descriptor
//! `$DAJI_READY_FD`; the node writes `ready\n` once it has loaded everything and opened its
//! topics, then closes it. A node started by hand (no variable) simply skips this.

use std::io::Write;
use std::os::fd::FromRawFd;
use std::path::Path;

use daji_msgs::{Message, NodeHealth};
use serde::de::DeserializeOwned;

use crate::config::{parse_params, ConfigError, Graph, NodeConfig};

use crate::executor::{apply_rt, RtApplied};
use crate::telemetry::Telemetry;
use crate::transport::{Publisher, Subscriber, Transport, TransportError};
use crate::wiring::{Direction, Port};

/// Environment variable holding the readiness pipe's file descriptor.
pub const READY_FD_ENV: &str = "DAJI_READY_FD";
/// When the supervisor started the graph (Unix seconds), the same for every start of a node.
pub const GRAPH_STARTED_ENV: &str = "DAJI_GRAPH_STARTED";
/// How many times the supervisor started this node before (0: the graph's first start), so a
/// respawned node can resume what its predecessor was doing.
pub const RESTARTS_ENV: &str = "DAJI_RESTARTS";

#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    #[error("{0}")]
    Transport(#[from] TransportError),
    #[error("graph {file}: has no node named {name:?}")]
    NoSuchNode { file: String, name: String },
}

pub struct NodeContext {
    pub graph: Graph,
    /// Index of this node in the graph file.
    pub index: usize,
    pub config: NodeConfig,
    pub transport: Transport,
    pub telemetry: Telemetry,
    pub rt: RtApplied,
    /// Starts of this node before this one ([`RESTARTS_ENV`]; 0 when started by hand).
    pub restarts: u32,
    /// When the graph was launched ([`GRAPH_STARTED_ENV`]; `None` when started by hand).
    pub graph_started_s: Option<u64>,
    /// The node's ports with the graph file's renames (set by the runner before `setup`).
    pub ports: Vec<Port>,
}

impl NodeContext {
    /// Loads the graph, finds node `name`, applies its real-time settings and joins the graph.
    /// Node kinds' parameter checks are not re-run here (the supervisor ran them before
    /// starting anything; a node parses its own params with [`Self::params`]).
    pub fn start(graph_file: &Path, name: &str) -> Result<Self, NodeError> {
        crate::signal::install();
        let graph = Graph::load(graph_file, &|_, _, _| Ok(()))?;
        let (index, config) = graph
            .node(name)
            .map(|(i, c)| (i, c.clone()))
            .ok_or_else(|| NodeError::NoSuchNode {
                file: graph_file.display().to_string(),
                name: name.to_string(),
            })?;
        let rt = apply_rt(&config.rt);
        let transport = Transport::new(graph.name(), name)?;
        let mut telemetry = Telemetry::new(&transport, name, &config.kind)?;
        telemetry.status.rt_flags = rt.flags();
        telemetry.status.sched_priority = rt.fifo_priority.unwrap_or(0);
        if let Some(w) = rt.warnings.first() {
            telemetry.status.set_message(w);
        }
        Ok(Self {
            graph,
            index,
            config,
            transport,
            telemetry,
            rt,
            restarts: std::env::var(RESTARTS_ENV)
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0),
            graph_started_s: std::env::var(GRAPH_STARTED_ENV)
                .ok()
                .and_then(|v| v.parse().ok()),
            ports: Vec::new(),
        })
    }

    /// The topic of this node's port `name` (its declared direction and message type).
    fn port_topic<M: Message>(&self, name: &str, direction: Direction) -> anyhow::Result<String> {
        let p = self
            .ports
            .iter()
            .find(|p| p.name == name && p.direction == direction)
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "node {}: kind {:?} declares no {direction:?} port {name:?}",
                    self.config.name,
                    self.config.kind
                )
            })?;
        anyhow::ensure!(
            p.message == M::TYPE_NAME,
            "node {}: port {name:?} carries {}, not {}",
            self.config.name,
            p.message,
            M::TYPE_NAME
        );
        Ok(p.topic.clone())
    }

    /// This node's port `name` in `direction`, as resolved for the graph.
    pub fn port(&self, name: &str, direction: Direction) -> Option<&Port> {
        self.ports
            .iter()
            .find(|p| p.name == name && p.direction == direction)
    }

    /// Subscribes to the topic of input port `name`.
    pub fn input<M: Message>(&self, name: &str) -> anyhow::Result<Subscriber<M>> {
        let topic = self.port_topic::<M>(name, Direction::In)?;
        Ok(self.transport.subscriber::<M>(&topic)?)
    }

    /// Publishes on the topic of output port `name`.
    pub fn output<M: Message>(&self, name: &str) -> anyhow::Result<Publisher<M>> {
        let topic = self.port_topic::<M>(name, Direction::Out)?;
        Ok(self.transport.publisher::<M>(&topic)?)
    }

    /// This node's `params`, as the node kind's parameter struct.
    pub fn params<T: DeserializeOwned>(&self) -> Result<T, ConfigError> {
        parse_params(&self.graph.file, self.index, &self.config.params)
    }

    pub fn name(&self) -> &str {
        &self.config.name
    }

    /// The end of every event-loop wake-up: publish telemetry when due, and stop on a
    /// shutdown request.
    pub fn keep_running(&mut self) -> std::ops::ControlFlow<()> {
        self.telemetry.maybe_publish(false);
        if crate::signal::requested().is_some() {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    }

    /// Tells the supervisor this node is up, and publishes a first status.
    pub fn ready(&mut self) {
        let health = if self.rt.warnings.is_empty() {
            NodeHealth::Ok
        } else {
            NodeHealth::Warn
        };
        self.telemetry.status.health = health as u32;
        self.telemetry.maybe_publish(true);
        notify_ready();
        log::info!("ready");
    }
}

/// Writes the readiness line to `$DAJI_READY_FD`, once.
pub fn notify_ready() {
    let Some(fd) = std::env::var(READY_FD_ENV)
        .ok()
        .and_then(|v| v.parse::<i32>().ok())
    else {
        return;
    };
    std::env::remove_var(READY_FD_ENV);
    // SAFETY: the supervisor opened this descriptor for us and nothing else in the process uses it.
    let mut f = unsafe { std::fs::File::from_raw_fd(fd) };
    let _ = f.write_all(b"ready\n");
}

//! What a node kind is to the supervisor and the CLI: a name, a parameter check that runs
//! before anything starts (a bad `params` table never half-starts a graph) and the function
//! that runs the node until shutdown. Each node crate exports its kinds as `NodeKind` constants;
//! `daji-nodes` lists them all.

use std::path::Path;

use crate::config::ConfigError;
use crate::node::NodeContext;
use crate::wiring::Port;

/// One kind of node.
pub struct NodeKind {
    pub name: &'static str,
    pub about: &'static str,
    /// Validates the node's `params` (key paths `node[i].params.…`).
    pub check: fn(&Path, usize, &toml::Table) -> Result<(), ConfigError>,
    /// The node's ports for these `params`, with their default topics.
    pub ports: fn(&Path, usize, &toml::Table) -> Result<Vec<Port>, ConfigError>,
    /// Runs the node until shutdown is requested.
    pub run: fn(NodeContext) -> anyhow::Result<()>,
}

/// The folder a graph file's relative paths (`params.model`, `params.urdf`, …) start from.
pub fn graph_dir(graph_file: &Path) -> &Path {
    graph_file.parent().unwrap_or(Path::new("."))
}

/// A parameter value its type cannot rule out: the key within `params` and what was expected
/// and found. [`ParamError::in_node`] places it in a graph file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("params.{key}: {reason}")]
pub struct ParamError {
    pub key: String,
    pub reason: String,
}

impl ParamError {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }

    /// The error as the graph loader reports it: file, `node[i].params.KEY`, reason.
    pub fn in_node(self, file: &Path, index: usize) -> ConfigError {
        ConfigError {
            file: file.to_path_buf(),
            key: format!("node[{index}].params.{}", self.key),
            position: None,
            message: self.reason,
        }
    }
}

impl From<(String, String)> for ParamError {
    fn from((key, reason): (String, String)) -> Self {
        Self { key, reason }
    }
}

//! What a node kind is to the supervisor and the CLI: a name, a parameter check that runs
//! before anything starts (a bad `params` table never half-starts a graph) and the function
//! that runs the node until shutdown. Each node crate exports its kinds as `NodeKind` constants;
//! `daji-nodes` lists them all.

use std::path::Path;

use crate::config::{parse_params, ConfigError};
use crate::node::NodeContext;

/// One kind of node.
pub struct NodeKind {
    pub name: &'static str,
    pub about: &'static str,
    /// Validates the node's `params` (key paths `node[i].params.…`).
    pub check: fn(&Path, usize, &toml::Table) -> Result<(), ConfigError>,
    /// Runs the node until shutdown is requested.
    pub run: fn(NodeContext) -> anyhow::Result<()>,
}

/// The folder a graph file's relative paths (`params.model`, `params.urdf`, …) start from.
pub fn graph_dir(graph_file: &Path) -> &Path {
    graph_file.parent().unwrap_or(Path::new("."))
}

/// Checks `params` against a parameter struct.
pub fn check_params<T: serde::de::DeserializeOwned>(
    file: &Path,
    index: usize,
    params: &toml::Table,
) -> Result<(), ConfigError> {
    parse_params::<T>(file, index, params).map(|_| ())
}

//! # daji-nodes: every node kind, one module each
//!
//! A node kind is a name, a parameter check (run by `daji launch` before anything starts, so a
//! bad `params` table never half-starts a graph) and a `run` function that gets a
//! [`NodeContext`] and loops until shutdown. `daji node KIND --graph FILE --name NAME` runs one.
//!
//! What each kind reads, writes and takes as parameters: `docs/nodes.md` (its node table is
//! checked against [`KINDS`] by a test).

use std::path::Path;

use daji_runtime::config::{ConfigError, NodeConfig};
use daji_runtime::node::NodeContext;

pub mod act;
pub mod bag;
pub mod controller;
pub mod ddim;
pub mod demo;
pub mod eval;
pub mod flow;
pub mod intent;
pub mod intent_script;
pub mod kinematics;
pub mod model_file;
pub mod nn;
pub mod obs;
pub mod phrases;
pub mod policy;
pub mod posture;
pub mod recorder;
pub mod renderer;
pub mod ros2;
pub mod sim;
pub mod teacher;
pub mod train;

/// One kind of node.
pub struct NodeKind {
    pub name: &'static str,
    pub about: &'static str,
    /// Validates the node's `params` (key paths `node[i].params.…`).
    pub check: fn(&Path, usize, &toml::Table) -> Result<(), ConfigError>,
    /// Runs the node until shutdown is requested.
    pub run: fn(NodeContext) -> anyhow::Result<()>,
}

/// Every node kind this build knows.
pub const KINDS: &[NodeKind] = &[
    demo::TALKER,
    demo::LISTENER,
    sim::SIM,
    posture::POSTURE,
    renderer::RENDERER,
    policy::POLICY,
    act::ACT,
    intent_script::INTENT_SCRIPT,
    flow::FLOW,
    ros2::ROS2,
    recorder::RECORDER,
];

/// The folder a graph file's relative paths (`params.model`, `params.urdf`, …) start from.
pub fn graph_dir(graph_file: &Path) -> &Path {
    graph_file.parent().unwrap_or(Path::new("."))
}

pub fn find(kind: &str) -> Option<&'static NodeKind> {
    KINDS.iter().find(|k| k.name == kind)
}

/// The graph loader's node check: the kind exists and its params parse.
pub fn check_node(file: &Path, index: usize, node: &NodeConfig) -> Result<(), ConfigError> {
    match find(&node.kind) {
        Some(k) => (k.check)(file, index, &node.params),
        None => Err(ConfigError {
            file: file.to_path_buf(),
            key: format!("node[{index}].kind"),
            position: None,
            message: format!(
                "unknown node kind {:?}; expected one of: {}",
                node.kind,
                KINDS.iter().map(|k| k.name).collect::<Vec<_>>().join(", ")
            ),
        }),
    }
}

/// Checks `params` against a parameter struct.
pub fn check_params<T: serde::de::DeserializeOwned>(
    file: &Path,
    index: usize,
    params: &toml::Table,
) -> Result<(), ConfigError> {
    daji_runtime::config::parse_params::<T>(file, index, params).map(|_| ())
}

#[cfg(test)]
mod node_table_tests {
    /// The node table of docs/nodes.md names exactly the kinds this build registers.
    #[test]
    fn the_docs_node_table_lists_every_kind() {
        let doc = include_str!("../../docs/nodes.md");
        let table = doc
            .split("\n## Nodes\n")
            .nth(1)
            .expect("docs/nodes.md has a `## Nodes` section");
        let mut documented: Vec<&str> = table
            .lines()
            .skip_while(|l| !l.starts_with("| kind |"))
            .skip(2)
            .take_while(|l| l.starts_with('|'))
            .flat_map(|l| l.split('|').nth(1).unwrap_or("").split('/'))
            .map(|k| k.trim().trim_matches('`'))
            .collect();
        let mut registered: Vec<&str> = super::KINDS.iter().map(|k| k.name).collect();
        documented.sort_unstable();
        registered.sort_unstable();
        assert_eq!(
            documented, registered,
            "docs/nodes.md's node table vs KINDS"
        );
    }
}

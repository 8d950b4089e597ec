//! # daji-nodes: every node kind, by name
//!
//! A node kind ([`NodeKind`]) is a name, a parameter check (run by `daji launch` before
//! anything starts, so a bad `params` table never half-starts a graph) and a `run` function
//! that loops until shutdown; each room's crate exports its kinds, this crate lists them for
//! the supervisor and the CLI. `daji node KIND --graph FILE --name NAME` runs one.
//!
//! What each kind reads, writes and takes as parameters: `docs/nodes.md` (its node table is
//! checked against [`KINDS`] by a test).

use std::path::Path;

use daji_runtime::config::{ConfigError, Graph, NodeConfig};
use daji_runtime::kind::NodeKind;
use daji_runtime::wiring::{self, Edge};

pub mod demo;

/// Every node kind this build knows.
pub const KINDS: &[NodeKind] = &[
    demo::TALKER,
    demo::LISTENER,
    daji_sim::node::SIM,
    daji_control::posture::POSTURE,
    daji_sim::render_node::RENDERER,
    daji_control::policy::POLICY,
    daji_control::act::ACT,
    daji_offline::intent_script::INTENT_SCRIPT,
    daji_flow::FLOW,
    daji_ros2::ROS2,
    daji_recorder::RECORDER,
    daji_liveview::LIVEVIEW,
];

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

/// The graph's connections: every node's ports (its kind's, for its params, with the graph
/// file's renames), each input joined to the outputs on its topic. Refuses an input no node
/// writes (unless it may come from outside the graph) and a topic two nodes write.
pub fn wire_graph(graph: &Graph) -> Result<Vec<Edge>, ConfigError> {
    let file = &graph.file;
    let mut nodes = Vec::new();
    for (i, n) in graph.config.nodes.iter().enumerate() {
        let kind = find(&n.kind).ok_or_else(|| ConfigError {
            file: file.clone(),
            key: format!("node[{i}].kind"),
            position: None,
            message: format!("unknown node kind {:?}", n.kind),
        })?;
        let ports = wiring::resolve(file, i, n, (kind.ports)(file, i, &n.params)?)?;
        nodes.push((i, n, ports));
    }
    wiring::wire(file, &nodes, &graph.config.graph.external)
}

#[cfg(test)]
mod node_table_tests {
    /// The node table of docs/nodes.md names exactly the kinds this build registers.
    #[test]
    fn the_docs_node_table_lists_every_kind() {
        let doc = include_str!("../../../docs/nodes.md");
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

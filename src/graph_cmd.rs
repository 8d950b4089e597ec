//! Graph commands: `daji launch`, `check`, `status`, `nodes` and `node` (what the supervisor
//! runs for each node of a graph).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use daji_runtime::config::{ConfigError, Graph};
use daji_runtime::node::NodeContext;
use daji_runtime::supervisor::{exit, LaunchOptions, Supervisor};
use daji_runtime::wiring::Edge;

#[derive(clap::Args)]
pub struct LaunchArgs {
    /// The graph file (configs/*.toml).
    pub graph: PathBuf,
    /// Stop the graph after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
}

#[derive(clap::Args)]
pub struct CheckArgs {
    pub graph: PathBuf,
}

#[derive(clap::Args)]
pub struct StatusArgs {
    /// Graph file or graph name.
    pub graph: String,
    /// Refresh every second until Ctrl-C.
    #[arg(long)]
    pub watch: bool,
}

#[derive(clap::Args)]
pub struct NodeArgs {
    pub kind: String,
    #[arg(long)]
    pub graph: PathBuf,
    #[arg(long)]
    pub name: String,
}

/// Loads and checks a graph file (its nodes' params and how they connect); a bad one is
/// reported and ends the command with the supervisor's configuration exit status.
pub fn load_graph(path: &Path) -> Result<(Graph, Vec<Edge>), ExitCode> {
    let refuse = |e: ConfigError| {
        eprintln!("daji: error: {e}");
        ExitCode::from(exit::CONFIG as u8)
    };
    let graph = Graph::load(path, &daji_nodes::check_node).map_err(refuse)?;
    let edges = daji_nodes::wire_graph(&graph).map_err(refuse)?;
    Ok((graph, edges))
}

pub fn launch(a: LaunchArgs) -> ExitCode {
    let duration = match a.duration {
        Some(d) if !(d.is_finite() && d > 0.0) => {
            eprintln!("daji: error: --duration: expected a positive number of seconds, found {d}");
            return ExitCode::from(exit::CONFIG as u8);
        }
        d => d.map(Duration::from_secs_f64),
    };
    let graph = match load_graph(&a.graph) {
        Ok((g, _)) => g,
        Err(c) => return c,
    };
    let exe = match std::env::current_exe() {
        Ok(e) => e,
        Err(e) => {
            eprintln!("daji: error: cannot find the daji executable: {e}");
            return ExitCode::from(exit::START_FAILED as u8);
        }
    };
    match Supervisor::new(graph, LaunchOptions { exe, duration }).run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("daji: error: {}", f.reason);
            ExitCode::from(f.code as u8)
        }
    }
}

pub fn check(a: CheckArgs) -> ExitCode {
    match load_graph(&a.graph) {
        Ok((g, edges)) => {
            let order: Vec<&str> = g
                .start_order
                .iter()
                .map(|&i| g.config.nodes[i].name.as_str())
                .collect();
            println!(
                "{}: graph '{}' is valid; start order: {}",
                a.graph.display(),
                g.name(),
                order.join(" → ")
            );
            for e in &edges {
                println!("  {e}");
            }
            ExitCode::SUCCESS
        }
        Err(c) => c,
    }
}

pub fn status(a: StatusArgs) -> ExitCode {
    let name = if a.graph.ends_with(".toml") || Path::new(&a.graph).exists() {
        match load_graph(Path::new(&a.graph)) {
            Ok((g, _)) => g.name().to_string(),
            Err(c) => return c,
        }
    } else {
        a.graph
    };
    crate::status::run(&name, a.watch)
}

pub fn nodes() -> ExitCode {
    for k in daji_nodes::KINDS {
        println!("{:<16} {}", k.name, k.about);
    }
    ExitCode::SUCCESS
}

pub fn node(a: NodeArgs) -> ExitCode {
    let Some(k) = daji_nodes::find(&a.kind) else {
        eprintln!(
            "daji: error: unknown node kind {:?} (see `daji nodes`)",
            a.kind
        );
        return ExitCode::from(exit::CONFIG as u8);
    };
    let ctx = match NodeContext::start(&a.graph, &a.name) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("daji: error: node {}: {e}", a.name);
            return ExitCode::from(exit::CONFIG as u8);
        }
    };
    match (k.run)(ctx) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji: error: node {}: {e:#}", a.name);
            ExitCode::FAILURE
        }
    }
}

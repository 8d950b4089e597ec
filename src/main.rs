//! `daji`: the supervisor and command-line tool of the daji runtime.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use daji_runtime::config::Graph;
use daji_runtime::node::NodeContext;
use daji_runtime::supervisor::{exit, LaunchOptions, Supervisor};

mod bench;
mod bench_sim;
mod echo;
mod render_cmd;
mod status;

#[derive(Parser)]
#[command(
    name = "daji",
    version,
    about = "Language-conditioned humanoid control runtime"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Launch a node graph and supervise it until Ctrl-C (or --duration).
    Launch {
        /// The graph file (configs/*.toml).
        graph: PathBuf,
        /// Stop the graph after this many seconds.
        #[arg(long)]
        duration: Option<f64>,
    },
    /// Check a graph file without starting anything.
    Check { graph: PathBuf },
    /// Show the live nodes of a running graph and their telemetry.
    Status {
        /// Graph file or graph name.
        graph: String,
        /// Refresh every second until Ctrl-C.
        #[arg(long)]
        watch: bool,
    },
    /// Print the messages of one of a running graph's topics (robot_state, joint_command,
    /// intent_chunk, executed_intent, instruction, diagnostics).
    Echo {
        topic: String,
        /// Graph name.
        #[arg(long, default_value = "demo")]
        graph: String,
        /// Stop after this many messages (exit 1 if fewer arrive before --timeout).
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        timeout: Option<f64>,
    },
    /// Render the graph's simulated G1 offscreen: `--out x.png` (initial pose) or `--out x.gif`
    /// (a deterministic in-process run under the posture controller).
    Render {
        /// Graph file with a `sim` node (its model and overrides are used).
        #[arg(default_value = "configs/g1_sim.toml")]
        graph: PathBuf,
        #[arg(long, default_value = "robot.png")]
        out: PathBuf,
        /// GIF: seconds of robot time.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// GIF: frames per second of robot time.
        #[arg(long, default_value_t = 10.0)]
        fps: f64,
        #[arg(long, default_value_t = 320)]
        width: usize,
        #[arg(long, default_value_t = 240)]
        height: usize,
    },
    /// List the node kinds this build knows.
    Nodes,
    /// Run one node (the supervisor does this for every node of a graph).
    Node {
        kind: String,
        #[arg(long)]
        graph: PathBuf,
        #[arg(long)]
        name: String,
    },
    /// Benchmarks (print p50/p99/max against a baseline measured in the same run).
    #[command(subcommand)]
    Bench(bench::BenchCmd),
}

fn load_graph(path: &Path) -> Result<Graph, ExitCode> {
    Graph::load(path, &daji_nodes::check_node).map_err(|e| {
        eprintln!("daji: error: {e}");
        ExitCode::from(exit::CONFIG as u8)
    })
}

fn main() -> ExitCode {
    daji_runtime::logging::init();
    let cli = Cli::parse();
    match cli.command {
        Cmd::Launch { graph, duration } => {
            let duration = match duration {
                Some(d) if !(d.is_finite() && d > 0.0) => {
                    eprintln!(
                        "daji: error: --duration: expected a positive number of seconds, found {d}"
                    );
                    return ExitCode::from(exit::CONFIG as u8);
                }
                d => d.map(Duration::from_secs_f64),
            };
            let graph = match load_graph(&graph) {
                Ok(g) => g,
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
        Cmd::Check { graph } => match load_graph(&graph) {
            Ok(g) => {
                let order: Vec<&str> = g
                    .start_order
                    .iter()
                    .map(|&i| g.config.nodes[i].name.as_str())
                    .collect();
                println!(
                    "{}: graph '{}' is valid; start order: {}",
                    graph.display(),
                    g.name(),
                    order.join(" → ")
                );
                ExitCode::SUCCESS
            }
            Err(c) => c,
        },
        Cmd::Status { graph, watch } => {
            let name = if graph.ends_with(".toml") || Path::new(&graph).exists() {
                match load_graph(Path::new(&graph)) {
                    Ok(g) => g.name().to_string(),
                    Err(c) => return c,
                }
            } else {
                graph
            };
            status::run(&name, watch)
        }
        Cmd::Echo {
            topic,
            graph,
            count,
            timeout,
        } => echo::run(&graph, &topic, count, timeout),
        Cmd::Render {
            graph,
            out,
            seconds,
            fps,
            width,
            height,
        } => {
            let args = render_cmd::RenderArgs {
                graph,
                out,
                seconds,
                fps,
                width,
                height,
            };
            match render_cmd::run(&args) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("daji: error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Nodes => {
            for k in daji_nodes::KINDS {
                println!("{:<16} {}", k.name, k.about);
            }
            ExitCode::SUCCESS
        }
        Cmd::Node { kind, graph, name } => {
            let Some(k) = daji_nodes::find(&kind) else {
                eprintln!("daji: error: unknown node kind {kind:?} (see `daji nodes`)");
                return ExitCode::from(exit::CONFIG as u8);
            };
            let ctx = match NodeContext::start(&graph, &name) {
                Ok(c) => c,
                Err(e) => {
                    eprintln!("daji: error: node {name}: {e}");
                    return ExitCode::from(exit::CONFIG as u8);
                }
            };
            match (k.run)(ctx) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("daji: error: node {name}: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Cmd::Bench(b) => bench::run(b),
    }
}

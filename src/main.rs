//! `daji`: the supervisor and command-line tool of the daji runtime.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod act_cmd;
mod bag_cmd;
mod bench;
mod echo;
mod echo_ros;
mod eval_cmd;
mod eval_report;
mod flow_cmd;
mod graph_cmd;
mod probe_cmd;
mod render_cmd;
mod say_cmd;
mod send_cmd;
mod status;
mod train_cmd;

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
    Launch(graph_cmd::LaunchArgs),
    /// Check a graph file without starting anything.
    Check(graph_cmd::CheckArgs),
    /// Show the live nodes of a running graph and their telemetry.
    Status(graph_cmd::StatusArgs),
    /// Print the messages of one of a running graph's topics (robot_state, joint_command,
    /// intent_chunk, executed_intent, instruction, instruction_status, diagnostics, velocity_command,
    /// estop).
    Echo(echo::EchoArgs),
    /// Render the graph's simulated G1 offscreen: `--out x.png` (initial pose), `--out x.gif`
    /// (a deterministic in-process run under the posture controller), or `--bag DIR --out x.gif`
    /// (a recorded run).
    Render(render_cmd::RenderArgs),
    /// Lockstep rollouts of a graph's controller on its simulated G1: success, falls, velocity
    /// tracking, jerk (PJ/MJ), controller latency.
    Eval(eval_cmd::EvalArgs),
    /// Train DAJI's models (CPU, Rust, the runtime's own sim and networks).
    #[command(subcommand)]
    Train(train_cmd::TrainCmd),
    /// Publish a message on a running graph's topic.
    #[command(subcommand)]
    Send(send_cmd::SendCmd),
    /// List the node kinds this build knows.
    Nodes,
    /// Run one node (the supervisor does this for every node of a graph).
    Node(graph_cmd::NodeArgs),
    /// Benchmarks (print p50/p99/max against a baseline measured in the same run).
    #[command(subcommand)]
    Bench(bench::BenchCmd),
    /// DAJI-Act model files (seeded initialisation, inspection).
    #[command(subcommand)]
    Act(act_cmd::ActCmd),
    /// DAJI-Flow model files (seeded initialisation, inspection).
    #[command(subcommand)]
    Flow(flow_cmd::FlowCmd),
    /// Record the graph's topics into an MCAP bag (ros2msg + CDR, rosbag2 folder layout).
    Record(bag_cmd::RecordArgs),
    /// Bags: info, recover, play, replay-act.
    #[command(subcommand)]
    Bag(bag_cmd::BagCmd),
    /// Tell the robot what to do: an instruction for DAJI-Flow (iceoryx2 `instruction` topic,
    /// or ROS 2 `/daji/instruction` with --ros).
    Say(say_cmd::SayArgs),
}

/// Exit status of a command: 0, or 1 with the error chain on one line.
fn exit_on(r: anyhow::Result<()>) -> ExitCode {
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Commands read through a pipe (`daji status daji | head`) end quietly when the reader goes
/// away, as Unix tools do, instead of panicking on EPIPE. The supervisor, nodes, the recorder
/// and benchmarks keep Rust's default (SIGPIPE ignored), so a closed socket is an error they
/// handle; if their standard output is a closed pipe, the print's panic unwinds (guards clean
/// up their processes and shared memory) without a message or backtrace.
fn end_quietly_on_closed_pipe(cmd: &Cmd) {
    if !matches!(
        cmd,
        Cmd::Launch(_) | Cmd::Node(_) | Cmd::Bench(_) | Cmd::Record(_)
    ) {
        // SAFETY: sets a signal disposition before any thread starts.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
        return;
    }
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let p = info.payload();
        let msg = p
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| p.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if !(msg.starts_with("failed printing to std") && msg.contains("Broken pipe")) {
            default(info);
        }
    }));
}

fn main() -> ExitCode {
    daji_runtime::logging::init();
    let cli = Cli::parse();
    end_quietly_on_closed_pipe(&cli.command);
    match cli.command {
        Cmd::Launch(a) => graph_cmd::launch(a),
        Cmd::Check(a) => graph_cmd::check(a),
        Cmd::Status(a) => graph_cmd::status(a),
        Cmd::Echo(a) => echo::run_cli(a),
        Cmd::Render(a) => exit_on(render_cmd::run(&a)),
        Cmd::Send(c) => send_cmd::run(c),
        Cmd::Eval(a) => exit_on(eval_cmd::run(&a)),
        Cmd::Nodes => graph_cmd::nodes(),
        Cmd::Node(a) => graph_cmd::node(a),
        Cmd::Bench(b) => bench::run(b),
        Cmd::Act(a) => exit_on(act_cmd::run(a)),
        Cmd::Train(t) => exit_on(train_cmd::run(t)),
        Cmd::Flow(f) => exit_on(flow_cmd::run(f)),
        Cmd::Record(a) => bag_cmd::record(a),
        Cmd::Bag(b) => bag_cmd::run(b),
        Cmd::Say(a) => say_cmd::run(a),
    }
}

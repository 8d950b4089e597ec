//! `daji`: the supervisor and command-line tool of the daji runtime.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use daji_runtime::config::Graph;
use daji_runtime::node::NodeContext;
use daji_runtime::supervisor::{exit, LaunchOptions, Supervisor};

mod act_cmd;
mod bag_cmd;
mod bench;
mod echo;
mod echo_ros;
mod eval_cmd;
mod flow_cmd;
mod render_cmd;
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
    /// intent_chunk, executed_intent, instruction, diagnostics, velocity_command, estop).
    Echo {
        /// An iceoryx2 topic, or with --ros a ROS 2 topic (`/joint_states`, `/lowcmd`, …).
        topic: String,
        /// Graph name.
        #[arg(long, default_value = "demo")]
        graph: String,
        /// Read the topic from ROS 2 (prints JSON lines).
        #[arg(long)]
        ros: bool,
        /// ROS 2 type (`sensor_msgs/msg/JointState`); default: from the bridge's topic names.
        #[arg(long = "type", requires = "ros")]
        ros_type: Option<String>,
        /// Network for DDS: lo (default), an interface name, an IP address, or all.
        #[arg(long, default_value = "lo")]
        interface: String,
        /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
        #[arg(long)]
        domain_id: Option<u16>,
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
    /// Lockstep rollouts of a graph's controller on its simulated G1: success, falls, velocity
    /// tracking, jerk (PJ/MJ), controller latency.
    Eval {
        #[arg(default_value = "configs/teacher-walk.toml")]
        graph: PathBuf,
        /// Controller node of the graph (default: its onnx-policy or posture node).
        #[arg(long)]
        node: Option<String>,
        /// Comma-separated: stand, forward, backward, turn, circle, sidestep, switch, or
        /// vel:VX:VY:YAW for a constant command (m/s, m/s, rad/s).
        #[arg(long, default_value = "stand,forward,backward,turn,circle")]
        scenarios: String,
        #[arg(long, default_value_t = 5)]
        seeds: u64,
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// Initial joint noise, ± rad (seeded).
        #[arg(long, default_value_t = 0.05)]
        noise: f64,
        /// Pushes: INTERVAL_S:MAX_VELOCITY (m/s), e.g. 5:0.5.
        #[arg(long)]
        push: Option<String>,
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long)]
        csv: Option<PathBuf>,
        /// GIF of the first scenario's first rollout.
        #[arg(long)]
        video: Option<PathBuf>,
        /// Behaviour references instead of velocity scenarios: `all`, a comma-separated list
        /// (stand, walk_forward, wave_right, …; `daji train behaviours`), `random:N` (N
        /// random switch sequences, a behaviour every 3–8 s, as in training), or `seq:A,B,…`
        /// (one sequence, a behaviour every --switch-every s). The act node is fed E_ref
        /// latents of the references, or, when the graph has a flow node, DAJI-Flow's latents
        /// for the behaviours' phrasings; with --teacher the composite teacher runs.
        #[arg(long)]
        behaviours: Option<String>,
        /// Evaluate the composite teacher (walker + scripted arms) on the behaviours.
        #[arg(long, requires = "behaviours")]
        teacher: bool,
        /// The walker policy of the composite teacher (also the gait clock of references).
        #[arg(long, default_value = "configs/policies/holosoma_g1_walk.toml")]
        walker: PathBuf,
        /// With --teacher: a second walker that labels the pure sidesteps, as in
        /// `daji train act --sidestep-walker`.
        #[arg(long, requires = "teacher")]
        sidestep_walker: Option<PathBuf>,
        /// The sidestep walker's lateral command is the behaviour's times this.
        #[arg(long, requires = "sidestep_walker", default_value_t = 2.0)]
        sidestep_gain: f64,
        /// With a flow node in the graph, DAJI-Flow drives the act node from instructions:
        /// the behaviours' phrasings from data/phrases/: `development` (held out; the recipe
        /// was tuned on it), `validation` (held out; choices are made on it), `test` (held
        /// out; reported only) or `train`.
        #[arg(long, default_value = "development", value_parser = daji_offline::phrases::Split::parse)]
        phrasings: daji_offline::phrases::Split,
        /// With --behaviours random:N: a new behaviour every this many seconds (streaming
        /// instruction switches) instead of every 3–8 s; with seq: its period (5 s).
        #[arg(long, requires = "behaviours")]
        switch_every: Option<f64>,
        /// Evaluate this DAJI-Flow model in place of the graph's (e.g. an ablation).
        #[arg(long)]
        flow_model: Option<PathBuf>,
        /// DAJI-Flow's classifier-free guidance weight (1: unguided) instead of the model's.
        #[arg(long)]
        guidance: Option<f64>,
    },
    /// Train DAJI's models (CPU, Rust, the runtime's own sim and networks).
    #[command(subcommand)]
    Train(train_cmd::TrainCmd),
    /// Publish a message on a running graph's topic.
    #[command(subcommand)]
    Send(SendCmd),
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
    Say {
        /// The instruction; `-` reads it from standard input.
        text: String,
        /// Publish on this graph's iceoryx2 `instruction` topic (same host).
        #[arg(long, required_unless_present = "ros", conflicts_with = "ros")]
        graph: Option<String>,
        /// Keep re-sending for this long, s (a Flow node that starts later still gets it).
        #[arg(long, default_value_t = 0.3)]
        repeat_for: f64,
        /// Publish a std_msgs/String on ROS 2 instead (any host that reaches the bridge).
        #[arg(long)]
        ros: bool,
        /// ROS 2 topic.
        #[arg(long, default_value = "/daji/instruction")]
        topic: String,
        /// Network for DDS: lo (default), an interface name, an IP address, or all.
        #[arg(long, default_value = "lo")]
        interface: String,
        /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
        #[arg(long)]
        domain_id: Option<u16>,
        /// Seconds to wait for a subscriber (the bridge) to match.
        #[arg(long, default_value_t = 10.0)]
        wait_s: f64,
    },
}

#[derive(Subcommand)]
enum SendCmd {
    /// A base velocity command for walking controllers (velocity_command topic).
    Velocity {
        /// Forward, m/s.
        #[arg(allow_hyphen_values = true)]
        vx: f32,
        /// Leftward, m/s.
        #[arg(allow_hyphen_values = true)]
        vy: f32,
        /// Yaw rate, rad/s.
        #[arg(allow_hyphen_values = true)]
        yaw_rate: f32,
        #[arg(long, default_value = "teacher")]
        graph: String,
        /// Keep re-sending for this long, s (subscribers that join late still get it).
        #[arg(long, default_value_t = 0.5)]
        repeat_for: f64,
    },
    /// Engage the emergency stop (estop topic): DAJI-Act sends only damping e-stop commands
    /// until restarted, and the robot latches damping.
    Estop {
        #[arg(long)]
        graph: String,
        /// Keep re-sending for this long, s.
        #[arg(long, default_value_t = 0.5)]
        repeat_for: f64,
    },
}

/// Publishes `msg` on a running graph's `topic`, again every `period` for `repeat_for` seconds
/// (subscribers that join late still get it). A graph none of whose nodes has the topic or
/// its telemetry open is not running: refused before anything is created in shared memory.
pub fn publish_repeated<T: daji_msgs::Message>(
    graph: &str,
    topic: &str,
    msg: &T,
    repeat_for: f64,
    period: Duration,
) -> anyhow::Result<()> {
    use daji_runtime::transport::topics;
    let t = daji_runtime::transport::Transport::new(
        graph,
        &format!("daji-send-{}", std::process::id()),
    )?;
    if !t.topic_exists(topic)? && !t.topic_exists(topics::DIAGNOSTICS)? {
        // Joining made iceoryx2's node-counter segment for the graph: leave nothing behind.
        drop(t);
        let _ = daji_runtime::transport::remove_graph_files(graph);
        anyhow::bail!("graph {graph:?} is not running (start it with `daji launch GRAPH.toml`; `daji status {graph}` lists its nodes)");
    }
    let p = t.publisher::<T>(topic)?;
    let until = std::time::Instant::now() + Duration::from_secs_f64(repeat_for.max(0.0));
    loop {
        p.publish(msg)?;
        if std::time::Instant::now() >= until {
            return Ok(());
        }
        std::thread::sleep(period);
    }
}

fn send(cmd: SendCmd) -> ExitCode {
    use daji_msgs::Message;
    use daji_runtime::transport::topics;
    let (r, done) = match cmd {
        SendCmd::Estop { graph, repeat_for } => {
            let mut e = daji_msgs::EStop::zeroed();
            e.engaged = 1;
            let r = publish_repeated(
                &graph,
                topics::ESTOP,
                &e,
                repeat_for,
                Duration::from_millis(20),
            );
            (r, format!("e-stop engaged on graph {graph}"))
        }
        SendCmd::Velocity {
            vx,
            vy,
            yaw_rate,
            graph,
            repeat_for,
        } => {
            if ![vx, vy, yaw_rate].iter().all(|v| v.is_finite()) {
                eprintln!("daji: error: velocity components must be finite numbers");
                return ExitCode::from(2);
            }
            let mut c = daji_msgs::VelocityCommand::zeroed();
            (c.vx, c.vy, c.yaw_rate) = (vx, vy, yaw_rate);
            let r = publish_repeated(
                &graph,
                topics::VELOCITY_COMMAND,
                &c,
                repeat_for,
                Duration::from_millis(100),
            );
            (r, String::new())
        }
    };
    match r {
        Ok(()) => {
            if !done.is_empty() {
                println!("{done}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("daji: error: {e}");
            ExitCode::FAILURE
        }
    }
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

fn load_graph(path: &Path) -> Result<Graph, ExitCode> {
    Graph::load(path, &daji_nodes::check_node).map_err(|e| {
        eprintln!("daji: error: {e}");
        ExitCode::from(exit::CONFIG as u8)
    })
}

/// Commands read through a pipe (`daji status daji | head`) end quietly when the reader goes
/// away, as Unix tools do, instead of panicking on EPIPE. The supervisor, nodes, the recorder
/// and benchmarks keep Rust's default (SIGPIPE ignored), so a closed socket is an error they
/// handle; if their standard output is a closed pipe, the print's panic unwinds (guards clean
/// up their processes and shared memory) without a message or backtrace.
fn end_quietly_on_closed_pipe(cmd: &Cmd) {
    if !matches!(
        cmd,
        Cmd::Launch { .. } | Cmd::Node { .. } | Cmd::Bench(_) | Cmd::Record(_)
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
            ros,
            ros_type,
            interface,
            domain_id,
        } => {
            if ros {
                echo_ros::run(echo_ros::Args {
                    topic: &topic,
                    ros_type: ros_type.as_deref(),
                    interface: &interface,
                    domain_id,
                    count,
                    timeout,
                })
            } else {
                echo::run(&graph, &topic, count, timeout)
            }
        }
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
            exit_on(render_cmd::run(&args))
        }
        Cmd::Send(c) => send(c),
        Cmd::Eval {
            graph,
            node,
            scenarios,
            seeds,
            seconds,
            noise,
            push,
            json,
            csv,
            video,
            behaviours,
            teacher,
            walker,
            sidestep_walker,
            sidestep_gain,
            phrasings,
            switch_every,
            flow_model,
            guidance,
        } => {
            let a = eval_cmd::EvalArgs {
                phrasings,
                switch_every,
                flow_model,
                guidance,
                behaviours,
                teacher,
                walker,
                sidestep: sidestep_walker.map(|walker| daji_offline::teacher::SidestepTeacher {
                    walker,
                    lateral_gain: sidestep_gain,
                }),
                graph,
                node,
                scenarios,
                seeds,
                seconds,
                noise,
                push,
                json,
                csv,
                video,
            };
            exit_on(eval_cmd::run(&a))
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
        Cmd::Act(a) => exit_on(act_cmd::run(a)),
        Cmd::Train(t) => exit_on(train_cmd::run(t)),
        Cmd::Flow(f) => exit_on(flow_cmd::run(f)),
        Cmd::Record(a) => bag_cmd::record(a),
        Cmd::Bag(b) => bag_cmd::run(b),
        Cmd::Say {
            text,
            graph,
            repeat_for,
            ros,
            topic,
            interface,
            domain_id,
            wait_s,
        } => {
            let text = match flow_cmd::read_text(&text) {
                Ok(t) => t,
                Err(e) => {
                    eprintln!("daji say: error: {e}");
                    return ExitCode::from(2);
                }
            };
            if ros {
                return match flow_cmd::say_ros(&text, &topic, &interface, domain_id, wait_s) {
                    Ok(d) => {
                        println!("instruction sent on {topic} (ROS 2 domain {d})");
                        ExitCode::SUCCESS
                    }
                    Err(flow_cmd::SayError::Refused(e)) => {
                        eprintln!("daji say: error: {e}");
                        ExitCode::from(2)
                    }
                    Err(flow_cmd::SayError::Failed(e)) => {
                        eprintln!("daji say: error: {e:#}");
                        ExitCode::FAILURE
                    }
                };
            }
            let graph = graph.unwrap_or_default();
            match flow_cmd::say(&text, &graph, repeat_for) {
                Ok(id) => {
                    println!("instruction {id} sent to graph {graph}");
                    ExitCode::SUCCESS
                }
                Err(flow_cmd::SayError::Refused(e)) => {
                    eprintln!("daji say: error: {e}");
                    ExitCode::from(2)
                }
                Err(flow_cmd::SayError::Failed(e)) => {
                    eprintln!("daji say: error: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}

//! `daji send`: one message on a running graph's topic (velocity command, e-stop), and the
//! publishing helper `daji say` shares.

use std::process::ExitCode;
use std::time::Duration;

use clap::Subcommand;

#[derive(Subcommand)]
pub enum SendCmd {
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
    let t = join_running(graph, topic)?;
    let p = t.publisher::<T>(topic)?;
    let until = std::time::Instant::now() + Duration::from_secs_f64(repeat_for.max(0.0));
    loop {
        p.publish(msg)?;
        if std::time::Instant::now() >= until {
            linger();
            return Ok(());
        }
        std::thread::sleep(period);
    }
}

/// A sample lives in its publisher's shared memory: a publisher that leaves at once can take
/// its last message with it before a subscriber on a loaded machine has read it. Staying this
/// long gives every subscriber polling at ≥ 5 Hz its turn.
pub fn linger() {
    std::thread::sleep(Duration::from_millis(300));
}

/// Joins a running graph's transport to publish on `topic`; refuses a graph none of whose
/// nodes has the topic or its telemetry open (not running) before anything is left behind.
pub fn join_running(
    graph: &str,
    topic: &str,
) -> anyhow::Result<daji_runtime::transport::Transport> {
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
    Ok(t)
}

pub fn run(cmd: SendCmd) -> ExitCode {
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

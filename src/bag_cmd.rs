//! `daji record` and `daji bag info|recover|play|replay-act`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::Subcommand;
use daji_msgs::{
    EStop, ExecutedIntent, Instruction, IntentChunk, JointCommand, RobotState, VelocityCommand,
};
use daji_recorder::bag::{self, reader, Compression};
use daji_recorder::{Recorder, RecorderParams};
use daji_runtime::executor::{monotonic_ns, sleep_until};
use daji_runtime::transport::{event_loop, topics, Transport};

#[derive(clap::Args)]
pub struct RecordArgs {
    /// Graph to record.
    #[arg(long)]
    graph: String,
    /// Bag folder (must not hold a bag yet).
    #[arg(long)]
    out: PathBuf,
    /// Comma-separated iceoryx2 topics (default: all).
    #[arg(long, value_delimiter = ',')]
    topics: Vec<String>,
    #[arg(long, default_value = "zstd")]
    compression: String,
    /// Stop after this many seconds (default: Ctrl-C).
    #[arg(long)]
    duration: Option<f64>,
    #[arg(long, default_value_t = 0.0)]
    split_mb: f64,
    #[arg(long, default_value_t = 0.0)]
    split_s: f64,
    /// Write the open chunk at least this often, s.
    #[arg(long, default_value_t = 0.5)]
    flush_s: f64,
    /// URDF for /robot_description ("" to leave it out).
    #[arg(long, default_value_t = daji_msgs::assets::g1_urdf().to_string_lossy().into_owned())]
    urdf: String,
}

#[derive(Subcommand)]
pub enum BagCmd {
    /// Topics, types, message counts, duration and rates of a bag folder or MCAP file.
    Info { path: PathBuf },
    /// Rewrites a bag whose recorder was killed (files cut short, metadata.yaml stale) into a
    /// complete bag at OUT: every message up to the last complete chunk.
    Recover { path: PathBuf, out: PathBuf },
    /// Publishes a bag's daji topics on a graph's iceoryx2 topics, with the recorded timing.
    Play {
        path: PathBuf,
        #[arg(long)]
        graph: String,
        /// Speed factor (2 = twice as fast).
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Comma-separated iceoryx2 topics to publish (default: all recorded ones).
        #[arg(long, value_delimiter = ',')]
        topics: Vec<String>,
        /// Start again at the end.
        #[arg(long = "loop")]
        looped: bool,
    },
    /// Feeds a bag's RobotState and IntentChunk into DAJI-Act (the graph's `act` node
    /// parameters) and compares its commands with the recorded ones, bit for bit.
    ReplayAct {
        path: PathBuf,
        /// Graph file whose act node (model, params) to use.
        #[arg(long)]
        graph: PathBuf,
    },
}

pub fn record(a: RecordArgs) -> ExitCode {
    daji_runtime::signal::install();
    let run = || -> anyhow::Result<()> {
        let mut p = RecorderParams {
            compression: Compression::parse(&a.compression).map_err(|e| anyhow::anyhow!(e))?,
            split_mb: a.split_mb,
            split_s: a.split_s,
            flush_s: a.flush_s,
            urdf: a.urdf.clone(),
            ..RecorderParams::default()
        };
        if !a.topics.is_empty() {
            p.topics = a.topics.clone();
        }
        p.check()
            .map_err(|(k, m)| anyhow::anyhow!("--{}: {m}", k.replace('_', "-")))?;
        let t = Transport::new(&a.graph, &format!("daji-record-{}", std::process::id()))?;
        let (mut rec, sources) = Recorder::new(&t, &p, a.out.clone(), Path::new("."), false)?;
        eprintln!("recording graph {} into {}", a.graph, a.out.display());
        let end = a.duration.map(|d| monotonic_ns() + (d * 1e9) as u64);
        event_loop(&sources.inboxes(), Duration::from_millis(100), |_| {
            rec.poll(&sources);
            let stop = daji_runtime::signal::requested().is_some()
                || end.is_some_and(|e| monotonic_ns() >= e)
                || rec.failed.is_some();
            if stop {
                std::ops::ControlFlow::Break(())
            } else {
                std::ops::ControlFlow::Continue(())
            }
        })?;
        rec.finish(&sources)?;
        if let Some(e) = &rec.failed {
            anyhow::bail!("recording stopped: {e}");
        }
        println!(
            "bag {}: {} messages, {} dropped ({})",
            a.out.display(),
            rec.messages(),
            rec.dropped(),
            rec.summary()
        );
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji record: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

pub fn run(cmd: BagCmd) -> ExitCode {
    daji_runtime::signal::install();
    let r = match cmd {
        BagCmd::Info { path } => info(&path),
        BagCmd::Recover { path, out } => recover(&path, &out),
        BagCmd::Play {
            path,
            graph,
            rate,
            topics,
            looped,
        } => play(&path, &graph, rate, &topics, looped),
        BagCmd::ReplayAct { path, graph } => replay_act(&path, &graph),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("daji bag: error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn info(path: &Path) -> anyhow::Result<ExitCode> {
    let i = reader::info(path)?;
    let dur = i.end_ns.saturating_sub(i.start_ns) as f64 / 1e9;
    println!("bag: {}", path.display());
    for (f, n, trunc) in &i.files {
        match trunc {
            Some(why) => println!("  file {} ({n} messages) TRUNCATED: {why}", f.display()),
            None => println!("  file {} ({n} messages)", f.display()),
        }
    }
    println!("duration: {dur:.3} s");
    println!(
        "messages: {}",
        i.topics.values().map(|t| t.count).sum::<u64>()
    );
    println!(
        "{:<28} {:<36} {:>9} {:>9}",
        "topic", "type", "count", "rate Hz"
    );
    let truncated = i.files.iter().filter(|f| f.2.is_some()).count();
    for (name, t) in &i.topics {
        let span = t.last_ns.saturating_sub(t.first_ns) as f64 / 1e9;
        let rate = if t.count > 1 && span > 0.0 {
            format!("{:.1}", (t.count - 1) as f64 / span)
        } else {
            "-".into()
        };
        println!("{name:<28} {:<36} {:>9} {rate:>9}", t.ros_type, t.count);
    }
    if truncated > 0 {
        eprintln!(
            "daji bag: {truncated} file(s) cut short (recorder killed?): the messages above are \
             what they hold up to their last complete chunk; `daji bag recover {} OUT` writes a \
             complete bag of them",
            path.display()
        );
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

fn recover(path: &Path, out: &Path) -> anyhow::Result<ExitCode> {
    let n = bag::recover(path, out)?;
    println!("recovered {n} messages into {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// Decodes one recorded message and publishes it.
type SendFn = Box<dyn Fn(&[u8]) -> Result<(), String>>;

/// A publisher for one recorded daji topic.
struct Replayer {
    topic: &'static str,
    send: SendFn,
}

fn replayer(t: &Transport, topic: &'static str) -> anyhow::Result<Replayer> {
    macro_rules! pubr {
        ($ty:ty, $msg:ty, $conv:expr) => {{
            let p = t.publisher::<$ty>(topic)?;
            Box::new(move |b: &[u8]| {
                let m: $msg = bag::from_cdr(b)?;
                let v: $ty = $conv(&m).map_err(|e| e.to_string())?;
                p.publish(&v).map(|_| ()).map_err(|e| e.to_string())
            }) as SendFn
        }};
    }
    use daji_msgs::ros::*;
    let send = match topic {
        topics::ROBOT_STATE => pubr!(RobotState, RobotStateMsg, RobotState::from_ros),
        topics::JOINT_COMMAND => pubr!(JointCommand, JointCommandMsg, JointCommand::from_ros),
        topics::INTENT_CHUNK => pubr!(IntentChunk, IntentChunkMsg, IntentChunk::from_ros),
        topics::EXECUTED_INTENT => {
            pubr!(ExecutedIntent, ExecutedIntentMsg, ExecutedIntent::from_ros)
        }
        topics::INSTRUCTION => pubr!(Instruction, InstructionMsg, Instruction::from_daji_ros),
        topics::VELOCITY_COMMAND => pubr!(
            VelocityCommand,
            VelocityCommandMsg,
            VelocityCommand::from_daji_ros
        ),
        topics::ESTOP => pubr!(EStop, EStopMsg, EStop::from_ros),
        other => anyhow::bail!("topic {other} cannot be played back"),
    };
    Ok(Replayer { topic, send })
}

fn play(
    path: &Path,
    graph: &str,
    rate: f64,
    only: &[String],
    looped: bool,
) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(rate.is_finite() && rate > 0.0, "--rate must be > 0");
    for f in reader::bag_files(path)? {
        if let Some(why) = reader::read_file(&f)?.truncated {
            eprintln!(
                "daji bag: warning: {}: {why}; playing what it holds",
                f.display()
            );
        }
    }
    let msgs = reader::messages(path)?;
    let t = Transport::new(graph, &format!("daji-play-{}", std::process::id()))?;
    let mut pubs: Vec<(String, Replayer)> = Vec::new();
    for c in bag::CHANNELS
        .iter()
        .filter(|c| !c.daji_topic.is_empty() && c.daji_topic != topics::DIAGNOSTICS)
    {
        if (only.is_empty() || only.iter().any(|o| o == c.daji_topic))
            && msgs.iter().any(|m| m.topic == c.ros_topic)
        {
            pubs.push((c.ros_topic.to_string(), replayer(&t, c.daji_topic)?));
        }
    }
    for o in only {
        anyhow::ensure!(
            pubs.iter().any(|(_, r)| r.topic == o),
            "topic {o} is not in the bag (or cannot be played back)"
        );
    }
    let Some(first) = msgs.first().map(|m| m.log_ns) else {
        anyhow::bail!("the bag has no messages");
    };
    let mut sent = 0u64;
    let mut refused = 0u64;
    loop {
        let t0 = monotonic_ns();
        for m in &msgs {
            if daji_runtime::signal::requested().is_some() {
                println!("played {sent} messages ({refused} refused)");
                return Ok(ExitCode::SUCCESS);
            }
            let Some((_, r)) = pubs.iter().find(|(n, _)| *n == m.topic) else {
                continue;
            };
            sleep_until(t0 + ((m.log_ns - first) as f64 / rate) as u64);
            match (r.send)(&m.data) {
                Ok(()) => sent += 1,
                Err(e) => {
                    refused += 1;
                    if refused <= 10 {
                        eprintln!("{}: not played: {e}", m.topic);
                    }
                }
            }
        }
        if !looped {
            break;
        }
    }
    println!("played {sent} messages ({refused} refused)");
    Ok(ExitCode::SUCCESS)
}

fn replay_act(path: &Path, graph_file: &Path) -> anyhow::Result<ExitCode> {
    use daji_msgs::ros::{IntentChunkMsg, JointCommandMsg, RobotStateMsg};
    let graph = daji_runtime::config::Graph::load(graph_file, &daji_nodes::check_node)?;
    let (params, base) = daji_control::act::graph_act_params(&graph, None)?;
    let mut act = daji_control::act::ActController::load(params, &base)?;
    let msgs = reader::messages(path)?;
    let topic = |t: &str| bag::CHANNELS[bag::channel_by_daji_topic(t).expect("table")].ros_topic;
    let (ts, tc, tj) = (
        topic(topics::ROBOT_STATE),
        topic(topics::INTENT_CHUNK),
        topic(topics::JOINT_COMMAND),
    );
    // The recorded command for each state tick, and when it was logged.
    let mut recorded = std::collections::BTreeMap::new();
    for m in msgs.iter().filter(|m| m.topic == tj) {
        let c = JointCommand::from_ros(&bag::from_cdr::<JointCommandMsg>(&m.data)?)?;
        recorded.entry(c.state_tick).or_insert((m.log_ns, c));
    }
    let chunks: Vec<(u64, IntentChunk)> = msgs
        .iter()
        .filter(|m| m.topic == tc)
        .map(|m| {
            Ok((
                m.log_ns,
                IntentChunk::from_ros(&bag::from_cdr::<IntentChunkMsg>(&m.data)?)?,
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    // Which chunk each tick's latent came from (to know which ticks the bag can reproduce).
    let te = topic(topics::EXECUTED_INTENT);
    let mut executed = std::collections::BTreeMap::new();
    for m in msgs.iter().filter(|m| m.topic == te) {
        let e = ExecutedIntent::from_ros(&bag::from_cdr::<daji_msgs::ros::ExecutedIntentMsg>(
            &m.data,
        )?)?;
        executed.insert(e.tick, e);
    }
    let mut next_chunk = 0;
    let mut pushed = std::collections::BTreeSet::new();
    let (mut compared, mut equal, mut first_diff, mut primed) = (0u64, 0u64, None, 0u64);
    let mut started = false;
    // The state each command answered: the last one with its tick logged before the command
    // (a robot may publish the same tick again while it waits for its first command), else the
    // first with its tick (a recorder that stalled, rotating a file, logs a burst of states and
    // commands in whatever order it drains them).
    let mut answered: std::collections::BTreeMap<u64, RobotState> =
        std::collections::BTreeMap::new();
    for m in msgs.iter().filter(|m| m.topic == ts) {
        let s = RobotState::from_ros(&bag::from_cdr::<RobotStateMsg>(&m.data)?)?;
        let Some((cmd_log, _)) = recorded.get(&s.tick) else {
            continue;
        };
        // Messages come in log order: every state logged before the command precedes those
        // logged after it.
        if m.log_ns <= *cmd_log || !answered.contains_key(&s.tick) {
            answered.insert(s.tick, s);
        }
    }
    for s in answered.values() {
        let Some((cmd_log, want)) = recorded.get(&s.tick) else {
            continue;
        };
        // Every chunk Act could have had when it answered this state.
        while next_chunk < chunks.len() && chunks[next_chunk].0 <= *cmd_log {
            let _ = act.push_chunk(&chunks[next_chunk].1);
            pushed.insert(chunks[next_chunk].1.chunk_index);
            next_chunk += 1;
        }
        // Until the bag holds everything this tick depended on (the recording started
        // mid-run: the first command, and latents from chunks sent before it), the recorded
        // command primes the controller instead of being compared.
        let from_missing_chunk = executed
            .get(&s.tick)
            .is_some_and(|e| e.source == 0 && !pushed.contains(&e.chunk_index));
        // A bag that holds Act's first command (seq 0) holds its whole history: a fresh
        // controller replays it from the start.
        if !started && want.header.seq == 0 {
            started = true;
        }
        if !started || from_missing_chunk {
            act.resume_from(want);
            let _ = act.tick(s);
            act.resume_from(want);
            primed += 1;
            started = true;
            continue;
        }
        // A damping / e-stop answer is the controller's fallback (stale state, e-stop).
        let answer = if want.mode == daji_msgs::CommandMode::Normal as u32 {
            act.tick(s)
        } else {
            act.fallback(s.tick)
        };
        let got = answer.command;
        compared += 1;
        if got.mode == want.mode && got.motors == want.motors {
            equal += 1;
        } else {
            if first_diff.is_none() {
                first_diff = Some(s.tick);
            }
            let d = got
                .motors
                .iter()
                .zip(&want.motors)
                .map(|(a, b)| (a.q - b.q).abs())
                .fold(0.0f32, f32::max);
            if compared - equal <= 10 {
                let rec = executed
                    .get(&s.tick)
                    .map(|e| {
                        format!(
                            "source {} chunk {} frame {} (latent {})",
                            e.source,
                            e.chunk_index,
                            e.frame,
                            if answer.latent == e.latent {
                                "same"
                            } else {
                                "DIFFERENT"
                            }
                        )
                    })
                    .unwrap_or_else(|| "not recorded".into());
                eprintln!(
                    "tick {}: commands differ (max |Δq| {d:.3e} rad); latent: recorded {rec}, replayed {:?} chunk {} frame {}",
                    s.tick, answer.source, answer.chunk_index, answer.frame
                );
            }
        }
    }
    anyhow::ensure!(
        compared > 0,
        "no RobotState with a recorded JointCommand in the bag"
    );
    println!(
        "replayed {compared} ticks (after {primed} priming ticks): {equal} commands bit-identical, {} differ",
        compared - equal
    );
    if let Some(t) = first_diff {
        println!("first difference at tick {t}");
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

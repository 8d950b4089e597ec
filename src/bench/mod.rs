//! `daji bench …`: measured speed of the runtime's building blocks, each against a baseline
//! measured in the same run on the same machine. One module per bench; what they share (CPU
//! name, statistics, child processes, the private network namespace) is [`common`].

mod act;
pub(crate) mod common;
mod control;
mod e2e;
mod executor;
mod faults;
mod flow;
mod flow_ort;
mod graph;
mod liveview;
mod policy;
mod receiver;
mod record;
mod ros2;
mod sim;
mod transport;

use std::process::ExitCode;

use clap::Subcommand;

#[derive(Subcommand)]
pub enum BenchCmd {
    /// Latency of a 3.8 KB IntentChunk between two processes: iceoryx2 with event wake-up vs a
    /// Unix socket.
    Transport {
        #[arg(long, default_value_t = 10_000)]
        samples: usize,
        /// Publication rate, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate_hz: f64,
        /// The subscriber's `rt.arrival_spin_us` in the third run (poll for the sample that is
        /// due, at most this long per sample).
        #[arg(long, default_value_t = 200)]
        arrival_spin_us: u32,
    },
    /// Period error of a periodic task while another process burns a core: daji's absolute-
    /// deadline executor vs a relative-sleep loop.
    Executor {
        /// Seconds for each of the two loops.
        #[arg(long, default_value_t = 60.0)]
        duration: f64,
        #[arg(long, default_value_t = 50.0)]
        rate_hz: f64,
        /// Do not start the core-burning process.
        #[arg(long)]
        no_load: bool,
        /// Also request SCHED_FIFO at this priority for the measured loops.
        #[arg(long)]
        fifo: Option<u32>,
    },
    /// Lockstep control ticks per second of the simulated G1, against raw `mj_step` on the same
    /// model and trajectory.
    Sim {
        /// Control ticks per measurement.
        #[arg(long, default_value_t = 2000)]
        ticks: u64,
        /// Graph file whose `sim` node parameters to use (model, dt, decimation).
        #[arg(long, default_value = "configs/g1_lockstep.toml")]
        graph: std::path::PathBuf,
        /// Both nodes' `rt.arrival_spin_us` in the second lockstep run.
        #[arg(long, default_value_t = 200)]
        arrival_spin_us: u32,
    },
    /// ONNX policy call and full lockstep tick (observation + policy + physics) of a graph's
    /// onnx-policy on its sim.
    Policy {
        #[arg(long, default_value = "configs/teacher-walk.toml")]
        graph: std::path::PathBuf,
        #[arg(long, default_value_t = 2000)]
        ticks: usize,
    },
    /// One DAJI-Act tick (observation + E_prop + 2 DDIM calls + post-processing) with the
    /// paper-size network, against the numpy reference on the same weights.
    Act {
        /// Model manifest (default: a seeded paper-size model written to a temp folder).
        #[arg(long)]
        model: Option<std::path::PathBuf>,
        #[arg(long, default_value = "configs/g1_lockstep.toml")]
        graph: std::path::PathBuf,
        #[arg(long, default_value_t = 5000)]
        ticks: usize,
        #[arg(long, default_value_t = 500)]
        reference_ticks: usize,
    },
    /// DAJI-Flow chunk latency (small and paper presets), text encoding and instruction-switch
    /// latency.
    Flow {
        #[arg(long, default_value_t = 50)]
        chunks: usize,
        #[arg(long, default_value_t = 5)]
        paper_chunks: usize,
    },
    /// IntentChunk between two processes over ROS 2 (ros2-client / RustDDS, loopback, reliable,
    /// CDR) against iceoryx2, in the same run. As root it runs in a private network namespace.
    Ros2 {
        #[arg(long, default_value_t = 5000)]
        samples: usize,
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
    },
    /// End to end on the realtime DAJI graph: instruction on ROS 2 /daji/instruction → first
    /// joint command from a latent of it, over many switches, against the same switches on
    /// iceoryx2. As root it runs in a private network namespace.
    E2e {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Switches measured per path (after 2 warm-up ones).
        #[arg(long, default_value_t = 50)]
        switches: usize,
        /// Seconds between switches (plus a jitter of up to one chunk, 0.3 s).
        #[arg(long, default_value_t = 1.5)]
        gap: f64,
    },
    /// DAJI-Act's compute time and state → command latency in the live main graph, with the
    /// graph's scheduling plan and without it, in one run. As root it runs in a private
    /// network namespace.
    Control {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Measured seconds per run.
        #[arg(long, default_value_t = 30)]
        seconds: u64,
    },
    /// What the Foxglove live view costs Act: state → command latency and command intervals
    /// with no client, a reading client and a client that stopped reading, in one launch. As
    /// root it runs in a private network namespace.
    Liveview {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Seconds per phase.
        #[arg(long, default_value_t = 20)]
        seconds: u64,
    },
    /// The realtime DAJI graph under faults while the robot walks: SIGKILL of the active
    /// DAJI-Act (hot standby), of DAJI-Flow, an instruction flood on ROS 2, and both Acts at
    /// once as the baseline. As root it runs in a private network namespace.
    Faults {
        #[arg(long, default_value = "configs/g1_daji.toml")]
        graph: std::path::PathBuf,
        /// Kills of the active Act (Flow: at most 3).
        #[arg(long, default_value_t = 10)]
        trials: usize,
        /// Instructions in the flood.
        #[arg(long, default_value_t = 2000)]
        flood: usize,
        /// Also write the figures as JSON.
        #[arg(long)]
        json: Option<std::path::PathBuf>,
    },
    /// Bag writer throughput (zstd, lz4, none) against plain file writes, and the recorder's
    /// CPU share while it records a running graph.
    Record {
        /// Ticks of synthetic 50 Hz graph traffic.
        #[arg(long, default_value_t = 15_000)]
        ticks: usize,
        /// Graph to launch and record for the CPU share (no ros2 node).
        #[arg(long, default_value = "configs/g1_act.toml")]
        graph: std::path::PathBuf,
        /// Seconds of recording for the CPU share (0: skip).
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
    },
    /// (internal) subscriber side of the transport benchmark.
    #[command(hide = true)]
    TransportSub {
        #[arg(long)]
        mode: String,
        #[arg(long)]
        graph: String,
        #[arg(long)]
        samples: usize,
        /// iceoryx2: poll at most this long for the sample that is due (0: sleep on the event).
        #[arg(long, default_value_t = 0)]
        arrival_spin_us: u32,
        /// Pin the subscriber to this CPU (the publisher pinned itself to another).
        #[arg(long)]
        cpu: Option<usize>,
    },
    /// (internal) burns one core until killed.
    #[command(hide = true)]
    Burn,
}

pub fn run(cmd: BenchCmd) -> ExitCode {
    daji_runtime::signal::install();
    let r = match cmd {
        BenchCmd::Transport {
            samples,
            rate_hz,
            arrival_spin_us,
        } => transport::run(samples, rate_hz, arrival_spin_us),
        BenchCmd::Executor {
            duration,
            rate_hz,
            no_load,
            fifo,
        } => executor::run(duration, rate_hz, no_load, fifo),
        BenchCmd::Sim {
            ticks,
            graph,
            arrival_spin_us,
        } => sim::run(ticks, &graph, arrival_spin_us),
        BenchCmd::Policy { graph, ticks } => policy::run(&graph, ticks),
        BenchCmd::Act {
            model,
            graph,
            ticks,
            reference_ticks,
        } => {
            // candle sizes its thread pool from this on first use: one thread, like the
            // native path and the reference.
            std::env::set_var("RAYON_NUM_THREADS", "1");
            act::run(model, &graph, ticks, reference_ticks)
        }
        BenchCmd::Flow {
            chunks,
            paper_chunks,
        } => {
            if std::env::var_os("RAYON_NUM_THREADS").is_none() {
                std::env::set_var("RAYON_NUM_THREADS", "1");
            }
            flow::run(chunks, paper_chunks)
        }
        BenchCmd::Ros2 { samples, rate_hz } => ros2::run(samples, rate_hz),
        BenchCmd::E2e {
            graph,
            switches,
            gap,
        } => e2e::run(&graph, switches, gap),
        BenchCmd::Control { graph, seconds } => control::run(&graph, seconds),
        BenchCmd::Liveview { graph, seconds } => liveview::run(&graph, seconds),
        BenchCmd::Faults {
            graph,
            trials,
            flood,
            json,
        } => faults::run(&graph, trials, flood, json),
        BenchCmd::Record {
            ticks,
            graph,
            seconds,
        } => record::run(ticks, &graph, seconds),
        BenchCmd::TransportSub {
            mode,
            graph,
            samples,
            arrival_spin_us,
            cpu,
        } => receiver::run(&mode, &graph, samples, arrival_spin_us, cpu),
        BenchCmd::Burn => executor::burn(),
    };
    match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji bench: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

//! `recorder`: writes a graph's iceoryx2 topics into a bag (MCAP, `ros2msg` + CDR, rosbag2
//! folder layout; see [`crate::bag`]). Also `daji record`, which runs the same code.
//!
//! - Chunks are written at least every `flush_s` (0.5 s): a `kill -9` loses at most that much.
//! - `/robot_description` (the URDF, once), `/joint_states`, and `/tf` (world → pelvis from the
//!   simulator's ground truth when it has it, and every URDF joint at the measured angles) go
//!   in as well, so Foxglove's 3D panel shows the robot moving.
//! - Per topic it counts messages and drops (gaps in the publishers' sequence numbers) and
//!   publishes, once a second, one status per topic on `diagnostics` (`NAME/TOPIC`: rate,
//!   messages, drops), besides its own.
//! - A write error (a full disk) stops the recording: the file is finished as far as possible,
//!   the error is reported in the status, and the node keeps running, so the graph does too.

use std::path::Path;
use std::time::Duration;

use daji_msgs::{NodeHealth, NodeStatus};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};

use crate::params::RecorderParams;
use crate::recorder::Recorder;
use daji_runtime::kind::NodeKind;

pub const RECORDER: NodeKind = NodeKind {
    name: "recorder",
    about: "records the graph's topics into an MCAP bag (ros2msg + CDR, rosbag2 layout)",
    check,
    run,
};

fn check(file: &Path, index: usize, params: &toml::Table) -> Result<(), ConfigError> {
    let p: RecorderParams = parse_params(file, index, params)?;
    let urdf = daji_runtime::kind::graph_dir(file).join(&p.urdf);
    let found = if p.urdf.is_empty() || urdf.is_file() {
        Ok(())
    } else {
        Err((
            "urdf".to_string(),
            format!(
                "{}: file not found (the robot's URDF for /robot_description and /tf; \"\" leaves them out)",
                urdf.display()
            ),
        ))
    };
    found
        .and_then(|()| p.check())
        .map_err(|(k, m)| ConfigError {
            file: file.to_path_buf(),
            key: format!("node[{index}].params.{k}"),
            position: None,
            message: m,
        })
}

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: RecorderParams = ctx.params()?;
    let base = daji_runtime::kind::graph_dir(&ctx.graph.file);
    // The graph's start time names the bag, so that a respawned recorder finds it.
    let dir = p.out_dir(base, ctx.graph.name(), ctx.graph_started_s);
    let (mut rec, sources) = Recorder::new(&ctx.transport, &p, dir, base, ctx.restarts > 0)?;
    log::info!(
        "recording {} topics into {}",
        p.topics.len(),
        rec.dir.display()
    );
    ctx.ready();
    let mut last_status = 0u64;
    let per_topic = ctx.transport.publisher::<NodeStatus>(topics::DIAGNOSTICS)?;
    let name = ctx.name().to_string();
    event_loop(&sources.listeners(), Duration::from_millis(100), |_| {
        let t0 = monotonic_ns();
        rec.poll(&sources);
        ctx.telemetry.record_compute(monotonic_ns() - t0);
        if t0.saturating_sub(last_status) >= 1_000_000_000 {
            last_status = t0;
            let health = if rec.failed.is_some() {
                NodeHealth::Error
            } else if rec.dropped() > 0 {
                NodeHealth::Warn
            } else {
                NodeHealth::Ok
            };
            let summary = if rec.failed.is_some() {
                rec.summary()
            } else {
                format!(
                    "recording: {} messages, {} dropped",
                    rec.messages(),
                    rec.dropped()
                )
            };
            ctx.telemetry.set_health(health, &summary);
            for st in rec.topic_statuses(&name) {
                let _ = per_topic.publish(&st);
            }
        }
        ctx.keep_running()
    })?;
    rec.finish(&sources)?;
    match &rec.failed {
        Some(e) => log::error!(
            "bag {} ended early ({e}): {} messages before that",
            rec.dir.display(),
            rec.messages()
        ),
        None => log::info!(
            "bag {} closed: {} messages, {} dropped",
            rec.dir.display(),
            rec.messages(),
            rec.dropped()
        ),
    }
    Ok(())
}

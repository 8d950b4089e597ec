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

use daji_msgs::{NodeHealth, NodeStatus};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Publisher};

use crate::params::RecorderParams;
use crate::recorder::Recorder;
use crate::sources::Sources;
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::wiring::Port;

pub const RECORDER: NodeKind = node_kind::<RecorderNode>(
    "recorder",
    "records the graph's topics into an MCAP bag (ros2msg + CDR, rosbag2 layout)",
);

pub struct RecorderNode {
    rec: Recorder,
    name: String,
    last_status: u64,
}

pub struct RecorderPorts {
    sources: Sources,
    per_topic: Publisher<NodeStatus>,
}

impl Node for RecorderNode {
    type Params = RecorderParams;
    type Ports = RecorderPorts;

    /// An observer: it records the topics its `params.topics` name, whoever writes them, and
    /// is nobody's producer.
    fn ports(_: &RecorderParams) -> Vec<Port> {
        Vec::new()
    }

    fn check(p: &RecorderParams, base: &Path) -> Result<(), ParamError> {
        daji_ros2::tf::check_urdf(&p.urdf, base)?;
        p.check().map_err(ParamError::from)
    }

    fn setup(p: RecorderParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, RecorderPorts)> {
        let base = daji_runtime::kind::graph_dir(&ctx.graph.file);
        // The graph's start time names the bag, so that a respawned recorder finds it.
        let dir = p.out_dir(base, ctx.graph.name(), ctx.graph_started_s);
        let (rec, sources) = Recorder::new(&ctx.transport, &p, dir, base, ctx.restarts > 0)?;
        log::info!(
            "recording {} topics into {}",
            p.topics.len(),
            rec.dir.display()
        );
        let per_topic = ctx.transport.publisher::<NodeStatus>(topics::DIAGNOSTICS)?;
        let node = RecorderNode {
            rec,
            name: ctx.name().to_string(),
            last_status: 0,
        };
        Ok((node, RecorderPorts { sources, per_topic }))
    }

    fn trigger<'p>(&self, ports: &'p RecorderPorts) -> Trigger<'p> {
        Trigger::on(ports.sources.inboxes())
    }

    fn step(&mut self, ports: &RecorderPorts, step: &mut Step) -> anyhow::Result<()> {
        let rec = &mut self.rec;
        rec.poll(&ports.sources);
        let now = monotonic_ns();
        if now.saturating_sub(self.last_status) >= 1_000_000_000 {
            self.last_status = now;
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
            step.telemetry.set_health(health, &summary);
            for st in rec.topic_statuses(&self.name) {
                let _ = ports.per_topic.publish(&st);
            }
        }
        Ok(())
    }

    /// Finishes the bag (the last chunk, metadata.yaml).
    fn stop(&mut self, ports: &RecorderPorts, _: &mut NodeContext) -> anyhow::Result<()> {
        let rec = &mut self.rec;
        rec.finish(&ports.sources)?;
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
}

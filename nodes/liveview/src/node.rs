//! The `liveview` node: a Foxglove WebSocket server fed from the graph's iceoryx2 topics as an
//! observer (it is nobody's producer), at background priority. Publishing never blocks: each
//! client has a bounded queue whose oldest messages go when it falls behind.

use std::net::IpAddr;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use daji_control::kinematics::JointFrames;
use daji_msgs::{
    ExecutedIntent, Instruction, InstructionStatus, JointCommand, NodeStatus, RobotState,
};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::node::NodeContext;
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::transport::{topics, Subscriber};
use daji_runtime::wiring::Port;
use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};

use crate::assets::{RobotFiles, PACKAGE};
use crate::channels::LiveChannels;
use crate::params::LiveViewParams;

pub const LIVEVIEW: NodeKind = node_kind::<LiveViewNode>(
    "liveview",
    "Foxglove WebSocket live view (127.0.0.1:8765): robot model and /tf, joints, base, instruction, intents, Act timing, node health",
);

/// Asks for the robot model to be sent again when a client subscribes to it (WebSocket
/// channels have no latching).
struct OnSubscribe(Arc<AtomicBool>);

impl ServerListener for OnSubscribe {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if channel.topic() == "/robot_description" {
            self.0.store(true, Ordering::Relaxed);
        }
    }
}

pub struct LiveViewPorts {
    states: Subscriber<RobotState>,
    commands: Subscriber<JointCommand>,
    executed: Subscriber<ExecutedIntent>,
    instructions: Subscriber<Instruction>,
    statuses: Subscriber<InstructionStatus>,
    diagnostics: Subscriber<NodeStatus>,
}

pub struct LiveViewNode {
    channels: LiveChannels,
    server: Option<WebSocketServerHandle>,
    /// Owns the channels (the server and the channels hold it weakly).
    _context: Arc<Context>,
    /// Keeps the server's threads alive.
    _runtime: tokio::runtime::Runtime,
    resend_description: Arc<AtomicBool>,
    last_nodes: u64,
}

impl Node for LiveViewNode {
    type Params = LiveViewParams;
    type Ports = LiveViewPorts;

    /// An observer, like the recorder: it shows whatever the graph publishes.
    fn ports(_: &LiveViewParams) -> Vec<Port> {
        Vec::new()
    }

    fn check(p: &LiveViewParams, base: &Path) -> Result<(), ParamError> {
        let urdf = base.join(&p.urdf);
        if !urdf.is_file() {
            return Err(ParamError::new(
                "urdf",
                format!(
                    "{}: file not found (the robot model the live view serves)",
                    urdf.display()
                ),
            ));
        }
        p.check().map_err(ParamError::from)
    }

    fn setup(p: LiveViewParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, LiveViewPorts)> {
        let base = daji_runtime::kind::graph_dir(&ctx.graph.file);
        let urdf_path = base.join(&p.urdf);
        let text = std::fs::read_to_string(&urdf_path)
            .map_err(|e| anyhow::anyhow!("urdf {}: {e}", urdf_path.display()))?;
        let frames = JointFrames::from_urdf(&text)
            .map_err(|e| anyhow::anyhow!("urdf {}: {e}", urdf_path.display()))?;
        let urdf = daji_msgs::assets::urdf_with_mesh_base(&text, PACKAGE);
        let files = RobotFiles::beside(&urdf_path)?;

        let fox = Context::new();
        let channels = LiveChannels::new(&fox, urdf, frames, p.latent_dims)?;
        // Its own small runtime: one worker thread serves every client.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("liveview-ws")
            .enable_all()
            .build()?;
        let resend = Arc::new(AtomicBool::new(false));
        let server = WebSocketServer::new()
            .name(format!("daji {}", ctx.graph.name()))
            .bind(p.address.clone(), p.port)
            .context(&fox)
            .tokio_runtime(runtime.handle())
            .capabilities([Capability::Assets])
            .message_backlog_size(p.backlog)
            .listener(Arc::new(OnSubscribe(resend.clone())))
            .fetch_asset_handler_blocking_fn(move |_client, uri: String| files.fetch(&uri))
            .start_blocking()
            .map_err(|e| anyhow::anyhow!("live view on {}:{}: {e}", p.address, p.port))?;
        let shown = match p.address.parse::<IpAddr>() {
            Ok(a) if a.is_loopback() => "this machine only",
            _ => "other machines may connect",
        };
        log::info!(
            "live view on ws://{}:{} ({shown}): Foxglove → Open connection → Foxglove WebSocket",
            p.address,
            server.port()
        );
        let ports = LiveViewPorts {
            states: ctx.transport.observer(topics::ROBOT_STATE)?,
            commands: ctx.transport.observer(topics::JOINT_COMMAND)?,
            executed: ctx.transport.observer(topics::EXECUTED_INTENT)?,
            instructions: ctx.transport.observer(topics::INSTRUCTION)?,
            statuses: ctx.transport.observer(topics::INSTRUCTION_STATUS)?,
            diagnostics: ctx.transport.observer(topics::DIAGNOSTICS)?,
        };
        Ok((
            Self {
                channels,
                server: Some(server),
                _context: fox,
                _runtime: runtime,
                resend_description: resend,
                last_nodes: 0,
            },
            ports,
        ))
    }

    fn trigger<'p>(&self, ports: &'p LiveViewPorts) -> Trigger<'p> {
        Trigger::Ports {
            inputs: vec![
                &ports.states,
                &ports.commands,
                &ports.executed,
                &ports.instructions,
                &ports.statuses,
                &ports.diagnostics,
            ],
            idle: Duration::from_millis(250),
            stale_after: None,
        }
    }

    fn step(&mut self, ports: &LiveViewPorts, step: &mut Step) -> anyhow::Result<()> {
        let c = &mut self.channels;
        if self.resend_description.swap(false, Ordering::Relaxed) {
            c.send_description();
        }
        while let Ok(Some(s)) = ports.states.receive() {
            c.state(&s);
        }
        while let Ok(Some(m)) = ports.commands.receive() {
            c.command(&m);
        }
        while let Ok(Some(e)) = ports.executed.receive() {
            c.executed(&e);
        }
        while let Ok(Some(i)) = ports.instructions.receive() {
            c.instruction(&i);
        }
        while let Ok(Some(st)) = ports.statuses.receive() {
            c.instruction_status(&st);
        }
        while let Ok(Some(s)) = ports.diagnostics.receive() {
            c.status(&s);
        }
        let now = monotonic_ns();
        if now.saturating_sub(self.last_nodes) >= 1_000_000_000 {
            self.last_nodes = now;
            c.send_nodes();
            let clients = self.server.as_ref().map_or(0, |s| s.client_count());
            step.telemetry.set_health(
                daji_msgs::NodeHealth::Ok,
                &format!("{clients} client(s) connected"),
            );
        }
        Ok(())
    }

    fn stop(&mut self, _ports: &LiveViewPorts, _: &mut NodeContext) -> anyhow::Result<()> {
        if let Some(s) = self.server.take() {
            s.stop().wait_blocking();
        }
        Ok(())
    }
}

//! What the single Act node and the hot-standby pair share: their ports, draining e-stop and
//! chunks into the controller, and the health a tick reports.

use daji_msgs::{EStop, ExecutedIntent, IntentChunk, JointCommand, NodeHealth, RobotState};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Publisher, Subscriber};
use daji_runtime::wiring::{Direction, Port};

use super::controller::ActController;
use crate::intent::IntentSource;

/// The ports of an Act node.
pub struct ActPorts {
    pub states: Subscriber<RobotState>,
    pub chunks: Subscriber<IntentChunk>,
    pub estop: Subscriber<EStop>,
    pub commands: Publisher<JointCommand>,
    pub executed: Publisher<ExecutedIntent>,
    /// A hot-standby member: the command topic, to see the peer's commands.
    pub peers: Option<Subscriber<JointCommand>>,
}

impl ActPorts {
    /// The e-stop comes from outside the graph too (`daji send estop`, ROS 2 `/daji/estop`);
    /// the members of a hot-standby pair both write the command and executed-intent topics.
    pub fn declared(hot_standby: bool) -> Vec<Port> {
        let out = |p: Port| if hot_standby { p.shared() } else { p };
        vec![
            Port::input::<RobotState>("state", topics::ROBOT_STATE),
            Port::input::<IntentChunk>("chunks", topics::INTENT_CHUNK),
            Port::input::<EStop>("estop", topics::ESTOP).external(),
            out(Port::output::<JointCommand>(
                "command",
                topics::JOINT_COMMAND,
            )),
            out(Port::output::<ExecutedIntent>(
                "executed",
                topics::EXECUTED_INTENT,
            )),
        ]
    }

    /// A pair member also reads its own command topic, to see the peer's commands.
    pub fn open(ctx: &mut NodeContext, hot_standby: bool) -> anyhow::Result<Self> {
        let states = ctx.input("state")?;
        let chunks = ctx.input("chunks")?;
        let estop = ctx.input("estop")?;
        let commands = ctx.output("command")?;
        let executed = ctx.output("executed")?;
        let peers = match (hot_standby, ctx.port("command", Direction::Out)) {
            (true, Some(p)) => Some(ctx.transport.subscriber(&p.topic)?),
            _ => None,
        };
        Ok(Self {
            states,
            chunks,
            estop,
            commands,
            executed,
            peers,
        })
    }
}

/// Takes the inputs other than states: e-stop first, then chunks. True when the e-stop was
/// engaged now.
pub fn drain_inputs(
    ctl: &mut ActController,
    estop: &Subscriber<EStop>,
    chunks: &Subscriber<IntentChunk>,
) -> bool {
    let mut engaged_now = false;
    while let Ok(Some(e)) = estop.receive() {
        if e.engaged != 0 && !ctl.estopped() {
            log::error!(
                "E-STOP engaged (source {}): e-stop commands until restart",
                e.source
            );
            ctl.engage_estop();
            engaged_now = true;
        }
    }
    loop {
        match chunks.receive() {
            Ok(Some(c)) => {
                if let Err(e) = ctl.push_chunk(&c) {
                    log::error!("{e}");
                }
            }
            Ok(None) => break,
            Err(e) => log::warn!("intent chunk: {e}"),
        }
    }
    engaged_now
}

/// The node's health after a tick whose latent came from `source`.
pub fn tick_health(ctl: &ActController, source: IntentSource) -> (NodeHealth, &'static str) {
    match source {
        _ if ctl.estopped() => (NodeHealth::Error, "E-STOP"),
        IntentSource::Chunk => (NodeHealth::Ok, "executing intents"),
        IntentSource::Held => (NodeHealth::Warn, "intent late: holding the last latent"),
        IntentSource::None => (NodeHealth::Warn, "no intent: standing"),
        IntentSource::Stop => (NodeHealth::Warn, "no intent: stopping (the learned stop)"),
        IntentSource::Waiting => (NodeHealth::Ok, "waiting for intent"),
    }
}

pub fn log_stop(ctl: &ActController) {
    log::info!(
        "stopped: {} chunks refused, {} non-finite network outputs, {} safety interventions",
        ctl.rejected_chunks,
        ctl.bad_outputs,
        ctl.safety.interventions
    );
}

//! What the single Act node and the hot-standby pair share: their ports, draining e-stop and
//! chunks into the controller, and the health a tick reports.

use daji_msgs::{EStop, ExecutedIntent, IntentChunk, JointCommand, NodeHealth, RobotState};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Publisher, Subscriber, TransportError};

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
    pub fn open(ctx: &mut NodeContext, hot_standby: bool) -> Result<Self, TransportError> {
        let t = &ctx.transport;
        Ok(Self {
            states: t.subscriber(topics::ROBOT_STATE)?,
            chunks: t.subscriber(topics::INTENT_CHUNK)?,
            estop: t.subscriber(topics::ESTOP)?,
            commands: t.publisher(topics::JOINT_COMMAND)?,
            executed: t.publisher(topics::EXECUTED_INTENT)?,
            peers: match hot_standby {
                true => Some(t.subscriber(topics::JOINT_COMMAND)?),
                false => None,
            },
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

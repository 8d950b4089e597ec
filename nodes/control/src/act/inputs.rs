//! What the single Act node and the hot-standby pair share in their loops: draining e-stop and
//! chunks into the controller, and the health a tick reports.

use daji_msgs::{EStop, IntentChunk, NodeHealth};
use daji_runtime::transport::Subscriber;

use super::controller::ActController;
use crate::intent::IntentSource;

/// Takes the inputs other than states: e-stop first, then chunks. True when the e-stop was
/// engaged now.
pub(super) fn drain_inputs(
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
pub(super) fn tick_health(ctl: &ActController, source: IntentSource) -> (NodeHealth, &'static str) {
    match source {
        _ if ctl.estopped() => (NodeHealth::Error, "E-STOP"),
        IntentSource::Chunk => (NodeHealth::Ok, "executing intents"),
        IntentSource::Held => (NodeHealth::Warn, "intent late: holding the last latent"),
        IntentSource::None => (NodeHealth::Warn, "no intent: standing"),
        IntentSource::Stop => (NodeHealth::Warn, "no intent: stopping (the learned stop)"),
        IntentSource::Waiting => (NodeHealth::Ok, "waiting for intent"),
    }
}

pub(super) fn log_stop(ctl: &ActController) {
    log::info!(
        "stopped: {} chunks refused, {} non-finite network outputs, {} safety interventions",
        ctl.rejected_chunks,
        ctl.bad_outputs,
        ctl.safety.interventions
    );
}

//! The bridge's inbound thread: serves the DDS subscriptions (instructions, e-stop, cmd_vel,
//! intents, executed intents, `/lowstate`) and republishes each valid message on iceoryx2.

use std::collections::BTreeMap;
use std::rc::Rc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::Duration;

use daji_msgs::ros::{BoolMsg, ExecutedIntentMsg, IntentChunkMsg, StringMsg, Twist};
use daji_msgs::unitree::LowState;
use daji_msgs::{EStop, ExecutedIntent, Instruction, IntentChunk, RobotState, VelocityCommand};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::transport::Transport;
use futures::StreamExt;

use crate::counters::{wall_ns, Counters};
use crate::hardware::StateIn;
use crate::params::Ros2Topics;

/// The DDS subscriptions the inbound thread serves.
pub(crate) struct Inbound {
    pub(crate) instruction: Option<ros2_client::Subscription<StringMsg>>,
    pub(crate) estop: Option<ros2_client::Subscription<BoolMsg>>,
    pub(crate) cmd_vel: Option<ros2_client::Subscription<Twist>>,
    pub(crate) intent: Option<ros2_client::Subscription<IntentChunkMsg>>,
    pub(crate) executed: Option<ros2_client::Subscription<ExecutedIntentMsg>>,
    pub(crate) lowstate: Option<ros2_client::Subscription<LowState>>,
    pub(crate) topics: Ros2Topics,
}

/// Serves one subscription: each decoded message goes to `handle`, which returns why it was
/// refused; decode errors and refusals are counted and logged, and the loop goes on.
async fn serve<M: 'static + serde::de::DeserializeOwned>(
    sub: Option<ros2_client::Subscription<M>>,
    topic: String,
    counters: &Counters,
    mut handle: impl FnMut(M) -> Result<(), String>,
) {
    let Some(sub) = sub else {
        return std::future::pending().await;
    };
    let stream = sub.async_stream();
    futures::pin_mut!(stream);
    while let Some(r) = stream.next().await {
        counters.received.fetch_add(1, Ordering::Relaxed);
        match r {
            Ok((m, _info)) => {
                if let Err(why) = handle(m) {
                    counters.drop_msg(&topic, &why);
                }
            }
            Err(e) => counters.drop_msg(&topic, &format!("does not decode: {e:?}")),
        }
    }
}

/// The iceoryx2 topics the inbound thread writes.
pub(crate) struct InboundTopics {
    pub(crate) instruction: String,
    pub(crate) estop: String,
    pub(crate) velocity: String,
    pub(crate) chunks: String,
    pub(crate) executed: String,
    pub(crate) state: String,
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn run_inbound(
    graph: &str,
    name: &str,
    topics: &InboundTopics,
    subs: Inbound,
    spinner: ros2_client::Spinner,
    stats: Arc<BTreeMap<&'static str, Counters>>,
    mode_machine: Arc<AtomicU8>,
    started: std::sync::mpsc::Sender<anyhow::Result<()>>,
) {
    let setup = || -> anyhow::Result<_> {
        let t = Transport::new(graph, name)?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()?;
        Ok((t, rt))
    };
    let (t, rt) = match setup() {
        Ok(x) => x,
        Err(e) => {
            let _ = started.send(Err(e));
            return;
        }
    };
    let ports = (|| -> anyhow::Result<_> {
        Ok((
            t.publisher::<Instruction>(&topics.instruction)?,
            t.publisher::<EStop>(&topics.estop)?,
            t.publisher::<VelocityCommand>(&topics.velocity)?,
            t.publisher::<IntentChunk>(&topics.chunks)?,
            t.publisher::<ExecutedIntent>(&topics.executed)?,
            subs.lowstate
                .is_some()
                .then(|| t.publisher::<RobotState>(&topics.state))
                .transpose()?,
        ))
    })();
    let (p_instr, p_estop, p_vel, p_chunk, p_exec, p_state) = match ports {
        Ok(x) => x,
        Err(e) => {
            let _ = started.send(Err(e));
            return;
        }
    };
    let _ = started.send(Ok(()));
    let Inbound {
        instruction,
        estop,
        cmd_vel,
        intent,
        executed,
        lowstate,
        topics: tn,
    } = subs;
    let seq = Rc::new(std::cell::Cell::new(0u64));
    let next = {
        let seq = seq.clone();
        move || {
            seq.set(seq.get() + 1);
            seq.get()
        }
    };
    let iox = |r: Result<u64, daji_runtime::transport::TransportError>| {
        r.map(|_| ()).map_err(|e| format!("iceoryx2: {e}"))
    };
    let mut state_in = StateIn::new();
    let local = tokio::task::LocalSet::new();
    local.block_on(&rt, async {
        let mut instr_log = daji_runtime::logging::RateLimited::new(Duration::from_secs(1));
        let instr = serve(
            instruction,
            tn.instruction.clone(),
            &stats["instruction"],
            |m| {
                // Each message is a new instruction (id = arrival time); Flow applies its rule.
                let now = wall_ns();
                let i = Instruction::from_ros(&m, now, next(), now).map_err(|e| {
                    let shown: String = m.data.chars().take(40).collect();
                    format!("instruction refused ({e}): {shown:?}…")
                })?;
                // At most one line a second: a sender in a loop must not flood the log.
                if let Some(held) = instr_log.allow(monotonic_ns()) {
                    match held {
                        0 => log::info!("instruction {:?}", i.text().unwrap_or_default()),
                        n => log::info!(
                            "instruction {:?} ({n} more since the last line)",
                            i.text().unwrap_or_default()
                        ),
                    }
                }
                iox(p_instr.publish(&i))
            },
        );
        let stop = serve(estop, tn.estop.clone(), &stats["estop"], |m| {
            if !m.data {
                return Err("false: the e-stop stays latched until the graph restarts".into());
            }
            log::error!("E-STOP from ROS 2");
            iox(p_estop.publish_with(|e| {
                e.header = daji_msgs::Header::new::<EStop>(next(), monotonic_ns());
                e.engaged = 1;
            }))
        });
        let vel = serve(cmd_vel, tn.cmd_vel.clone(), &stats["cmd_vel"], |m| {
            let mut v = VelocityCommand::from_ros(&m);
            if !v.is_finite() {
                return Err("non-finite velocity".into());
            }
            v.header = daji_msgs::Header::new::<VelocityCommand>(next(), monotonic_ns());
            iox(p_vel.publish(&v))
        });
        let chunk = serve(intent, tn.intent.clone(), &stats["intent"], |m| {
            let c = IntentChunk::from_ros(&m).map_err(|e| e.to_string())?;
            if !c.is_finite() {
                return Err(format!("chunk {} holds a non-finite latent", c.chunk_index));
            }
            iox(p_chunk.publish(&c))
        });
        let exec = serve(
            executed,
            tn.executed_intent.clone(),
            &stats["executed_intent"],
            |m| {
                let e = ExecutedIntent::from_ros(&m).map_err(|e| e.to_string())?;
                iox(p_exec.publish(&e))
            },
        );
        let low = serve(lowstate, tn.lowstate.clone(), &stats["lowstate"], |m| {
            let now = monotonic_ns();
            let mut st = state_in.convert(&m, now)?;
            mode_machine.store(m.mode_machine, Ordering::Relaxed);
            st.header = daji_msgs::Header::new::<RobotState>(st.tick, now);
            match &p_state {
                Some(p) => iox(p.publish(&st)),
                None => Ok(()),
            }
        });
        // The spinner ends when the outbound thread drops the ROS 2 node (at shutdown).
        tokio::select! {
            _ = spinner.spin() => {}
            _ = instr => {}
            _ = stop => {}
            _ = vel => {}
            _ = chunk => {}
            _ = exec => {}
            _ = low => {}
        }
    });
}

//! Typed publish/subscribe between daji processes over iceoryx2 shared memory.
//!
//! Every topic is two iceoryx2 services of the same name: a publish-subscribe service that
//! carries the message and an event service whose notification wakes subscribers. A subscriber
//! sleeps on its listener's socket (`ppoll` over every input, see [`event_loop`]) or
//! is polled by a periodic task; on the control path it may poll for a message that is due
//! within a bounded window ([`event_loop_spinning`], [`ArrivalSpin`]), never on an idle topic.
//!
//! All services of a graph share the iceoryx2 file prefix `daji_<graph>_`, so one graph's shared
//! memory can be found, and cleaned after a crash, without touching another's.
//!
//! ```no_run
//! use daji_msgs::{IntentChunk, Message};
//! use daji_runtime::transport::{Transport, topics};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let t = Transport::new("demo", "talker")?;
//! let publisher = t.publisher::<IntentChunk>(topics::INTENT_CHUNK)?;
//! publisher.publish_with(|chunk| chunk.chunk_index = 1)?;
//! let sub = t.subscriber::<IntentChunk>(topics::INTENT_CHUNK)?;
//! if let Some(chunk) = sub.receive()? {
//!     println!("chunk {}", chunk.chunk_index);
//! }
//! # Ok(()) }
//! ```

use std::cell::Cell;
use std::ops::Deref;
use std::time::Duration;

use daji_msgs::{FormatMismatch, Message};
use iceoryx2::config::Config;
use iceoryx2::node::NodeState;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};

use crate::arrival::ArrivalSpin;
use crate::clock::monotonic_ns;

type Svc = ipc::Service;

/// Which publisher sent a sample: unique across the machine and ordered, so two peers on one
/// topic agree which of them ranks first (the hot-standby pair does).
pub type PublisherId = iceoryx2::identifiers::UniquePublisherId;

/// Topic names shared by all nodes.
pub mod topics {
    pub const ROBOT_STATE: &str = "robot_state";
    pub const JOINT_COMMAND: &str = "joint_command";
    pub const INTENT_CHUNK: &str = "intent_chunk";
    pub const EXECUTED_INTENT: &str = "executed_intent";
    pub const INSTRUCTION: &str = "instruction";
    pub const DIAGNOSTICS: &str = "diagnostics";
    pub const VELOCITY_COMMAND: &str = "velocity_command";
    pub const ESTOP: &str = "estop";
    pub const INSTRUCTION_STATUS: &str = "instruction_status";
}

/// Ports per service: enough for every node of a graph plus tools (`daji status`, recorder).
const MAX_PUBLISHERS: usize = 16;
const MAX_SUBSCRIBERS: usize = 16;
const MAX_NODES: usize = 48;
/// Queue of an [`Transport::observer`]: a recorder or a tool that must see every sample of a
/// keep-last topic rides out 32 periods (0.64 s of 50 Hz states) without being scheduled.
pub const OBSERVER_DEPTH: usize = 32;

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("graph name '{0}' is invalid: use 1-32 characters of a-z, A-Z, 0-9, '_' or '-'")]
    InvalidGraphName(String),
    #[error("node name '{0}' is invalid: use 1-48 characters of a-z, A-Z, 0-9, '_', '-' or '.'")]
    InvalidNodeName(String),
    #[error("topic '{0}' is not a valid service name")]
    InvalidTopic(String),
    #[error(
        "topic '{topic}': message layouts differ, refusing to connect. This build sends/receives \
         '{ours}' ({our_size} bytes, align {our_align}); the graph already has '{theirs}'. \
         Rebuild every node of the graph from the same daji version."
    )]
    IncompatibleLayout {
        topic: String,
        ours: &'static str,
        our_size: usize,
        our_align: usize,
        theirs: String,
    },
    #[error("topic '{topic}': received a message of another layout: {source}")]
    Format {
        topic: String,
        #[source]
        source: FormatMismatch,
    },
    #[error("iceoryx2 {what} for topic '{topic}' failed: {detail}")]
    Iceoryx {
        what: &'static str,
        topic: String,
        detail: String,
    },
}

fn iox_err(what: &'static str, topic: &str, e: impl std::fmt::Debug) -> TransportError {
    TransportError::Iceoryx {
        what,
        topic: topic.to_string(),
        detail: format!("{e:?}"),
    }
}

fn valid_name(s: &str, max: usize, extra: &[char]) -> bool {
    !s.is_empty()
        && s.len() <= max
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || extra.contains(&c))
}

/// The iceoryx2 configuration of graph `graph`: its own file prefix, no iceoryx2 signal
/// handling (daji's [`crate::signal`] owns SIGINT/SIGTERM).
pub fn graph_config(graph: &str) -> Result<Config, TransportError> {
    if !valid_name(graph, 32, &[]) {
        return Err(TransportError::InvalidGraphName(graph.to_string()));
    }
    let mut config = Config::default();
    config.global.prefix = FileName::new(graph_prefix(graph).as_bytes())
        .map_err(|_| TransportError::InvalidGraphName(graph.to_string()))?;
    Ok(config)
}

/// The prefix of every shared-memory and service file the graph creates.
pub fn graph_prefix(graph: &str) -> String {
    format!("daji_{graph}_")
}

/// Removes the iceoryx2 resources (shared memory, service and node files) left by dead processes
/// of `graph`. Returns how many dead nodes were cleaned.
pub fn cleanup_stale(graph: &str) -> Result<usize, TransportError> {
    let config = graph_config(graph)?;
    let mut cleaned = 0;
    let mut failures = Vec::new();
    Node::<Svc>::list(&config, |state| {
        if let NodeState::Dead(view) = state {
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => failures.push(format!("{e:?}")),
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| iox_err("listing nodes", "*", e))?;
    if !failures.is_empty() {
        log::warn!(
            "graph '{graph}': could not clean all dead nodes: {}",
            failures.join(", ")
        );
    }
    Ok(cleaned)
}

/// Removes what a graph leaves in shared memory when all its processes have stopped: stale
/// resources of dead nodes and iceoryx2's per-prefix node-counter segment. Does nothing to the
/// counter segment while any node of the graph is alive. Returns the dead nodes cleaned.
pub fn remove_graph_files(graph: &str) -> Result<usize, TransportError> {
    let cleaned = cleanup_stale(graph)?;
    let config = graph_config(graph)?;
    let mut alive = 0;
    Node::<Svc>::list(&config, |state| {
        if !matches!(state, NodeState::Dead(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| iox_err("listing nodes", "*", e))?;
    if alive == 0 {
        // SAFETY: no process of this graph's iceoryx2 domain (prefix) is alive.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Svc>(&config) }
            .map_err(|e| iox_err("removing the node-counter segment", "*", e))?;
    }
    Ok(cleaned)
}

/// One process's connection to the graph's iceoryx2 topics.
pub struct Transport {
    node: Node<Svc>,
    graph: String,
    config: Config,
}

impl Transport {
    /// Joins graph `graph` as node `name`.
    pub fn new(graph: &str, name: &str) -> Result<Self, TransportError> {
        let config = graph_config(graph)?;
        if !valid_name(name, 48, &['.']) {
            return Err(TransportError::InvalidNodeName(name.to_string()));
        }
        let node_name =
            NodeName::new(name).map_err(|_| TransportError::InvalidNodeName(name.to_string()))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| iox_err("node creation", "*", e))?;
        Ok(Self {
            node,
            graph: graph.to_string(),
            config,
        })
    }

    pub fn graph(&self) -> &str {
        &self.graph
    }

    /// Whether some process of the graph has opened `topic` (its publish-subscribe service).
    pub fn topic_exists(&self, topic: &str) -> Result<bool, TransportError> {
        Svc::does_exist(
            &Self::service_name(topic)?,
            &self.config,
            MessagingPattern::PublishSubscribe,
        )
        .map_err(|e| iox_err("looking up", topic, e))
    }

    fn service_name(topic: &str) -> Result<ServiceName, TransportError> {
        ServiceName::new(&format!("daji/{topic}"))
            .map_err(|_| TransportError::InvalidTopic(topic.to_string()))
    }

    fn pubsub<T: Message>(
        &self,
        topic: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>,
        TransportError,
    > {
        let name = Self::service_name(topic)?;
        let result = self
            .node
            .service_builder(&name)
            .publish_subscribe::<T>()
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .subscriber_max_buffer_size(queue_depth::<T>().max(OBSERVER_DEPTH))
            .history_size(T::HISTORY)
            .enable_safe_overflow(true)
            .open_or_create();
        match result {
            Ok(f) => Ok(f),
            Err(PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                PublishSubscribeOpenError::IncompatibleTypes,
            )) => Err(self.layout_error::<T>(topic, &name)),
            Err(e) => Err(iox_err("opening the publish-subscribe service", topic, e)),
        }
    }

    /// Describes the existing service's payload type for an `IncompatibleTypes` refusal.
    fn layout_error<T: Message>(&self, topic: &str, name: &ServiceName) -> TransportError {
        let theirs = match Svc::details(name, &self.config, MessagingPattern::PublishSubscribe) {
            Ok(Some(d)) => {
                let p = &d
                    .static_details
                    .publish_subscribe()
                    .message_type_details()
                    .payload;
                format!(
                    "{} ({} bytes, align {})",
                    {
                        use iceoryx2_bb_container::string::String as _;
                        String::from_utf8_lossy(p.type_name().as_bytes()).into_owned()
                    },
                    p.size(),
                    p.alignment()
                )
            }
            _ => "a different message type".to_string(),
        };
        TransportError::IncompatibleLayout {
            topic: topic.to_string(),
            ours: T::TYPE_NAME,
            our_size: std::mem::size_of::<T>(),
            our_align: std::mem::align_of::<T>(),
            theirs,
        }
    }

    fn event(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, TransportError> {
        self.node
            .service_builder(&Self::service_name(topic)?)
            .event()
            .max_notifiers(MAX_PUBLISHERS)
            .max_listeners(MAX_SUBSCRIBERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
            .map_err(|e| iox_err("opening the event service", topic, e))
    }

    /// A publisher of `T` on `topic`.
    pub fn publisher<T: Message>(&self, topic: &str) -> Result<Publisher<T>, TransportError> {
        let port = self
            .pubsub::<T>(topic)?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| iox_err("creating a publisher", topic, e))?;
        let notifier = self
            .event(topic)?
            .notifier_builder()
            .create()
            .map_err(|e| iox_err("creating a notifier", topic, e))?;
        Ok(Publisher {
            port,
            notifier,
            topic: topic.to_string(),
            seq: Cell::new(0),
        })
    }

    /// A subscriber of `T` on `topic` that keeps the type's last [`Message::QUEUE_DEPTH`]
    /// samples: a controller wants the newest state, not a backlog.
    pub fn subscriber<T: Message>(&self, topic: &str) -> Result<Subscriber<T>, TransportError> {
        self.subscriber_with_depth(topic, queue_depth::<T>())
    }

    /// A subscriber of `T` on `topic` with an [`OBSERVER_DEPTH`] queue, for recorders and tools
    /// that must see every sample even when the machine is loaded.
    pub fn observer<T: Message>(&self, topic: &str) -> Result<Subscriber<T>, TransportError> {
        self.subscriber_with_depth(topic, queue_depth::<T>().max(OBSERVER_DEPTH))
    }

    fn subscriber_with_depth<T: Message>(
        &self,
        topic: &str,
        depth: usize,
    ) -> Result<Subscriber<T>, TransportError> {
        let port = self
            .pubsub::<T>(topic)?
            .subscriber_builder()
            .buffer_size(depth)
            .create()
            .map_err(|e| iox_err("creating a subscriber", topic, e))?;
        let listener = self
            .event(topic)?
            .listener_builder()
            .create()
            .map_err(|e| iox_err("creating a listener", topic, e))?;
        Ok(Subscriber {
            port,
            listener,
            topic: topic.to_string(),
        })
    }
}

/// A subscriber's default queue: the type's depth, and at least its history.
fn queue_depth<T: Message>() -> usize {
    T::QUEUE_DEPTH.max(T::HISTORY).max(1)
}

/// Sends `T` on one topic and wakes its subscribers.
pub struct Publisher<T: Message> {
    port: IoxPublisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
    topic: String,
    seq: Cell<u64>,
}

impl<T: Message> Publisher<T> {
    /// Builds the message in place in shared memory (no copy): `fill` gets a zeroed message
    /// with its header set (format, seq, stamp = now), then it is sent and subscribers woken.
    pub fn publish_with(&self, fill: impl FnOnce(&mut T)) -> Result<u64, TransportError> {
        let mut sample = self
            .port
            .loan_uninit()
            .map_err(|e| iox_err("loaning a sample", &self.topic, e))?;
        let seq = self.seq.get();
        // SAFETY: `Message` types are plain old data for which all-zero bytes are valid.
        let mut sample = unsafe {
            std::ptr::write_bytes(sample.payload_mut().as_mut_ptr(), 0, 1);
            sample.assume_init()
        };
        let msg = sample.payload_mut();
        *msg.header_mut() = daji_msgs::Header::new::<T>(seq, daji_msgs::now_ns());
        fill(msg);
        sample
            .send()
            .map_err(|e| iox_err("sending", &self.topic, e))?;
        self.notifier
            .notify()
            .map_err(|e| iox_err("notifying", &self.topic, e))?;
        self.seq.set(seq + 1);
        Ok(seq)
    }

    /// Sends a copy of `msg` with this publisher's format and seq; the stamp is kept when set
    /// (replayed or sim-timed messages keep their times), else it is now.
    pub fn publish(&self, msg: &T) -> Result<u64, TransportError> {
        self.publish_with(|m| {
            let fresh = *m.header();
            *m = *msg;
            let stamp_ns = match msg.header().stamp_ns {
                0 => fresh.stamp_ns,
                s => s,
            };
            *m.header_mut() = daji_msgs::Header { stamp_ns, ..fresh };
        })
    }

    /// Connects subscribers that joined since the last send and hands them the history. Sending
    /// does this too; a publisher that sends rarely (instructions) calls it periodically.
    pub fn update_connections(&self) -> Result<(), TransportError> {
        self.port
            .update_connections()
            .map_err(|e| iox_err("updating connections", &self.topic, e))
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn id(&self) -> PublisherId {
        self.port.id()
    }
}

/// A received message, read in place from shared memory.
pub struct Received<T: Message>(Sample<Svc, T, ()>);

impl<T: Message> Received<T> {
    /// The publisher that sent it.
    pub fn publisher(&self) -> PublisherId {
        self.0.origin()
    }
}

impl<T: Message> Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.0.payload()
    }
}

/// Receives `T` from one topic.
pub struct Subscriber<T: Message> {
    port: IoxSubscriber<Svc, T, ()>,
    listener: Listener<Svc>,
    topic: String,
}

impl<T: Message> Subscriber<T> {
    /// The next queued message, or `None`. A message of another layout is an error (and is
    /// consumed, so the next call gets the following one).
    pub fn receive(&self) -> Result<Option<Received<T>>, TransportError> {
        match self.port.receive() {
            Ok(Some(s)) => {
                s.payload()
                    .header()
                    .check::<T>()
                    .map_err(|source| TransportError::Format {
                        topic: self.topic.clone(),
                        source,
                    })?;
                Ok(Some(Received(s)))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(iox_err("receiving", &self.topic, e)),
        }
    }

    /// Drains the queue and returns a copy of the newest message (what a control loop wants).
    pub fn latest(&self) -> Result<Option<T>, TransportError> {
        let mut last = None;
        while let Some(m) = self.receive()? {
            last = Some(*m);
        }
        Ok(last)
    }

    /// Whether a message is queued (without taking it).
    pub fn pending(&self) -> bool {
        self.port.has_samples().unwrap_or(false)
    }

    /// Consumes pending wake-up notifications (call after waking, before receiving).
    pub fn clear_wakeups(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// Sleeps until a publisher notifies or `timeout` passes; true when notified.
    pub fn wait(&self, timeout: Duration) -> bool {
        matches!(self.listener.timed_wait(|_| {}, timeout), Ok(n) if n > 0)
    }

    pub fn topic(&self) -> &str {
        &self.topic
    }
}

/// What an event loop waits on: a listener to sleep on, and a look at the queue behind it. The
/// look lets a loop that polls for a due message see it in shared memory as soon as it is
/// sent, before the notification that follows it.
pub trait Inbox {
    fn listener(&self) -> &Listener<Svc>;
    /// Whether a message is queued (without taking it).
    fn pending(&self) -> bool;
}

impl<T: Message> Inbox for Subscriber<T> {
    fn listener(&self) -> &Listener<Svc> {
        &self.listener
    }
    fn pending(&self) -> bool {
        Subscriber::pending(self)
    }
}

/// Runs an event loop: sleeps on the listeners of `inputs` and calls `on_wake`
/// with a bit mask of the inputs that fired (bit i = `inputs[i]`; their notifications are
/// consumed), or with 0 when `timeout` passed without an event. Returns when `on_wake` says
/// `Break`.
pub fn event_loop(
    inputs: &[&dyn Inbox],
    timeout: Duration,
    mut on_wake: impl FnMut(u64) -> std::ops::ControlFlow<()>,
) -> Result<(), TransportError> {
    event_loop_until(inputs, timeout, |mask| match on_wake(mask) {
        std::ops::ControlFlow::Break(()) => std::ops::ControlFlow::Break(()),
        std::ops::ControlFlow::Continue(()) => std::ops::ControlFlow::Continue(timeout),
    })
}

/// [`event_loop`] whose callback sets the next timeout (`Continue(timeout)`): a node with a
/// deadline of its own (the hot-standby Act) sleeps exactly until it, never polls.
pub fn event_loop_until(
    inputs: &[&dyn Inbox],
    first_timeout: Duration,
    on_wake: impl FnMut(u64) -> std::ops::ControlFlow<(), Duration>,
) -> Result<(), TransportError> {
    let mut never = ArrivalSpin::new(inputs.len(), 0);
    event_loop_spinning(inputs, first_timeout, &mut never, on_wake)
}

/// [`event_loop_until`] that polls for a message due within the spin policy's cap instead of
/// going to sleep ([`ArrivalSpin`]); when nothing came by the window's end it sleeps on every
/// event as usual. Polling looks at the queue in shared memory ([`Inbox::pending`]), so the
/// message is seen as soon as it is sent; the notification that follows it is consumed after
/// the callback, off the critical path. A notification whose message was already read never
/// wakes the callback.
pub fn event_loop_spinning(
    inputs: &[&dyn Inbox],
    first_timeout: Duration,
    spin: &mut ArrivalSpin,
    mut on_wake: impl FnMut(u64) -> std::ops::ControlFlow<(), Duration>,
) -> Result<(), TransportError> {
    assert!(inputs.len() <= 64, "event_loop takes at most 64 inputs");
    let mut fds: Vec<libc::pollfd> = inputs
        .iter()
        .map(|i| libc::pollfd {
            // SAFETY: the descriptor stays open while the listener lives, which outlives the loop.
            fd: unsafe { i.listener().file_descriptor().native_handle() },
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let bits = |mask: u64| (0..inputs.len()).filter(move |i| mask & (1 << i) != 0);
    let mut timeout = first_timeout;
    // Inputs whose message was caught by polling while its notification may still be coming.
    let mut owed = 0u64;
    loop {
        let mut now = monotonic_ns();
        let deadline = now + timeout.as_nanos() as u64;
        let mut mask = 0u64;
        // Consume the notifications that have come for messages already handled. A message
        // queued meanwhile is this wake-up, whichever notification stood for it.
        for i in bits(owed) {
            if matches!(inputs[i].listener().try_wait(|_| {}), Ok(n) if n > 0) {
                owed &= !(1 << i);
            }
            if inputs[i].pending() {
                mask |= 1 << i;
            }
        }
        // One window per wake-up: sleep until it opens (the message's notification may come
        // first), poll the queue until it closes, then sleep until the deadline.
        let mut window = spin.window(now).filter(|w| w.end_ns <= deadline);
        while mask == 0 {
            now = monotonic_ns();
            if let Some(w) = window.filter(|w| w.start_ns <= now) {
                window = None;
                let polling = now;
                while now < w.end_ns {
                    if inputs[w.topic].pending() {
                        mask = 1 << w.topic;
                        owed |= mask;
                        spin.caught += 1;
                        break;
                    }
                    // Yield, not just spin: the publisher may be waiting for this CPU.
                    // SAFETY: no arguments, no memory.
                    unsafe { libc::sched_yield() };
                    now = monotonic_ns();
                }
                spin.spin_ns += monotonic_ns() - polling;
                continue;
            }
            let until = window.map_or(deadline, |w| w.start_ns);
            let mut fired = 0u64;
            for i in bits(wait_readable(&mut fds, until.saturating_sub(now))) {
                let _ = inputs[i].listener().try_wait(|_| {});
                fired |= 1 << i;
            }
            // A notification of a message already handled (read by polling, or with an earlier
            // one in the same callback) is no new input.
            let stale = bits(fired)
                .filter(|&i| !inputs[i].pending())
                .fold(0, |m, i| m | 1 << i);
            owed &= !fired;
            mask = fired & !stale;
            if (fired == 0 && window.is_none()) || monotonic_ns() >= deadline {
                break;
            }
        }
        if spin.enabled() {
            let now = monotonic_ns();
            for i in bits(mask) {
                spin.arrived(i, now);
            }
        }
        match on_wake(mask) {
            std::ops::ControlFlow::Break(()) => return Ok(()),
            std::ops::ControlFlow::Continue(next) => timeout = next,
        }
    }
}

/// Sleeps until one of `fds` (the listeners' datagram sockets) is readable or `timeout_ns`
/// passes; the bit mask of the readable ones. `ppoll` takes the timeout in nanoseconds, where
/// a WaitSet rounds it up to the next millisecond: a window that opens in 50 µs is slept until,
/// not overslept. An interrupted wait (a signal) returns 0: the callback then checks shutdown.
fn wait_readable(fds: &mut [libc::pollfd], timeout_ns: u64) -> u64 {
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: `fds` is a valid array of pollfd for the call's duration; no signal mask.
    let n = unsafe {
        libc::ppoll(
            fds.as_mut_ptr(),
            fds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
    if n <= 0 {
        return 0;
    }
    fds.iter()
        .enumerate()
        .filter(|(_, f)| f.revents & libc::POLLIN != 0)
        .fold(0, |m, (i, _)| m | 1 << i)
}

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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use daji_msgs::ros::{
    DiagnosticArray, Quaternion, StdHeader, StringMsg, TfMessage, Time, TransformStamped, Vector3,
};
use daji_msgs::{
    EStop, ExecutedIntent, Instruction, IntentChunk, JointCommand, Message, NodeHealth, NodeStatus,
    RobotState, VelocityCommand,
};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics, Subscriber, Transport, TransportError};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::ipc;
use serde::Deserialize;

use crate::bag::{self, BagOptions, BagWriter, Compression, CHANNELS};
use daji_runtime::kind::NodeKind;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecorderParams {
    /// Bag folder, relative to the graph file; `{graph}` and `{time}` (UTC, YYYYmmdd-HHMMSS)
    /// are replaced.
    pub out: String,
    /// iceoryx2 topics to record (default: all of them).
    pub topics: Vec<String>,
    pub compression: Compression,
    /// Write the open chunk at least this often, s (bounds what a crash loses).
    pub flush_s: f64,
    /// Uncompressed KiB per chunk.
    pub chunk_kib: u64,
    /// New file after this many MB (0: never).
    pub split_mb: f64,
    /// New file after this many seconds (0: never).
    pub split_s: f64,
    /// URDF for `/robot_description` ("" to leave it out).
    pub urdf: String,
    /// `/tf` (world → pelvis, every URDF joint) and `/joint_states` from each robot state.
    pub tf: bool,
    /// ROS 2 topics to record too: `/topic` (a type the bridge uses for that name) or
    /// `/topic:pkg/msg/Type`.
    pub ros_topics: Vec<String>,
    /// DDS network for them: "lo" (default), an interface name, an IP address, or "all".
    pub ros_interface: String,
    /// DDS domain (default: `$ROS_DOMAIN_ID`, else 0).
    pub ros_domain_id: Option<u16>,
}

impl Default for RecorderParams {
    fn default() -> Self {
        Self {
            out: "../bags/{graph}-{time}".into(),
            topics: CHANNELS
                .iter()
                .filter(|c| !c.daji_topic.is_empty())
                .map(|c| c.daji_topic.to_string())
                .collect(),
            compression: Compression::Zstd,
            flush_s: 0.5,
            chunk_kib: 1024,
            split_mb: 0.0,
            split_s: 0.0,
            urdf: daji_msgs::assets::g1_urdf().to_string_lossy().into_owned(),
            tf: true,
            ros_topics: Vec::new(),
            ros_interface: "lo".into(),
            ros_domain_id: None,
        }
    }
}

impl RecorderParams {
    pub fn check(&self) -> Result<(), (String, String)> {
        for (i, t) in self.topics.iter().enumerate() {
            if bag::channel_by_daji_topic(t).is_none() {
                return Err((
                    format!("topics[{i}]"),
                    format!(
                        "unknown topic {t:?}; expected one of: {}",
                        CHANNELS
                            .iter()
                            .filter(|c| !c.daji_topic.is_empty())
                            .map(|c| c.daji_topic)
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                ));
            }
        }
        for (k, v) in [
            ("flush_s", self.flush_s),
            ("split_mb", self.split_mb),
            ("split_s", self.split_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((k.into(), format!("expected a number ≥ 0, found {v}")));
            }
        }
        if !(self.flush_s > 0.0 && self.flush_s <= 10.0) {
            return Err((
                "flush_s".into(),
                format!("expected 0 < s ≤ 10, found {}", self.flush_s),
            ));
        }
        for (i, t) in self.ros_topics.iter().enumerate() {
            let (topic, _) =
                daji_ros2::types::parse_topic(t).map_err(|m| (format!("ros_topics[{i}]"), m))?;
            if bag::channel_by_ros_topic(&topic).is_some() {
                return Err((
                    format!("ros_topics[{i}]"),
                    format!("{topic} is a channel the recorder writes itself; record the daji topic instead"),
                ));
            }
        }
        daji_ros2::dds::Network::resolve(&self.ros_interface)
            .map_err(|m| ("ros_interface".to_string(), m))?;
        if !(16..=65536).contains(&self.chunk_kib) {
            return Err((
                "chunk_kib".into(),
                format!("expected 16..=65536, found {}", self.chunk_kib),
            ));
        }
        Ok(())
    }

    /// The bag folder for `graph`, placeholders filled (`{time}`: `started_s`, Unix seconds,
    /// or now), relative to `base`.
    pub fn out_dir(&self, base: &Path, graph: &str, started_s: Option<u64>) -> PathBuf {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        base.join(
            self.out
                .replace("{graph}", graph)
                .replace("{time}", &utc_stamp(started_s.unwrap_or(now))),
        )
    }

    fn options(&self) -> BagOptions {
        BagOptions {
            compression: self.compression,
            chunk_bytes: self.chunk_kib * 1024,
            split_bytes: (self.split_mb * 1e6) as u64,
            split_s: self.split_s,
        }
    }
}

/// `YYYYmmdd-HHMMSS` (UTC) from Unix seconds.
fn utc_stamp(secs: u64) -> String {
    let days = secs / 86_400;
    let rem = secs % 86_400;
    // Civil from days (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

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

/// One subscribed topic: drains its queue into CDR messages.
trait Source {
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Calls `out(channel, seq key, seq, publish_ns, cdr)` for every queued message.
    fn drain(&self, out: &mut dyn FnMut(&dyn Recordable));
}

/// A daji message as it goes into the bag.
pub trait Recordable {
    fn header(&self) -> &daji_msgs::Header;
    /// Distinguishes publishers whose sequence numbers are independent (node name for status).
    fn seq_key(&self) -> String {
        String::new()
    }
    fn cdr(&self) -> Vec<u8>;
    fn as_state(&self) -> Option<&RobotState> {
        None
    }
}

macro_rules! recordable {
    ($t:ty, |$m:ident| $cdr:expr) => {
        impl Recordable for $t {
            fn header(&self) -> &daji_msgs::Header {
                &self.header
            }
            fn cdr(&self) -> Vec<u8> {
                let $m = self;
                bag::to_cdr(&$cdr)
            }
        }
    };
}
recordable!(JointCommand, |m| m.to_ros());
recordable!(IntentChunk, |m| m.to_ros());
recordable!(ExecutedIntent, |m| m.to_ros());
recordable!(Instruction, |m| m.to_daji_ros());
recordable!(VelocityCommand, |m| m.to_daji_ros());
recordable!(EStop, |m| m.to_ros());

impl Recordable for RobotState {
    fn header(&self) -> &daji_msgs::Header {
        &self.header
    }
    fn cdr(&self) -> Vec<u8> {
        bag::to_cdr(&self.to_ros())
    }
    fn as_state(&self) -> Option<&RobotState> {
        Some(self)
    }
}

impl Recordable for NodeStatus {
    fn header(&self) -> &daji_msgs::Header {
        &self.header
    }
    /// One sequence per publisher: a process's status publisher (its kind tells the recorder's
    /// per-topic publisher apart from its own telemetry).
    fn seq_key(&self) -> String {
        format!("{}:{}", self.pid, self.kind())
    }
    fn cdr(&self) -> Vec<u8> {
        bag::to_cdr(&DiagnosticArray {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: String::new(),
            },
            status: vec![self.to_ros()],
        })
    }
}

struct Typed<T: Message>(Subscriber<T>);

impl<T: Message + Recordable> Source for Typed<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        self.0.listener()
    }
    fn drain(&self, out: &mut dyn FnMut(&dyn Recordable)) {
        loop {
            match self.0.receive() {
                Ok(Some(m)) => out(&*m),
                Ok(None) => break,
                Err(e) => log::warn!("{}: {e}", self.0.topic()),
            }
        }
    }
}

fn source(t: &Transport, topic: &str) -> Result<Box<dyn Source>, TransportError> {
    Ok(match topic {
        topics::ROBOT_STATE => Box::new(Typed(t.observer::<RobotState>(topic)?)),
        topics::JOINT_COMMAND => Box::new(Typed(t.observer::<JointCommand>(topic)?)),
        topics::INTENT_CHUNK => Box::new(Typed(t.observer::<IntentChunk>(topic)?)),
        topics::EXECUTED_INTENT => Box::new(Typed(t.observer::<ExecutedIntent>(topic)?)),
        topics::INSTRUCTION => Box::new(Typed(t.observer::<Instruction>(topic)?)),
        topics::DIAGNOSTICS => Box::new(Typed(t.observer::<NodeStatus>(topic)?)),
        topics::VELOCITY_COMMAND => Box::new(Typed(t.observer::<VelocityCommand>(topic)?)),
        topics::ESTOP => Box::new(Typed(t.observer::<EStop>(topic)?)),
        other => return Err(TransportError::InvalidTopic(other.to_string())),
    })
}

#[derive(Debug, Default, Clone)]
pub struct TopicStats {
    pub messages: u64,
    pub dropped: u64,
    last_seq: BTreeMap<String, u64>,
    /// (messages, monotonic ns) at the last rate report.
    last_report: Option<(u64, u64)>,
}

/// The subscribed topics (kept apart from [`Recorder`] so an event loop can hold their
/// listeners while the recorder writes).
pub struct Sources(Vec<(usize, Box<dyn Source>)>);

impl Sources {
    pub fn listeners(&self) -> Vec<&Listener<ipc::Service>> {
        self.0.iter().map(|(_, s)| s.listener()).collect()
    }
}

/// The recorder itself (node and `daji record`).
pub struct Recorder {
    bag: Option<BagWriter>,
    pub dir: PathBuf,
    pub stats: BTreeMap<usize, TopicStats>,
    tf: bool,
    last_flush_ns: u64,
    flush_ns: u64,
    /// The error that stopped the recording.
    pub failed: Option<String>,
    tf_channel: usize,
    js_channel: usize,
    /// The URDF's joints, for the link transforms on `/tf`.
    frames: Option<daji_control::kinematics::JointFrames>,
    /// Messages from the ROS 2 thread: (channel, receive time, CDR).
    ros_rx: Option<std::sync::mpsc::Receiver<(usize, u64, Vec<u8>)>>,
    /// Names of the ROS 2 channels (numbered from `CHANNELS.len()`).
    ros_names: Vec<String>,
}

fn wall_ns() -> u64 {
    daji_msgs::now_ns()
}

impl Recorder {
    /// Records into `dir`; with `resume`, continues the bag a killed recorder of the same run
    /// left there ([`BagWriter::resume_with`]).
    pub fn new(
        t: &Transport,
        p: &RecorderParams,
        dir: PathBuf,
        base: &Path,
        resume: bool,
    ) -> anyhow::Result<(Self, Sources)> {
        let mut channels = Vec::new();
        let mut sources = Vec::new();
        for topic in &p.topics {
            let c = bag::channel_by_daji_topic(topic)
                .ok_or_else(|| anyhow::anyhow!("unknown topic {topic:?}"))?;
            channels.push(c);
            sources.push((c, source(t, topic)?));
        }
        let desc = bag::channel_by_ros_topic("/robot_description").expect("channel table");
        let tf_channel = bag::channel_by_ros_topic("/tf").expect("channel table");
        let js_channel = bag::channel_by_ros_topic("/joint_states").expect("channel table");
        let urdf = if p.urdf.is_empty() {
            None
        } else {
            let path = base.join(&p.urdf);
            Some(
                std::fs::read_to_string(&path)
                    .map_err(|e| anyhow::anyhow!("urdf {}: {e}", path.display()))?,
            )
        };
        let frames = match &urdf {
            Some(u) => Some(
                daji_control::kinematics::JointFrames::from_urdf(u)
                    .map_err(|e| anyhow::anyhow!("urdf: {e}"))?,
            ),
            None => None,
        };
        if urdf.is_some() {
            channels.push(desc);
        }
        if p.tf {
            channels.push(tf_channel);
            channels.push(js_channel);
        }
        // ROS 2 topics: one channel each, fed by a thread with its own DDS participant.
        let mut extra = Vec::new();
        let mut ros = Vec::new();
        for t in &p.ros_topics {
            let (topic, ty) = daji_ros2::types::parse_topic(t).map_err(|m| anyhow::anyhow!(m))?;
            // Bag channels name static strings; these come from the (bounded) config.
            let topic: &'static str = Box::leak(topic.into_boxed_str());
            extra.push(bag::ChannelSpec {
                daji_topic: "",
                ros_topic: topic,
                ros_type: ty,
                definition: daji_ros2::types::definition(ty).expect("known type"),
            });
            ros.push((CHANNELS.len() + ros.len(), topic, ty));
        }
        let ros_names = ros.iter().map(|r| r.1.to_string()).collect();
        let ros_rx = if ros.is_empty() {
            None
        } else {
            Some(ros_thread(ros, &p.ros_interface, p.ros_domain_id)?)
        };
        let mut bag = if resume {
            let (bag, (files, messages, recovered)) =
                BagWriter::resume_with(&dir, channels, extra, p.options())?;
            if files > 0 {
                log::warn!(
                    "restarted: continuing bag {} ({files} files, {messages} messages kept, \
                     {recovered} cut file(s) recovered)",
                    dir.display()
                );
            }
            bag
        } else {
            BagWriter::create_with(&dir, channels, extra, p.options())?
        };
        if let Some(u) = urdf.filter(|_| bag.files() == 1) {
            let now = wall_ns();
            bag.write(desc, now, now, &bag::to_cdr(&StringMsg { data: u }))?;
        }
        Ok((
            Self {
                bag: Some(bag),
                dir,
                stats: BTreeMap::new(),
                tf: p.tf,
                last_flush_ns: monotonic_ns(),
                flush_ns: (p.flush_s * 1e9) as u64,
                failed: None,
                tf_channel,
                js_channel,
                frames,
                ros_rx,
                ros_names,
            },
            Sources(sources),
        ))
    }

    /// Drains every topic into the bag; flushes the chunk when due. Call on every wake-up.
    pub fn poll(&mut self, sources: &Sources) {
        let Some(bag) = self.bag.as_mut() else {
            // Stopped after an error: keep the queues empty.
            for (_, s) in &sources.0 {
                s.drain(&mut |_| {});
            }
            return;
        };
        let mut error = None;
        for (c, s) in &sources.0 {
            let st = self.stats.entry(*c).or_default();
            s.drain(&mut |m| {
                if error.is_some() {
                    return;
                }
                let h = m.header();
                let key = m.seq_key();
                if let Some(&last) = st.last_seq.get(&key) {
                    if h.seq > last + 1 {
                        st.dropped += h.seq - last - 1;
                    }
                }
                st.last_seq.insert(key, h.seq);
                st.messages += 1;
                let now = wall_ns();
                if let Err(e) = bag.write(*c, now, h.stamp_ns, &m.cdr()) {
                    error = Some(e.to_string());
                    return;
                }
                if self.tf {
                    if let Some(s) = m.as_state() {
                        let mut r = bag.write(
                            self.js_channel,
                            now,
                            h.stamp_ns,
                            &bag::to_cdr(&s.to_joint_state()),
                        );
                        if r.is_ok() {
                            let tf = tf_message(s, self.frames.as_ref());
                            if !tf.transforms.is_empty() {
                                r = bag.write(self.tf_channel, now, h.stamp_ns, &bag::to_cdr(&tf));
                            }
                        }
                        if let Err(e) = r {
                            error = Some(e.to_string());
                        }
                    }
                }
            });
        }
        if let Some(rx) = &self.ros_rx {
            while error.is_none() {
                let Ok((c, at, data)) = rx.try_recv() else {
                    break;
                };
                self.stats.entry(c).or_default().messages += 1;
                if let Err(e) = bag.write(c, at, at, &data) {
                    error = Some(e.to_string());
                }
            }
        }
        let now = monotonic_ns();
        if error.is_none() && now.saturating_sub(self.last_flush_ns) >= self.flush_ns {
            self.last_flush_ns = now;
            if let Err(e) = bag.flush() {
                error = Some(e.to_string());
            }
        }
        if let Some(e) = error {
            self.stop(e);
        }
    }

    fn stop(&mut self, why: String) {
        log::error!("recording stopped: {why}");
        if let Some(b) = self.bag.take() {
            // Finishing may fail the same way; what reached the disk stays readable.
            if let Err(e) = b.finish() {
                log::error!("closing the bag: {e}");
            }
        }
        self.failed = Some(why);
    }

    /// Finishes the bag (summary, metadata.yaml).
    pub fn finish(&mut self, sources: &Sources) -> anyhow::Result<()> {
        self.poll(sources);
        if let Some(b) = self.bag.take() {
            b.finish()?;
        }
        Ok(())
    }

    /// One line for the node status: per-topic counts and drops.
    pub fn summary(&self) -> String {
        if let Some(e) = &self.failed {
            return format!("STOPPED: {e}");
        }
        self.stats
            .iter()
            .map(|(c, s)| {
                let name = self.channel_name(*c);
                if s.dropped > 0 {
                    format!("{name} {} ({} dropped)", s.messages, s.dropped)
                } else {
                    format!("{name} {}", s.messages)
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    pub fn messages(&self) -> u64 {
        self.stats.values().map(|s| s.messages).sum()
    }

    /// The daji topic, or the ROS 2 topic, of channel `c`.
    pub fn channel_name(&self, c: usize) -> &str {
        match CHANNELS.get(c) {
            Some(s) => s.daji_topic,
            None => &self.ros_names[c - CHANNELS.len()],
        }
    }

    /// One status per recorded topic for the `diagnostics` topic: messages (as cycles), drops
    /// (as deadline misses) and the rate since the last report in the message.
    pub fn topic_statuses(&mut self, node: &str) -> Vec<NodeStatus> {
        let now = monotonic_ns();
        let pid = std::process::id();
        let names: Vec<(usize, String)> = self
            .stats
            .keys()
            .map(|&c| (c, self.channel_name(c).to_string()))
            .collect();
        self.stats
            .iter_mut()
            .zip(names)
            .map(|((_, s), (_, topic))| {
                let rate = match s.last_report {
                    Some((n, t)) if now > t => (s.messages - n) as f64 / ((now - t) as f64 / 1e9),
                    _ => 0.0,
                };
                s.last_report = Some((s.messages, now));
                let mut st = NodeStatus::new(&format!("{node}/{topic}"), "recorder-topic", pid);
                st.cycles = s.messages;
                st.deadline_misses = s.dropped;
                st.health = if s.dropped > 0 {
                    NodeHealth::Warn
                } else {
                    NodeHealth::Ok
                } as u32;
                st.set_message(&format!(
                    "{rate:.1} Hz, {} messages, {} dropped",
                    s.messages, s.dropped
                ));
                st
            })
            .collect()
    }

    pub fn dropped(&self) -> u64 {
        self.stats.values().map(|s| s.dropped).sum()
    }
}

/// Starts the thread that subscribes to `topics` (channel, ROS topic, type) on DDS and sends
/// every message, re-encoded to CDR, to the recorder.
fn ros_thread(
    topics: Vec<(usize, &'static str, &'static str)>,
    interface: &str,
    domain: Option<u16>,
) -> anyhow::Result<std::sync::mpsc::Receiver<(usize, u64, Vec<u8>)>> {
    use daji_ros2::{dds, types};
    use futures::StreamExt;
    use std::future::Future;
    use std::pin::Pin;
    type Task = Pin<Box<dyn Future<Output = ()>>>;
    type Tx = std::sync::mpsc::Sender<(usize, u64, Vec<u8>)>;
    struct Sub<'a> {
        node: &'a mut ros2_client::Node,
        topic: &'static str,
        channel: usize,
        tx: Tx,
    }
    impl types::TypeVisitor for Sub<'_> {
        type Out = anyhow::Result<Task>;
        fn visit<M: daji_msgs::ros::RosMessage + std::fmt::Debug + 'static>(
            self,
        ) -> anyhow::Result<Task> {
            // Best-effort matches reliable and best-effort writers alike.
            let sub = dds::subscription::<M>(self.node, self.topic, &dds::qos(false, 100))?;
            let (tx, channel) = (self.tx, self.channel);
            Ok(Box::pin(async move {
                let stream = sub.async_stream();
                futures::pin_mut!(stream);
                while let Some(r) = stream.next().await {
                    if let Ok((m, _)) = r {
                        if tx
                            .send((channel, daji_msgs::now_ns(), bag::to_cdr(&m)))
                            .is_err()
                        {
                            return;
                        }
                    }
                }
            }))
        }
    }
    let net =
        dds::Network::resolve(interface).map_err(|m| anyhow::anyhow!("ros_interface: {m}"))?;
    let domain = match domain {
        Some(d) => d,
        None => dds::env_domain_id().map_err(|m| anyhow::anyhow!("ROS_DOMAIN_ID: {m}"))?,
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<anyhow::Result<()>>();
    std::thread::Builder::new()
        .name("rec-ros2".into())
        .spawn(move || {
            let setup = || -> anyhow::Result<_> {
                let ctx = dds::context(domain, &net)?;
                let mut node = dds::node(&ctx, &format!("recorder_{}", std::process::id()))?;
                let mut tasks = Vec::new();
                for (channel, topic, ty) in topics {
                    let v = Sub {
                        node: &mut node,
                        topic,
                        channel,
                        tx: tx.clone(),
                    };
                    tasks.push(types::with_type(ty, v).expect("parsed types are known")?);
                }
                let (spinner, rt) = dds::spinner_runtime(&mut node)?;
                Ok((ctx, node, tasks, spinner, rt))
            };
            match setup() {
                Ok((_ctx, _node, tasks, spinner, rt)) => {
                    let _ = ready_tx.send(Ok(()));
                    rt.block_on(async {
                        tokio::select! {
                            _ = spinner.spin() => {}
                            _ = futures::future::join_all(tasks) => {}
                        }
                    });
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })?;
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| anyhow::anyhow!("the recorder's ROS 2 thread did not start"))??;
    Ok(rx)
}

/// `/tf` for one state: world → pelvis from the simulator's ground truth (when it has it), and
/// every URDF joint's parent → child transform at the measured angles.
fn tf_message(s: &RobotState, frames: Option<&daji_control::kinematics::JointFrames>) -> TfMessage {
    let stamp = Time::from_ns(s.header.stamp_ns);
    let tf = |parent: &str, child: &str, t: [f64; 3], r: [f64; 4]| TransformStamped {
        header: StdHeader {
            stamp,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        translation: Vector3 {
            x: t[0],
            y: t[1],
            z: t[2],
        },
        rotation: Quaternion {
            x: r[0],
            y: r[1],
            z: r[2],
            w: r[3],
        },
    };
    let mut out = Vec::new();
    let p = &s.privileged;
    if p.valid != 0 {
        let [w, x, y, z] = p.base_quat_wxyz.map(|v| v as f64);
        let root = frames.map_or("pelvis", |f| f.root.as_str());
        out.push(tf(
            "world",
            root,
            p.base_pos.map(|v| v as f64),
            [x, y, z, w],
        ));
    }
    if let Some(f) = frames {
        out.extend(
            f.transforms(&s.joints.q)
                .map(|(pa, ch, t, r)| tf(pa, ch, t, r)),
        );
    }
    TfMessage { transforms: out }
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

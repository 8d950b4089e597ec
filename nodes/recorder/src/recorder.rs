//! The recorder itself (node and `daji record`): writes what the sources and the ROS 2 thread
//! deliver into the bag, counts messages and drops per topic, and reports them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use daji_msgs::ros::StringMsg;
use daji_msgs::{NodeHealth, NodeStatus};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::transport::Transport;

use crate::bag::{self, BagWriter, CHANNELS};
use crate::params::RecorderParams;
use crate::ros_input::ros_thread;
use crate::sources::{source, Sources};
use daji_ros2::tf::{tf_message, Joints};

#[derive(Debug, Default, Clone)]
pub struct TopicStats {
    pub messages: u64,
    pub dropped: u64,
    last_seq: BTreeMap<String, u64>,
    /// (messages, monotonic ns) at the last rate report.
    last_report: Option<(u64, u64)>,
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
                            let tf = tf_message(s, self.frames.as_ref(), Joints::All);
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

//! Bags: daji's topics in MCAP files that the ROS 2 ecosystem reads (Foxglove, `ros2 bag`,
//! `rosbags`, PyPI `mcap-ros2-support`).
//!
//! Every channel is `ros2msg` schema + CDR (4-byte encapsulation header, little endian), with
//! the dependent message definitions in each schema as rosbag2 writes them. A bag is a folder
//! like rosbag2's: `NAME_0.mcap`, `NAME_1.mcap` … (split by size or duration) and a
//! `metadata.yaml` that lists them, rewritten at every split and at the end.
//!
//! The graph's iceoryx2 topics are stored losslessly as `daji_msgs` types under `/daji/iox/…`
//! (`bag play` and `bag replay-act` read them back bit for bit); `/diagnostics`,
//! `/robot_description`, `/tf` and `/joint_states` are standard ROS types.
//!
//! Log time is when the recorder received the message; publish time is the message's own
//! stamp (`Header::stamp_ns`).

pub mod reader;
mod recover;

pub use recover::recover;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use daji_msgs::ros::EStopMsg;
use daji_msgs::ros::{
    DiagnosticArray, ExecutedIntentMsg, InstructionMsg, IntentChunkMsg, JointCommandMsg,
    JointState, RobotStateMsg, RosMessage, StringMsg, TfMessage, VelocityCommandMsg,
};
use daji_runtime::transport::topics;
use serde::{de::DeserializeOwned, Serialize};

/// One recorded channel: the daji (iceoryx2) topic and how it appears in the bag.
#[derive(Debug, Clone, Copy)]
pub struct ChannelSpec {
    /// iceoryx2 topic, or "" for channels the recorder makes itself.
    pub daji_topic: &'static str,
    pub ros_topic: &'static str,
    pub ros_type: &'static str,
    pub definition: &'static str,
}

const fn spec<M: RosMessage>(daji_topic: &'static str, ros_topic: &'static str) -> ChannelSpec {
    ChannelSpec {
        daji_topic,
        ros_topic,
        ros_type: M::ROS_TYPE,
        definition: M::DEFINITION,
    }
}

/// Every channel a daji bag can hold, in a fixed order (channel ids follow it).
pub const CHANNELS: &[ChannelSpec] = &[
    spec::<RobotStateMsg>(topics::ROBOT_STATE, "/daji/iox/robot_state"),
    spec::<JointCommandMsg>(topics::JOINT_COMMAND, "/daji/iox/joint_command"),
    spec::<IntentChunkMsg>(topics::INTENT_CHUNK, "/daji/iox/intent_chunk"),
    spec::<ExecutedIntentMsg>(topics::EXECUTED_INTENT, "/daji/iox/executed_intent"),
    spec::<InstructionMsg>(topics::INSTRUCTION, "/daji/iox/instruction"),
    spec::<DiagnosticArray>(topics::DIAGNOSTICS, "/daji/iox/diagnostics"),
    spec::<VelocityCommandMsg>(topics::VELOCITY_COMMAND, "/daji/iox/velocity_command"),
    spec::<EStopMsg>(topics::ESTOP, "/daji/iox/estop"),
    spec::<StringMsg>(topics::INSTRUCTION_STATUS, "/daji/iox/instruction_status"),
    // Views the recorder derives, for Foxglove and ROS tools.
    spec::<StringMsg>("", "/robot_description"),
    spec::<TfMessage>("", "/tf"),
    spec::<JointState>("", "/joint_states"),
];

pub fn channel_by_daji_topic(t: &str) -> Option<usize> {
    CHANNELS
        .iter()
        .position(|c| c.daji_topic == t && !t.is_empty())
}

pub fn channel_by_ros_topic(t: &str) -> Option<usize> {
    CHANNELS.iter().position(|c| c.ros_topic == t)
}

/// CDR with its encapsulation header (CDR little endian), as rosbag2 stores it.
pub fn to_cdr<M: Serialize>(m: &M) -> Vec<u8> {
    let mut out = vec![0u8, 1, 0, 0];
    out.extend(
        cdr_encoding::to_vec::<M, byteorder::LittleEndian>(m)
            .expect("CDR serialization of a daji ROS message cannot fail"),
    );
    out
}

/// A payload that does not decode.
#[derive(Debug, thiserror::Error)]
#[error("CDR: {0}")]
pub struct CdrError(pub String);

impl From<CdrError> for String {
    fn from(e: CdrError) -> String {
        e.to_string()
    }
}

/// Inverse of [`to_cdr`]; big-endian CDR is accepted too.
pub fn from_cdr<M: DeserializeOwned>(data: &[u8]) -> Result<M, CdrError> {
    if data.len() < 4 {
        return Err(CdrError(format!(
            "{} bytes is shorter than a CDR header",
            data.len()
        )));
    }
    let r = match data[1] {
        1 => cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(&data[4..]),
        0 => cdr_encoding::from_bytes::<M, byteorder::BigEndian>(&data[4..]),
        k => return Err(CdrError(format!("encapsulation {k:#04x} is not plain CDR"))),
    };
    r.map(|(m, _)| m).map_err(|e| CdrError(e.to_string()))
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Compression {
    Zstd,
    Lz4,
    None,
}

impl Compression {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "zstd" => Ok(Self::Zstd),
            "lz4" => Ok(Self::Lz4),
            "none" => Ok(Self::None),
            o => Err(format!("unknown compression {o:?}: use zstd, lz4 or none")),
        }
    }
    fn mcap(self) -> Option<mcap::Compression> {
        match self {
            Self::Zstd => Some(mcap::Compression::Zstd),
            Self::Lz4 => Some(mcap::Compression::Lz4),
            Self::None => None,
        }
    }
}

#[derive(Debug, Clone)]
pub struct BagOptions {
    pub compression: Compression,
    /// Uncompressed bytes per chunk before it is written.
    pub chunk_bytes: u64,
    /// Start a new file after this many bytes (0: never).
    pub split_bytes: u64,
    /// Start a new file after this many seconds (0: never).
    pub split_s: f64,
}

impl Default for BagOptions {
    fn default() -> Self {
        Self {
            compression: Compression::Zstd,
            chunk_bytes: 1 << 20,
            split_bytes: 0,
            split_s: 0.0,
        }
    }
}

struct FileInfo {
    path: String,
    start_ns: u64,
    end_ns: u64,
    messages: u64,
}

/// Counts the bytes that reach the file (for split-by-size).
struct Counting<W> {
    inner: W,
    bytes: std::rc::Rc<std::cell::Cell<u64>>,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(b)?;
        self.bytes.set(self.bytes.get() + n as u64);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

impl<W: std::io::Seek> std::io::Seek for Counting<W> {
    fn seek(&mut self, p: std::io::SeekFrom) -> std::io::Result<u64> {
        self.inner.seek(p)
    }
}

type McapFile = mcap::Writer<Counting<BufWriter<File>>>;

/// Writes a bag folder (rosbag2 layout) of MCAP files.
pub struct BagWriter {
    dir: PathBuf,
    name: String,
    opts: BagOptions,
    /// Channels this bag holds (indices into [`CHANNELS`], then into `extra`).
    pub channels: Vec<usize>,
    /// Channels beyond [`CHANNELS`] (ROS 2 topics the recorder subscribes to), numbered from
    /// `CHANNELS.len()`.
    extra: Vec<ChannelSpec>,
    file: Option<McapFile>,
    ids: BTreeMap<usize, u16>,
    files: Vec<FileInfo>,
    /// Messages per channel (index into [`CHANNELS`]).
    pub counts: BTreeMap<usize, u64>,
    file_opened_ns: u64,
    file_bytes: std::rc::Rc<std::cell::Cell<u64>>,
}

#[derive(Debug, thiserror::Error)]
#[error("bag {path}: {what}: {detail}")]
pub struct BagError {
    pub path: String,
    pub what: &'static str,
    pub detail: String,
}

/// An error with its causes ("I/O error …: No space left on device").
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s += &format!(": {c}");
        src = c.source();
    }
    s
}

impl BagWriter {
    /// Creates `dir` (which must not hold a bag already) and its first file.
    pub fn create(dir: &Path, channels: Vec<usize>, opts: BagOptions) -> Result<Self, BagError> {
        Self::create_with(dir, channels, Vec::new(), opts)
    }

    /// As [`Self::create`], with `extra` channels (all of them in the bag) after [`CHANNELS`].
    pub fn create_with(
        dir: &Path,
        mut channels: Vec<usize>,
        extra: Vec<ChannelSpec>,
        opts: BagOptions,
    ) -> Result<Self, BagError> {
        channels.extend(CHANNELS.len()..CHANNELS.len() + extra.len());
        let err = |what, e: &dyn std::fmt::Display| BagError {
            path: dir.display().to_string(),
            what,
            detail: e.to_string(),
        };
        if dir.join("metadata.yaml").exists() {
            return Err(err(
                "creating",
                &"a bag is already there; choose another --out",
            ));
        }
        std::fs::create_dir_all(dir).map_err(|e| err("creating the folder", &e))?;
        let mut w = Self::empty(dir, channels, extra, opts);
        w.open_next(0)?;
        Ok(w)
    }

    /// A writer for `dir` with no file open and nothing written (files are `<folder name>_N`).
    fn empty(dir: &Path, channels: Vec<usize>, extra: Vec<ChannelSpec>, opts: BagOptions) -> Self {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".into());
        Self {
            dir: dir.to_path_buf(),
            name,
            opts,
            channels,
            extra,
            file: None,
            ids: BTreeMap::new(),
            files: Vec::new(),
            counts: BTreeMap::new(),
            file_opened_ns: 0,
            file_bytes: Default::default(),
        }
    }

    /// The spec of channel `c`.
    pub fn spec(&self, c: usize) -> &ChannelSpec {
        CHANNELS
            .get(c)
            .unwrap_or_else(|| &self.extra[c - CHANNELS.len()])
    }

    fn err(&self, what: &'static str, e: impl std::error::Error) -> BagError {
        BagError {
            path: self.dir.display().to_string(),
            what,
            detail: chain(&e),
        }
    }

    fn open_next(&mut self, now_ns: u64) -> Result<(), BagError> {
        let rel = format!("{}_{}.mcap", self.name, self.files.len());
        let path = self.dir.join(&rel);
        let f = File::create(&path).map_err(|e| self.err("creating a file", e))?;
        let opts = mcap::WriteOptions::new()
            .compression(self.opts.compression.mcap())
            .chunk_size(Some(self.opts.chunk_bytes))
            .profile("ros2")
            .library(format!("daji {}", env!("CARGO_PKG_VERSION")));
        self.file_bytes = Default::default();
        let mut w = opts
            .create(Counting {
                inner: BufWriter::new(f),
                bytes: self.file_bytes.clone(),
            })
            .map_err(|e| self.err("starting MCAP", e))?;
        self.ids.clear();
        for &c in &self.channels {
            let s = *self.spec(c);
            let schema = w
                .add_schema(s.ros_type, "ros2msg", s.definition.as_bytes())
                .map_err(|e| self.err("adding a schema", e))?;
            let mut meta = BTreeMap::new();
            meta.insert("offered_qos_profiles".to_string(), String::new());
            let id = w
                .add_channel(schema, s.ros_topic, "cdr", &meta)
                .map_err(|e| self.err("adding a channel", e))?;
            self.ids.insert(c, id);
        }
        self.files.push(FileInfo {
            path: rel,
            start_ns: u64::MAX,
            end_ns: 0,
            messages: 0,
        });
        self.file = Some(w);
        self.file_opened_ns = now_ns;
        Ok(())
    }

    /// Appends a message on channel `c` (index into [`CHANNELS`]); splits first when due.
    pub fn write(
        &mut self,
        c: usize,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        let Some(&id) = self.ids.get(&c) else {
            return Err(BagError {
                path: self.dir.display().to_string(),
                what: "writing",
                detail: format!("channel {c} is not in this bag"),
            });
        };
        if self.split_due(log_ns) {
            self.close_file()?;
            self.open_next(log_ns)?;
        }
        if self.file_opened_ns == 0 {
            self.file_opened_ns = log_ns;
        }
        let info = self.files.last_mut().expect("a file is open");
        info.start_ns = info.start_ns.min(log_ns);
        info.end_ns = info.end_ns.max(log_ns);
        info.messages += 1;
        let seq = *self.counts.entry(c).and_modify(|n| *n += 1).or_insert(1) as u32;
        let w = self.file.as_mut().expect("a file is open");
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq,
                log_time: log_ns,
                publish_time: publish_ns,
            },
            data,
        )
        .map_err(|e| BagError {
            path: self.dir.display().to_string(),
            what: "writing a message",
            detail: chain(&e),
        })
    }

    fn split_due(&self, now_ns: u64) -> bool {
        if self.file.is_none() {
            return false;
        }
        let bytes = self.opts.split_bytes > 0 && self.file_bytes.get() >= self.opts.split_bytes;
        let time = self.opts.split_s > 0.0
            && self.file_opened_ns > 0
            && now_ns.saturating_sub(self.file_opened_ns) as f64 / 1e9 >= self.opts.split_s;
        bytes || time
    }

    /// Writes the open chunk and flushes the file: what a `kill -9` after this loses is only
    /// what comes later.
    pub fn flush(&mut self) -> Result<(), BagError> {
        if let Some(w) = self.file.as_mut() {
            w.flush().map_err(|e| BagError {
                path: self.dir.display().to_string(),
                what: "flushing",
                detail: chain(&e),
            })?;
        }
        Ok(())
    }

    fn close_file(&mut self) -> Result<(), BagError> {
        if let Some(mut w) = self.file.take() {
            w.finish().map_err(|e| self.err("finishing a file", e))?;
            w.into_inner()
                .flush()
                .map_err(|e| self.err("finishing a file", e))?;
        }
        self.write_metadata()
    }

    /// Finishes the open file and writes `metadata.yaml`.
    pub fn finish(mut self) -> Result<PathBuf, BagError> {
        self.close_file()?;
        Ok(self.dir.clone())
    }

    /// Total messages written.
    pub fn messages(&self) -> u64 {
        self.counts.values().sum()
    }

    pub fn files(&self) -> usize {
        self.files.len()
    }

    fn write_metadata(&self) -> Result<(), BagError> {
        let topics: Vec<(ChannelSpec, u64)> = self
            .channels
            .iter()
            .map(|&c| (*self.spec(c), self.counts.get(&c).copied().unwrap_or(0)))
            .collect();
        let text = metadata_yaml(&self.files, &topics, self.opts.compression);
        let tmp = self.dir.join("metadata.yaml.tmp");
        std::fs::write(&tmp, text)
            .and_then(|_| std::fs::rename(&tmp, self.dir.join("metadata.yaml")))
            .map_err(|e| self.err("writing metadata.yaml", e))
    }
}

/// rosbag2's `metadata.yaml` (version 5) for the files written so far.
fn metadata_yaml(
    files: &[FileInfo],
    topics: &[(ChannelSpec, u64)],
    compression: Compression,
) -> String {
    let start = files.iter().map(|f| f.start_ns).min().unwrap_or(0);
    let start = if start == u64::MAX { 0 } else { start };
    let end = files.iter().map(|f| f.end_ns).max().unwrap_or(0);
    let total: u64 = topics.iter().map(|t| t.1).sum();
    let mut y = String::new();
    y += "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n";
    y += &format!(
        "  duration:\n    nanoseconds: {}\n",
        end.saturating_sub(start)
    );
    y += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
    y += &format!("  message_count: {total}\n  topics_with_message_count:\n");
    for (s, count) in topics {
        y += &format!(
            "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n        offered_qos_profiles: \"\"\n      message_count: {}\n",
            s.ros_topic,
            s.ros_type,
            count
        );
    }
    // Chunk compression is inside MCAP; rosbag2's own file/message compression is not used.
    let _ = compression;
    y += "  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n";
    for f in files {
        y += &format!("    - {}\n", f.path);
    }
    y += "  files:\n";
    for f in files {
        let s = if f.start_ns == u64::MAX {
            0
        } else {
            f.start_ns
        };
        y += &format!(
            "    - path: {}\n      starting_time:\n        nanoseconds_since_epoch: {s}\n      duration:\n        nanoseconds: {}\n      message_count: {}\n",
            f.path,
            f.end_ns.saturating_sub(s),
            f.messages
        );
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use daji_msgs::{Message, RobotState};

    #[test]
    fn cdr_roundtrip_is_bit_exact() {
        let mut s = RobotState::zeroed();
        s.header = daji_msgs::Header::new::<RobotState>(7, 123_456_789);
        s.joints.q[3] = 0.123_456_7;
        s.imu.quat_wxyz = [1.0, -0.0, f32::MIN_POSITIVE, 0.5];
        s.tick = 42;
        let bytes = to_cdr(&s.to_ros());
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        let back = RobotState::from_ros(&from_cdr(&bytes).unwrap()).unwrap();
        assert_eq!(back, s);
        assert!(from_cdr::<RobotStateMsg>(&bytes[..10]).is_err());
    }

    #[test]
    fn every_channel_has_a_schema_with_its_dependencies() {
        for c in CHANNELS {
            assert!(c.definition.ends_with('\n'), "{}", c.ros_type);
            for line in c.definition.lines() {
                let ty = line.split_whitespace().next().unwrap_or("");
                let base = ty.split('[').next().unwrap();
                if base.contains('/') {
                    assert!(
                        c.definition.contains(&format!("MSG: {base}\n")),
                        "{}: {base} is used but not defined",
                        c.ros_type
                    );
                }
            }
        }
    }
}

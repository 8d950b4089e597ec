//! The recorder's parameters (`params` of a graph's recorder node, and `daji record`'s
//! options).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::bag::{self, BagOptions, Compression, CHANNELS};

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
            if self.writes_itself(&topic) {
                return Err((
                    format!("ros_topics[{i}]"),
                    format!("{topic} is a channel this recorder writes itself (from the robot state or its urdf); set tf = false and urdf = \"\" to record it from ROS 2 instead"),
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

    /// True for a ROS 2 topic this recorder derives itself: `/tf` and `/joint_states` (with
    /// `tf`), `/robot_description` (with a `urdf`), and every daji topic's channel.
    pub fn writes_itself(&self, ros_topic: &str) -> bool {
        match ros_topic {
            "/tf" | "/joint_states" => self.tf,
            "/robot_description" => !self.urdf.is_empty(),
            t => bag::channel_by_ros_topic(t)
                .is_some_and(|c| self.topics.iter().any(|d| d == CHANNELS[c].daji_topic)),
        }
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

    pub(crate) fn options(&self) -> BagOptions {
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

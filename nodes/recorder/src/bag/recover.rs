//! `daji bag recover`: a complete bag from one cut short (the recorder was killed), with every
//! channel it holds: daji's own and the ROS 2 topics the recorder took off the wire, each with
//! the schema it was recorded with; and continuing a bag a killed recorder left, which recovers
//! its cut file first ([`BagWriter::resume_with`]).

use std::collections::BTreeMap;
use std::path::Path;

use super::{
    channel_by_ros_topic, reader, BagError, BagOptions, BagWriter, ChannelSpec, FileInfo, CHANNELS,
};

/// Writes every message of the bag at `path` that can still be read (each file up to its last
/// complete record) into a new, finished bag at `out` (MCAP files and `metadata.yaml`).
/// Returns the number of messages written.
pub fn recover(path: &Path, out: &Path) -> Result<u64, BagError> {
    let err = |e: &dyn std::fmt::Display| BagError {
        path: path.display().to_string(),
        what: "reading",
        detail: e.to_string(),
    };
    let msgs = reader::messages(path).map_err(|e| err(&e))?;
    // daji channels keep their ids; any other topic becomes an extra channel with its schema.
    let mut daji: Vec<usize> = Vec::new();
    let mut extra: Vec<ChannelSpec> = Vec::new();
    let mut channel_of: BTreeMap<&str, usize> = BTreeMap::new();
    for m in &msgs {
        if channel_of.contains_key(m.topic.as_str()) {
            continue;
        }
        let c = match channel_by_ros_topic(&m.topic) {
            Some(c) => {
                daji.push(c);
                c
            }
            None => {
                // A one-shot command: the spec's strings live until the process ends.
                let leak = |s: &str| &*Box::leak(s.to_owned().into_boxed_str());
                extra.push(ChannelSpec {
                    daji_topic: "",
                    ros_topic: leak(&m.topic),
                    ros_type: leak(&m.ros_type),
                    definition: leak(&m.definition),
                });
                CHANNELS.len() + extra.len() - 1
            }
        };
        channel_of.insert(&m.topic, c);
    }
    let mut w = BagWriter::create_with(out, daji, extra, BagOptions::default())?;
    for m in &msgs {
        w.write(
            channel_of[m.topic.as_str()],
            m.log_ns,
            m.publish_ns,
            &m.data,
        )?;
    }
    let n = w.messages();
    w.finish()?;
    Ok(n)
}

impl BagWriter {
    /// Continues the bag a killed recorder of the same run left in `dir` (one run, one bag):
    /// a file cut short is first rewritten complete (up to its last complete record, as
    /// [`recover`] does), every old file stays listed in `metadata.yaml` with its
    /// counts, and recording goes on in the next file. A folder without MCAP files gets a new
    /// bag. Returns the writer and what it kept: (files, messages, files recovered).
    pub fn resume_with(
        dir: &Path,
        mut channels: Vec<usize>,
        extra: Vec<ChannelSpec>,
        opts: BagOptions,
    ) -> Result<(Self, (usize, u64, usize)), BagError> {
        let err = |what, e: &dyn std::fmt::Display| BagError {
            path: dir.display().to_string(),
            what,
            detail: e.to_string(),
        };
        let old = match reader::bag_files(dir) {
            Ok(f) => f,
            Err(_) => {
                let _ = std::fs::remove_file(dir.join("metadata.yaml"));
                return Ok((Self::create_with(dir, channels, extra, opts)?, (0, 0, 0)));
            }
        };
        channels.extend(CHANNELS.len()..CHANNELS.len() + extra.len());
        let mut w = Self::empty(dir, channels, extra, opts);
        let mut recovered = 0;
        for path in &old {
            let mut read = reader::read_file(path).map_err(|e| err("reading", &e))?;
            if read.truncated.is_some() {
                let tmp = dir.join(".recovering");
                let _ = std::fs::remove_dir_all(&tmp);
                recover(path, &tmp)?;
                let fixed = reader::bag_files(&tmp).map_err(|e| err("recovering", &e))?;
                std::fs::rename(&fixed[0], path).map_err(|e| err("recovering", &e))?;
                let _ = std::fs::remove_dir_all(&tmp);
                read = reader::read_file(path).map_err(|e| err("reading", &e))?;
                recovered += 1;
            }
            let mut info = FileInfo {
                path: path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                start_ns: u64::MAX,
                end_ns: 0,
                messages: read.messages.len() as u64,
            };
            for m in &read.messages {
                info.start_ns = info.start_ns.min(m.log_ns);
                info.end_ns = info.end_ns.max(m.log_ns);
                let c = (0..CHANNELS.len() + w.extra.len())
                    .find(|&c| w.channels.contains(&c) && w.spec(c).ros_topic == m.topic);
                if let Some(c) = c {
                    *w.counts.entry(c).or_insert(0) += 1;
                }
            }
            w.files.push(info);
        }
        let kept = (w.files.len(), w.messages(), recovered);
        w.open_next(0)?;
        Ok((w, kept))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use daji_msgs::ros::{RosMessage, StringMsg};

    /// A bag with a daji channel and a ROS 2 topic, cut short after its first chunk as a
    /// `kill -9` leaves it: recover keeps both channels, their schemas and every message of
    /// the complete chunk, and writes metadata.yaml.
    #[test]
    fn a_cut_bag_recovers_with_its_ros_topics() {
        let base = std::env::temp_dir().join(format!("daji-recover-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let (src, cut, out) = (base.join("src"), base.join("cut"), base.join("out"));
        let instr = ChannelSpec {
            daji_topic: "",
            ros_topic: "/daji/instruction",
            ros_type: StringMsg::ROS_TYPE,
            definition: StringMsg::DEFINITION,
        };
        let state = super::super::channel_by_daji_topic("robot_state").unwrap();
        let mut w =
            BagWriter::create_with(&src, vec![state], vec![instr], BagOptions::default()).unwrap();
        let text = super::super::to_cdr(&StringMsg {
            data: "walk forward".into(),
        });
        let robot = {
            use daji_msgs::Message;
            super::super::to_cdr(&daji_msgs::RobotState::zeroed().to_ros())
        };
        for i in 0..10u64 {
            w.write(CHANNELS.len(), 1_000 + i, 1_000 + i, &text)
                .unwrap();
            w.write(state, 1_000 + i, 1_000 + i, &robot).unwrap();
        }
        w.flush().unwrap();
        std::fs::create_dir_all(&cut).unwrap();
        let file = std::fs::read_dir(&src)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|x| x == "mcap"))
            .unwrap();
        std::fs::copy(&file, cut.join("cut_0.mcap")).unwrap();
        w.finish().unwrap();

        assert!(reader::read_file(&cut.join("cut_0.mcap"))
            .unwrap()
            .truncated
            .is_some());
        assert_eq!(recover(&cut, &out).unwrap(), 20);
        assert!(out.join("metadata.yaml").is_file());
        let back = reader::messages(&out).unwrap();
        let instr: Vec<_> = back
            .iter()
            .filter(|m| m.topic == "/daji/instruction")
            .collect();
        assert_eq!(instr.len(), 10);
        assert_eq!(instr[0].ros_type, StringMsg::ROS_TYPE);
        assert_eq!(&*instr[0].definition, StringMsg::DEFINITION);
        assert_eq!(instr[0].data, text);
        assert_eq!(back.len() - instr.len(), 10);
        let _ = std::fs::remove_dir_all(&base);
    }
}

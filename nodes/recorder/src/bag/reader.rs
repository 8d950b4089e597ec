//! Reading bags: a folder (its `metadata.yaml`, or every `*.mcap` in it) or one MCAP file. A
//! file cut short (the recorder was killed) is read up to its last complete record and
//! reported as truncated; anything that is not MCAP is an error naming the file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One message as stored.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub topic: String,
    pub ros_type: String,
    /// The channel's schema as stored (`ros2msg` text), shared by its messages.
    pub definition: std::sync::Arc<str>,
    pub log_ns: u64,
    pub publish_ns: u64,
    pub data: Vec<u8>,
}

/// What one file held.
#[derive(Debug)]
pub struct FileRead {
    pub path: PathBuf,
    pub messages: Vec<BagMessage>,
    /// Why reading stopped early (a truncated or damaged file), if it did.
    pub truncated: Option<String>,
}

#[derive(Debug, thiserror::Error)]
#[error("{path}: {detail}")]
pub struct ReadError {
    pub path: String,
    pub detail: String,
}

fn rerr(p: &Path, d: impl std::fmt::Display) -> ReadError {
    ReadError {
        path: p.display().to_string(),
        detail: d.to_string(),
    }
}

/// The MCAP files of a bag, in order.
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>, ReadError> {
    let meta = std::fs::metadata(path).map_err(|e| rerr(path, e))?;
    if meta.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let yaml = path.join("metadata.yaml");
    let mut files = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&yaml) {
        // relative_file_paths: a list of "    - NAME" lines.
        let mut inside = false;
        for line in text.lines() {
            if line.trim_start().starts_with("relative_file_paths:") {
                inside = true;
                continue;
            }
            if inside {
                match line.trim_start().strip_prefix("- ") {
                    Some(f) if line.starts_with("    ") => files.push(path.join(f.trim())),
                    _ => break,
                }
            }
        }
    }
    // Files written after the last metadata.yaml (a killed recorder) are read too.
    let mut on_disk: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| rerr(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    on_disk.sort_by_key(|p| {
        p.file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.rsplit('_').next())
            .and_then(|n| n.parse::<u64>().ok())
            .unwrap_or(u64::MAX)
    });
    for p in on_disk {
        if !files.contains(&p) {
            files.push(p);
        }
    }
    if files.is_empty() {
        return Err(rerr(
            path,
            "no MCAP files (and no metadata.yaml) in this folder",
        ));
    }
    Ok(files)
}

/// Reads every message of one MCAP file.
pub fn read_file(path: &Path) -> Result<FileRead, ReadError> {
    let bytes = std::fs::read(path).map_err(|e| rerr(path, e))?;
    if bytes.len() < mcap::MAGIC.len() || bytes[..mcap::MAGIC.len()] != *mcap::MAGIC {
        return Err(rerr(path, "not an MCAP file (no MCAP magic at the start)"));
    }
    let complete = bytes.ends_with(mcap::MAGIC);
    let stream = mcap::MessageStream::new_with_options(
        &bytes,
        enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic),
    )
    .map_err(|e| rerr(path, e))?;
    let mut messages = Vec::new();
    let mut truncated = None;
    let mut definitions: BTreeMap<u16, std::sync::Arc<str>> = BTreeMap::new();
    for m in stream {
        match m {
            Ok(m) => messages.push(BagMessage {
                topic: m.channel.topic.clone(),
                ros_type: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                definition: definitions
                    .entry(m.channel.id)
                    .or_insert_with(|| {
                        m.channel
                            .schema
                            .as_ref()
                            .map_or_else(|| "".into(), |s| String::from_utf8_lossy(&s.data).into())
                    })
                    .clone(),
                log_ns: m.log_time,
                publish_ns: m.publish_time,
                data: m.data.into_owned(),
            }),
            Err(e) => {
                truncated = Some(format!("stopped after {} messages: {e}", messages.len()));
                break;
            }
        }
    }
    if truncated.is_none() && !complete {
        truncated = Some(format!(
            "the file has no end (its writer did not finish it); {} messages read",
            messages.len()
        ));
    }
    Ok(FileRead {
        path: path.to_path_buf(),
        messages,
        truncated,
    })
}

/// Per-topic summary of a bag.
#[derive(Debug, Default, Clone)]
pub struct TopicInfo {
    pub ros_type: String,
    pub count: u64,
    pub first_ns: u64,
    pub last_ns: u64,
}

pub struct BagInfo {
    pub files: Vec<(PathBuf, usize, Option<String>)>,
    pub topics: BTreeMap<String, TopicInfo>,
    pub start_ns: u64,
    pub end_ns: u64,
}

pub fn info(path: &Path) -> Result<BagInfo, ReadError> {
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut files = Vec::new();
    let (mut start, mut end) = (u64::MAX, 0u64);
    for f in bag_files(path)? {
        let r = read_file(&f)?;
        for m in &r.messages {
            let t = topics.entry(m.topic.clone()).or_insert_with(|| TopicInfo {
                ros_type: m.ros_type.clone(),
                first_ns: u64::MAX,
                ..Default::default()
            });
            t.count += 1;
            t.first_ns = t.first_ns.min(m.log_ns);
            t.last_ns = t.last_ns.max(m.log_ns);
            start = start.min(m.log_ns);
            end = end.max(m.log_ns);
        }
        files.push((f, r.messages.len(), r.truncated));
    }
    Ok(BagInfo {
        files,
        topics,
        start_ns: if start == u64::MAX { 0 } else { start },
        end_ns: end,
    })
}

/// Every message of a bag in log-time order (files concatenated).
pub fn messages(path: &Path) -> Result<Vec<BagMessage>, ReadError> {
    let mut all = Vec::new();
    for f in bag_files(path)? {
        all.extend(read_file(&f)?.messages);
    }
    all.sort_by_key(|m| m.log_ns);
    Ok(all)
}

//! `metadata.yaml` in rosbag2's format (version 9, as ROS 2 Jazzy writes
//! it), and the offered QoS profiles in the form rosbag2 keeps them (a
//! list of policies, in `metadata.yaml` and as YAML text in each MCAP
//! channel's `offered_qos_profiles`).

use super::{BagError, BagTopic};
use ros2_client::qos::{Durability, History, QosProfile, Reliability};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The file's name in a bag folder.
pub const FILE: &str = "metadata.yaml";
/// rosbag2's metadata format version written.
pub const VERSION: u32 = 9;

/// A duration as rosbag2's QoS writes it; infinite is RMW's
/// `RMW_DURATION_INFINITE` (`{sec: 9223372036, nsec: 854775807}`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct QosTime {
    pub sec: i64,
    pub nsec: u64,
}

impl QosTime {
    pub const INFINITE: Self = Self {
        sec: 9_223_372_036,
        nsec: 854_775_807,
    };

    fn of(d: Option<std::time::Duration>) -> Self {
        d.map_or(Self::INFINITE, |d| Self {
            sec: d.as_secs() as i64,
            nsec: u64::from(d.subsec_nanos()),
        })
    }
}

/// One offered QoS profile, as rosbag2 (metadata version 9) writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QosYaml {
    pub history: String,
    pub depth: usize,
    pub reliability: String,
    pub durability: String,
    pub deadline: QosTime,
    pub lifespan: QosTime,
    pub liveliness: String,
    pub liveliness_lease_duration: QosTime,
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for QosYaml {
    /// rclcpp's default publisher profile: reliable, volatile, keep last 10.
    fn default() -> Self {
        Self {
            history: "keep_last".into(),
            depth: 10,
            reliability: "reliable".into(),
            durability: "volatile".into(),
            deadline: QosTime::INFINITE,
            lifespan: QosTime::INFINITE,
            liveliness: "automatic".into(),
            liveliness_lease_duration: QosTime::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

impl From<&QosProfile> for QosYaml {
    fn from(q: &QosProfile) -> Self {
        let (history, depth) = match q.history {
            History::KeepLast { depth } => ("keep_last", depth),
            History::KeepAll => ("keep_all", 0),
        };
        Self {
            history: history.into(),
            depth,
            reliability: match q.reliability {
                Reliability::BestEffort => "best_effort",
                Reliability::Reliable { .. } => "reliable",
            }
            .into(),
            durability: match q.durability {
                Durability::Volatile => "volatile",
                Durability::TransientLocal => "transient_local",
            }
            .into(),
            deadline: QosTime::of(q.deadline),
            lifespan: QosTime::of(q.lifespan),
            liveliness: "automatic".into(),
            liveliness_lease_duration: QosTime::of(q.liveliness_lease),
            avoid_ros_namespace_conventions: false,
        }
    }
}

impl QosYaml {
    /// Whether the profile keeps samples for late joiners.
    pub fn transient_local(&self) -> bool {
        self.durability == "transient_local"
    }

    /// Whether samples are retransmitted when lost.
    pub fn reliable(&self) -> bool {
        self.reliability == "reliable"
    }
}

/// The YAML text of MCAP's `offered_qos_profiles` channel metadata.
pub fn qos_profiles_text(profiles: &[QosYaml]) -> String {
    serde_norway::to_string(profiles).unwrap_or_default()
}

/// Profiles from that text (none when it does not parse).
pub fn parse_qos_profiles(text: &str) -> Vec<QosYaml> {
    serde_norway::from_str(text).unwrap_or_default()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nanoseconds {
    pub nanoseconds: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SinceEpoch {
    pub nanoseconds_since_epoch: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicMetadata {
    pub name: String,
    #[serde(rename = "type")]
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: Vec<QosYaml>,
    #[serde(default)]
    pub type_description_hash: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TopicCount {
    pub topic_metadata: TopicMetadata,
    pub message_count: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileInfo {
    pub path: String,
    pub starting_time: SinceEpoch,
    pub duration: Nanoseconds,
    pub message_count: u64,
}

/// `rosbag2_bagfile_information`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BagInfo {
    pub version: u32,
    pub storage_identifier: String,
    pub duration: Nanoseconds,
    pub starting_time: SinceEpoch,
    pub message_count: u64,
    pub topics_with_message_count: Vec<TopicCount>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub files: Vec<FileInfo>,
    #[serde(default)]
    pub custom_data: Option<std::collections::BTreeMap<String, String>>,
    #[serde(default)]
    pub ros_distro: String,
}

#[derive(Debug, Serialize, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagInfo,
}

impl BagInfo {
    /// The metadata of one MCAP file `file` holding `topics` (each with its
    /// message count), its messages logged within `bounds` (ns since the
    /// epoch; `None`: no message).
    pub fn new(file: &str, topics: &[(BagTopic, u64)], bounds: Option<(u64, u64)>) -> Self {
        let (start, end) = bounds.unwrap_or((0, 0));
        let message_count = topics.iter().map(|(_, n)| n).sum();
        let starting_time = SinceEpoch {
            nanoseconds_since_epoch: start,
        };
        let duration = Nanoseconds {
            nanoseconds: end - start,
        };
        Self {
            version: VERSION,
            storage_identifier: "mcap".into(),
            duration,
            starting_time,
            message_count,
            topics_with_message_count: topics
                .iter()
                .map(|(t, n)| TopicCount {
                    topic_metadata: TopicMetadata {
                        name: t.name.clone(),
                        type_name: t.type_name.clone(),
                        serialization_format: "cdr".into(),
                        offered_qos_profiles: vec![t.qos.clone()],
                        type_description_hash: t.type_hash.clone(),
                    },
                    message_count: *n,
                })
                .collect(),
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec![file.to_string()],
            files: vec![FileInfo {
                path: file.to_string(),
                starting_time,
                duration,
                message_count,
            }],
            custom_data: None,
            ros_distro: "jazzy".into(),
        }
    }

    /// Writes `DIR/metadata.yaml` (through a temporary file, renamed).
    pub fn write(&self, dir: &Path) -> Result<(), BagError> {
        let path = dir.join(FILE);
        let text = serde_norway::to_string(&MetadataFile {
            rosbag2_bagfile_information: self.clone(),
        })
        .map_err(|e| BagError::Metadata {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let tmp = dir.join(format!("{FILE}.tmp"));
        std::fs::write(&tmp, text).map_err(super::io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(super::io(&path))
    }

    /// `DIR/metadata.yaml`, or `None` when the folder has none.
    pub fn read(dir: &Path) -> Result<Option<Self>, BagError> {
        let path = dir.join(FILE);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(super::io(&path))?;
        let file: MetadataFile = serde_norway::from_str(&text).map_err(|e| BagError::Metadata {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        Ok(Some(file.rosbag2_bagfile_information))
    }
}

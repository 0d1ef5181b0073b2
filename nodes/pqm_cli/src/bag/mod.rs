//! rosbag2 bags in MCAP storage, as `ros2 bag record --storage mcap`
//! writes them: a folder `DIR` holding `DIR_0.mcap` (MCAP profile `ros2`,
//! schemas in `ros2msg` encoding with their dependencies, messages as CDR
//! with log and publish times, each channel's offered QoS and type hash in
//! its metadata) and `metadata.yaml` (rosbag2's format, version 9).
//!
//! `pqm record` ([`record`]) writes them from the live suite, `pqm bag
//! info | play | recover` ([`play`], [`info`]) read them, and `pqm train
//! --from-bag` learns from the episodes a bag holds. The MCAP container is
//! the `mcap` crate's; this module adds rosbag2's conventions.

pub mod episodes;
pub mod info;
pub mod metadata;
pub mod play;
pub mod record;
pub mod types;

use metadata::{BagInfo, QosYaml, TopicMetadata};
use pqm_msgs::type_hash;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Why a bag could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{0} does not exist")]
    Missing(PathBuf),
    #[error("{0} is not a bag: no metadata.yaml and no .mcap file in it")]
    NotABag(PathBuf),
    #[error("{0} already exists and is not empty: choose a new folder (nothing was written)")]
    Exists(PathBuf),
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path}: unreadable metadata.yaml: {reason}")]
    Metadata { path: PathBuf, reason: String },
    #[error("{path}: MCAP: {reason}")]
    Mcap { path: PathBuf, reason: String },
    #[error("type `{0}` cannot be recorded or played: pqm knows the suite's types (pqm_msgs/*, sensor_msgs/JointState, Image, CameraInfo, tf2_msgs/TFMessage, visualization_msgs/MarkerArray, diagnostic_msgs/DiagnosticArray, rosgraph_msgs/Clock, std_msgs/String)")]
    UnknownType(String),
    #[error("topic `{topic}` is not in the bag (it holds {holds})")]
    UnknownTopic { topic: String, holds: String },
    #[error("topic `{topic}`: the bag's `{ty}` has type hash {bag}, pqm's has {ours}: another definition of the type, refused")]
    SchemaMismatch {
        topic: String,
        ty: String,
        bag: String,
        ours: String,
    },
    #[error("cannot encode {0}: {1}")]
    Encode(String, String),
    #[error("cannot decode a {0} from the bag: {1}")]
    Decode(String, String),
    #[error("DDS: {0}")]
    Dds(String),
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> BagError + '_ {
    move |e| BagError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn mcap_error(path: &Path) -> impl Fn(mcap::McapError) -> BagError + '_ {
    move |e| BagError::Mcap {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The storage file of bag `dir`: `DIR/DIR_0.mcap`.
pub fn storage_file_name(dir: &Path) -> String {
    let stem = dir
        .file_name()
        .map_or("bag".into(), |n| n.to_string_lossy().into_owned());
    format!("{stem}_0.mcap")
}

/// A topic of a bag: what `metadata.yaml` and the MCAP channel say of it.
#[derive(Debug, Clone, PartialEq)]
pub struct BagTopic {
    /// The topic's full name (`/pqm/state`).
    pub name: String,
    /// `package/msg/Type`.
    pub type_name: String,
    pub qos: QosYaml,
    /// REP 2011 type hash (`RIHS01_...`) as the bag states it.
    pub type_hash: String,
    /// The type's `ros2msg` definition the bag carries (empty when unknown).
    pub definition: String,
}

impl BagTopic {
    /// A topic of `type_name` (`package/Type`) offered with `qos`; its
    /// type hash from pqm's type descriptions.
    pub fn new(
        name: &str,
        type_name: &str,
        qos: &ros2_client::qos::QosProfile,
    ) -> Result<Self, BagError> {
        let type_name = types::ros_type_name(type_name);
        let unknown = |_| BagError::UnknownType(type_name.clone());
        let registry = type_hash::registry();
        Ok(Self {
            name: name.to_string(),
            qos: QosYaml::from(qos),
            type_hash: registry.hash(&type_name).map_err(unknown)?,
            definition: registry.ros2msg(&type_name).map_err(unknown)?,
            type_name,
        })
    }
}

impl BagTopic {
    /// A topic as `metadata.yaml` lists it.
    fn listed(t: &TopicMetadata) -> Self {
        Self {
            name: t.name.clone(),
            type_name: t.type_name.clone(),
            qos: t.offered_qos_profiles.first().cloned().unwrap_or_default(),
            type_hash: t.type_description_hash.clone(),
            definition: String::new(),
        }
    }
}

/// An open bag being written: messages go into the MCAP file as they
/// come, chunk by chunk; [`BagWriter::finish`] closes it and writes
/// `metadata.yaml`.
pub struct BagWriter {
    dir: PathBuf,
    file_name: String,
    mcap: mcap::Writer<BufWriter<File>>,
    topics: Vec<(BagTopic, u16, u64)>,
    bounds: Option<(u64, u64)>,
    sequence: u32,
}

/// What a closed bag holds.
#[derive(Debug, Clone, PartialEq)]
pub struct BagSummary {
    pub info: BagInfo,
    /// Bytes of the MCAP file.
    pub bytes: u64,
}

impl BagWriter {
    /// Creates bag folder `dir` (refused when it exists and is not empty).
    pub fn create(dir: &Path) -> Result<Self, BagError> {
        if dir.exists() && std::fs::read_dir(dir).map_err(io(dir))?.next().is_some() {
            return Err(BagError::Exists(dir.to_path_buf()));
        }
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        Self::create_in(dir, &dir.join(storage_file_name(dir)))
    }

    /// A writer of MCAP file `storage` inside the existing folder `dir`.
    /// Chunks of 256 KiB, uncompressed: a killed recorder loses at most the
    /// chunk being filled (and [`Self::flush`] closes chunks sooner).
    fn create_in(dir: &Path, storage: &Path) -> Result<Self, BagError> {
        let file = File::create(storage).map_err(io(storage))?;
        let mcap = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("pqm {}", env!("CARGO_PKG_VERSION")))
            .compression(None)
            .chunk_size(Some(256 * 1024))
            .create(BufWriter::new(file))
            .map_err(mcap_error(storage))?;
        let file_name = storage.file_name().map_or_else(
            || storage_file_name(dir),
            |n| n.to_string_lossy().into_owned(),
        );
        Ok(Self {
            dir: dir.to_path_buf(),
            file_name,
            mcap,
            topics: Vec::new(),
            bounds: None,
            sequence: 0,
        })
    }

    fn path(&self) -> PathBuf {
        self.dir.join(&self.file_name)
    }

    /// Adds a topic; its index is what [`Self::write`] takes.
    pub fn add_topic(&mut self, topic: BagTopic) -> Result<usize, BagError> {
        let path = self.path();
        let schema_id = self
            .mcap
            .add_schema(&topic.type_name, "ros2msg", topic.definition.as_bytes())
            .map_err(mcap_error(&path))?;
        let metadata = BTreeMap::from([
            (
                "offered_qos_profiles".to_string(),
                metadata::qos_profiles_text(std::slice::from_ref(&topic.qos)),
            ),
            ("topic_type_hash".to_string(), topic.type_hash.clone()),
        ]);
        let channel = self
            .mcap
            .add_channel(schema_id, &topic.name, "cdr", &metadata)
            .map_err(mcap_error(&path))?;
        self.topics.push((topic, channel, 0));
        Ok(self.topics.len() - 1)
    }

    /// Writes one message of topic `index`: `data` its CDR bytes,
    /// `log_ns` when it was received and `publish_ns` when it was sent
    /// (ns since the epoch).
    pub fn write(
        &mut self,
        index: usize,
        log_ns: u64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        let path = self.path();
        let (_, channel_id, count) = &mut self.topics[index];
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: *channel_id,
            sequence: self.sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        };
        self.mcap
            .write_to_known_channel(&header, data)
            .map_err(mcap_error(&path))?;
        *count += 1;
        self.bounds = Some(match self.bounds {
            None => (log_ns, log_ns),
            Some((a, b)) => (a.min(log_ns), b.max(log_ns)),
        });
        Ok(())
    }

    /// Ends the chunk being written and puts it on disk, so that a killed
    /// recorder loses no more than what came after.
    pub fn flush(&mut self) -> Result<(), BagError> {
        let path = self.path();
        self.mcap.flush().map_err(mcap_error(&path))
    }

    /// Closes the MCAP file (summary and index) and writes `metadata.yaml`.
    pub fn finish(mut self) -> Result<BagSummary, BagError> {
        let path = self.path();
        self.mcap.finish().map_err(mcap_error(&path))?;
        let topics: Vec<(BagTopic, u64)> =
            self.topics.into_iter().map(|(t, _, n)| (t, n)).collect();
        let info = BagInfo::new(&self.file_name, &topics, self.bounds);
        info.write(&self.dir)?;
        let bytes = std::fs::metadata(&path).map_err(io(&path))?.len();
        Ok(BagSummary { info, bytes })
    }
}

/// A message read from a bag.
#[derive(Debug, Clone)]
pub struct BagMessage {
    /// Index into [`Bag::topics`].
    pub topic: usize,
    pub log_ns: u64,
    pub publish_ns: u64,
    pub data: Vec<u8>,
}

/// A bag read whole: its topics and messages in the order written.
#[derive(Debug)]
pub struct Bag {
    pub dir: PathBuf,
    pub storage: PathBuf,
    /// `metadata.yaml`, when the bag has one (a killed recorder's has not).
    pub info: Option<BagInfo>,
    pub topics: Vec<BagTopic>,
    pub messages: Vec<BagMessage>,
    /// Why reading stopped before the file's end (a truncated file), if it did.
    pub truncated: Option<String>,
}

impl Bag {
    /// Reads bag folder `dir` (or, given an `.mcap` file, that file).
    pub fn open(dir: &Path) -> Result<Self, BagError> {
        if !dir.exists() {
            return Err(BagError::Missing(dir.to_path_buf()));
        }
        let (dir, storage) = storage_of(dir)?;
        let info = metadata::BagInfo::read(&dir)?;
        let bytes = std::fs::read(&storage).map_err(io(&storage))?;
        let (topics, messages, truncated) = read_mcap(&bytes, &storage, info.as_ref())?;
        Ok(Self {
            dir,
            storage,
            info,
            topics,
            messages,
            truncated,
        })
    }

    /// Index of topic `name` (with or without its leading `/`).
    pub fn topic(&self, name: &str) -> Result<usize, BagError> {
        let bare = name.trim_start_matches('/');
        self.topics
            .iter()
            .position(|t| t.name.trim_start_matches('/') == bare)
            .ok_or_else(|| BagError::UnknownTopic {
                topic: name.to_string(),
                holds: self
                    .topics
                    .iter()
                    .map(|t| t.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Refuses a topic whose recorded type differs from pqm's own
    /// definition of that type: the REP 2011 hash of the definition the
    /// bag carries (else the hash it states) against pqm's.
    pub fn check_schema(&self, index: usize) -> Result<(), BagError> {
        let t = &self.topics[index];
        let ours = type_hash::registry()
            .hash(&t.type_name)
            .map_err(|_| BagError::UnknownType(t.type_name.clone()))?;
        let bag = match t.definition.is_empty() {
            true => t.type_hash.clone(),
            false => type_hash::Registry::from_ros2msg(&t.type_name, &t.definition)
                .hash(&t.type_name)
                .unwrap_or_else(|e| format!("none ({e})")),
        };
        if bag != ours {
            return Err(BagError::SchemaMismatch {
                topic: t.name.clone(),
                ty: t.type_name.clone(),
                bag,
                ours,
            });
        }
        Ok(())
    }
}

/// The bag folder and its MCAP file, for a folder or an `.mcap` path.
fn storage_of(path: &Path) -> Result<(PathBuf, PathBuf), BagError> {
    if path.is_file() {
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        return Ok((dir, path.to_path_buf()));
    }
    let named = path.join(storage_file_name(path));
    if named.is_file() {
        return Ok((path.to_path_buf(), named));
    }
    let mut mcaps: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(io(path))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    mcaps.sort();
    match mcaps.into_iter().next() {
        Some(m) => Ok((path.to_path_buf(), m)),
        None => Err(BagError::NotABag(path.to_path_buf())),
    }
}

type Contents = (Vec<BagTopic>, Vec<BagMessage>, Option<String>);

/// The topics and messages of an MCAP file, up to the first damaged record
/// (a file cut short by a killed recorder ends in a partial chunk).
fn read_mcap(bytes: &[u8], path: &Path, info: Option<&BagInfo>) -> Result<Contents, BagError> {
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let stream = mcap::MessageStream::new_with_options(bytes, options).map_err(mcap_error(path))?;
    // metadata.yaml's topics first, in its order (those without messages
    // included); channels not listed there join as their messages come.
    let mut topics: Vec<BagTopic> = info.map_or_else(Vec::new, |i| {
        i.topics_with_message_count
            .iter()
            .map(|t| BagTopic::listed(&t.topic_metadata))
            .collect()
    });
    let mut by_channel: BTreeMap<u16, usize> = BTreeMap::new();
    let mut messages = Vec::new();
    let mut truncated = None;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                truncated = Some(e.to_string());
                break;
            }
        };
        let index = *by_channel.entry(m.channel.id).or_insert_with(|| {
            let topic = topic_of_channel(&m.channel, info);
            let listed = topics
                .iter()
                .position(|t| t.name == topic.name && t.type_name == topic.type_name);
            match listed {
                // The channel's definition completes metadata.yaml's entry.
                Some(k) => {
                    topics[k] = topic;
                    k
                }
                None => {
                    topics.push(topic);
                    topics.len() - 1
                }
            }
        });
        messages.push(BagMessage {
            topic: index,
            log_ns: m.log_time,
            publish_ns: m.publish_time,
            data: m.data.into_owned(),
        });
    }
    Ok((topics, messages, truncated))
}

/// A channel's topic: its type from the schema, QoS and hash from the
/// channel's metadata (else `metadata.yaml`'s entry).
fn topic_of_channel(c: &mcap::Channel, info: Option<&BagInfo>) -> BagTopic {
    let listed: Option<&TopicMetadata> = info.and_then(|i| {
        i.topics_with_message_count
            .iter()
            .map(|t| &t.topic_metadata)
            .find(|t| t.name == c.topic)
    });
    let type_name = c
        .schema
        .as_ref()
        .map(|s| s.name.clone())
        .or_else(|| listed.map(|t| t.type_name.clone()))
        .unwrap_or_default();
    let qos = c
        .metadata
        .get("offered_qos_profiles")
        .and_then(|text| metadata::parse_qos_profiles(text).into_iter().next())
        .or_else(|| listed.and_then(|t| t.offered_qos_profiles.first().cloned()))
        .unwrap_or_default();
    let type_hash = c
        .metadata
        .get("topic_type_hash")
        .cloned()
        .or_else(|| listed.map(|t| t.type_description_hash.clone()))
        .unwrap_or_default();
    let definition = c.schema.as_ref().map_or_else(String::new, |s| {
        String::from_utf8_lossy(&s.data).into_owned()
    });
    BagTopic {
        name: c.topic.clone(),
        type_name,
        qos,
        type_hash,
        definition,
    }
}

/// Rewrites a bag whose MCAP file was cut short (a killed recorder): what
/// the complete chunks hold goes into a new, closed MCAP file (the damaged
/// one kept beside it as `.damaged`), and `metadata.yaml` is written from
/// it. Returns the recovered bag's summary and why the old file ended.
pub fn recover(dir: &Path) -> Result<(BagSummary, Option<String>), BagError> {
    let bag = Bag::open(dir)?;
    let damaged = bag.storage.with_extension("mcap.damaged");
    std::fs::rename(&bag.storage, &damaged).map_err(io(&bag.storage))?;
    let _ = std::fs::remove_file(bag.dir.join(metadata::FILE));
    let mut writer = BagWriter::create_in(&bag.dir, &bag.storage)?;
    let mut indices = Vec::new();
    for t in &bag.topics {
        let mut t = t.clone();
        if t.definition.is_empty() {
            // Listed in metadata.yaml with no message: pqm's definition.
            t.definition = type_hash::registry()
                .ros2msg(&t.type_name)
                .map_err(|_| BagError::UnknownType(t.type_name.clone()))?;
        }
        indices.push(writer.add_topic(t)?);
    }
    for m in &bag.messages {
        writer.write(indices[m.topic], m.log_ns, m.publish_ns, &m.data)?;
    }
    Ok((writer.finish()?, bag.truncated))
}

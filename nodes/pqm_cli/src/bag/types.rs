//! The message types a bag can hold: each known Rust message type as a
//! pair of type-erased endpoints, a tap that takes samples as CDR bytes
//! (recording) and a spout that publishes CDR bytes (playback).
//!
//! Samples are decoded into the Rust type and encoded again as CDR
//! (little-endian, with the 4-byte encapsulation header rosbag2 keeps), so
//! only types this crate knows can be recorded; a topic of another type is
//! reported and left out.

use super::BagError;
use byteorder::LittleEndian;
use pqm_msgs::Message;
use pqm_nodes::runtime::node::RosNode;
use pqm_nodes::{Publisher, Subscription};
use ros2_client::qos::QosProfile;

/// CDR, little-endian: the encapsulation header of every recorded message.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A recorded sample: its CDR bytes, when the writer sent it (ns since
/// the epoch; `None` when the writer gave no time), and the writer's
/// identity and sequence number (gaps are samples lost on the way).
pub struct Sample {
    pub data: Vec<u8>,
    pub sent_ns: Option<u64>,
    pub writer: ros2_client::Gid,
    pub sequence: i64,
}

/// Takes a topic's samples as CDR bytes.
pub trait Tap {
    /// The next waiting sample, if any (never blocks).
    fn take(&self) -> Result<Option<Sample>, BagError>;
}

/// Publishes CDR bytes on a topic.
pub trait Spout {
    fn publish(&self, cdr: &[u8]) -> Result<(), BagError>;
}

struct TypedTap<M: Message>(Subscription<M>);

impl<M: Message> Tap for TypedTap<M> {
    fn take(&self) -> Result<Option<Sample>, BagError> {
        match self.0.take() {
            Ok(None) => Ok(None),
            Ok(Some((m, info))) => Ok(Some(Sample {
                data: encode(&m)?,
                sent_ns: info
                    .source_timestamp()
                    .and_then(|t| u64::try_from(t.to_nanos()).ok()),
                writer: info.publisher_gid(),
                sequence: info.sequence_number(),
            })),
            Err(e) => Err(BagError::Dds(format!("{}: {e:?}", M::full_name()))),
        }
    }
}

struct TypedSpout<M: Message>(Publisher<M>);

impl<M: Message> Spout for TypedSpout<M> {
    fn publish(&self, cdr: &[u8]) -> Result<(), BagError> {
        self.0
            .publish(decode::<M>(cdr)?)
            .map_err(|e| BagError::Dds(format!("publishing {}: {e}", M::full_name())))
    }
}

/// `m` as rosbag2 stores it: the CDR encapsulation header, then the body.
pub fn encode<M: Message>(m: &M) -> Result<Vec<u8>, BagError> {
    let body = cdr_encoding::to_vec::<M, LittleEndian>(m)
        .map_err(|e| BagError::Encode(M::full_name(), e.to_string()))?;
    let mut out = Vec::with_capacity(4 + body.len());
    out.extend_from_slice(&CDR_LE);
    out.extend_from_slice(&body);
    Ok(out)
}

/// A message of type `M` from its stored CDR bytes.
pub fn decode<M: Message>(cdr: &[u8]) -> Result<M, BagError> {
    let bad = |why: String| BagError::Decode(M::full_name(), why);
    match cdr {
        [0x00, 0x01, _, _, body @ ..] => cdr_encoding::from_bytes::<M, LittleEndian>(body)
            .map(|(m, _)| m)
            .map_err(|e| bad(e.to_string())),
        [a, b, ..] => Err(bad(format!(
            "encapsulation {a:#04x} {b:#04x}: only little-endian CDR is read"
        ))),
        _ => Err(bad(format!("{} bytes, no CDR header", cdr.len()))),
    }
}

/// One known type's endpoints.
struct Kind {
    /// `package/Type`, as topics name it.
    name: fn() -> String,
    tap: fn(&mut RosNode, &str, &QosProfile) -> anyhow::Result<Box<dyn Tap>>,
    spout: fn(&mut RosNode, &str, &QosProfile) -> anyhow::Result<Box<dyn Spout>>,
}

fn kind<M: Message>() -> Kind {
    Kind {
        name: M::full_name,
        tap: |node, topic, qos| {
            Ok(Box::new(TypedTap(
                node.subscription_named::<M>(topic, qos)?,
            )))
        },
        spout: |node, topic, qos| Ok(Box::new(TypedSpout(node.publisher_named::<M>(topic, qos)?))),
    }
}

/// Every recordable type.
fn kinds() -> Vec<Kind> {
    use pqm_msgs::*;
    vec![
        kind::<msg::Goal>(),
        kind::<msg::State>(),
        kind::<msg::Target>(),
        kind::<msg::Action>(),
        kind::<msg::TransitionBatch>(),
        kind::<msg::WeightsChunk>(),
        kind::<rosgraph_msgs::Clock>(),
        kind::<sensor_msgs::JointState>(),
        kind::<sensor_msgs::Image>(),
        kind::<sensor_msgs::CameraInfo>(),
        kind::<diagnostic_msgs::DiagnosticArray>(),
        kind::<tf2_msgs::TFMessage>(),
        kind::<visualization_msgs::MarkerArray>(),
        kind::<std_msgs::String>(),
    ]
}

fn find(type_name: &str) -> Result<Kind, BagError> {
    kinds()
        .into_iter()
        .find(|k| (k.name)() == type_name)
        .ok_or_else(|| BagError::UnknownType(type_name.to_string()))
}

/// Whether `type_name` (`package/Type`) can be recorded and played.
pub fn known(type_name: &str) -> bool {
    find(type_name).is_ok()
}

/// A reader of `topic`, of type `type_name` (`package/Type`), taking CDR
/// bytes.
pub fn tap(
    node: &mut RosNode,
    topic: &str,
    type_name: &str,
    qos: &QosProfile,
) -> anyhow::Result<Box<dyn Tap>> {
    (find(type_name)?.tap)(node, topic, qos)
}

/// A writer on `topic`, of type `type_name`, publishing CDR bytes.
pub fn spout(
    node: &mut RosNode,
    topic: &str,
    type_name: &str,
    qos: &QosProfile,
) -> anyhow::Result<Box<dyn Spout>> {
    (find(type_name)?.spout)(node, topic, qos)
}

/// `package/msg/Type` (as bags and hashes name types) of `package/Type`.
pub fn ros_type_name(type_name: &str) -> String {
    match type_name.split_once('/') {
        Some((package, name)) if !name.contains('/') => format!("{package}/msg/{name}"),
        _ => type_name.to_string(),
    }
}

/// `package/Type` of `package/msg/Type`.
pub fn short_type_name(type_name: &str) -> String {
    type_name.replacen("/msg/", "/", 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use pqm_msgs::msg::Goal;

    #[test]
    fn a_message_survives_encoding_and_bad_bytes_are_named() {
        let goal = Goal {
            task: "push".into(),
            values: vec![1.25, 0.8, 0.42],
            ..Goal::default()
        };
        let cdr = encode(&goal).unwrap();
        assert_eq!(&cdr[..4], &CDR_LE);
        assert_eq!(decode::<Goal>(&cdr).unwrap(), goal);
        assert!(matches!(
            decode::<Goal>(&[0x00, 0x00, 0, 0, 1]),
            Err(BagError::Decode(..))
        ));
        assert!(matches!(
            decode::<Goal>(&cdr[..9]),
            Err(BagError::Decode(..))
        ));
        assert!(known("pqm_msgs/State") && !known("rcl_interfaces/Log"));
        assert_eq!(
            ros_type_name("tf2_msgs/TFMessage"),
            "tf2_msgs/msg/TFMessage"
        );
    }
}

//! ROS 2 type hashes (REP 2011, `RIHS01_<sha256>`), computed from type
//! descriptions as `rosidl_generator_type_description` does, and the
//! USER_DATA (`typehash=...;`) every endpoint sends so that Iron-and-later
//! tools (`ros2 topic info -v`, rmw_cyclonedds' matching) see its type.
//!
//! A description is a type's fields with their ROS types, as a `.msg` file
//! writes them. The suite's own types and the standard ones it has as Rust
//! types come from [`crate::Message::fields`]; the types only ros2-client
//! uses on the wire (parameters, `/rosout`, `ros_discovery_info`, the
//! parameter services) from their upstream `.msg`/`.srv` text in
//! [`crate::definitions`]. The hash covers a type and every type it refers
//! to, so all of them must be known.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt::Write as _;
use std::sync::OnceLock;

use sha2::{Digest, Sha256};

/// Why a type hash could not be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TypeHashError {
    /// A type, or one it refers to, has no description.
    #[error("no type description of `{0}` (needed for the type hash of `{1}`)")]
    Unknown(String, String),
    /// A field's type is not a ROS type.
    #[error("`{ty}` (field `{field}` of `{owner}`) is not a ROS field type")]
    BadFieldType {
        owner: String,
        field: String,
        ty: String,
    },
    /// An `.action` text without exactly three sections.
    #[error("`{action}`: an action has goal, result and feedback sections between `---` lines, found {sections} sections")]
    BadAction { action: String, sections: usize },
}

/// `type_description_interfaces/msg/FieldType` ids of the base types.
fn base_type_id(name: &str) -> Option<u8> {
    Some(match name {
        "int8" => 2,
        // `.msg` `char` is IDL `uint8`.
        "uint8" | "char" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        "wstring" => 18,
        _ => return None,
    })
}

const NESTED_TYPE: u8 = 1;
const BOUNDED_STRING: u8 = 21;
const BOUNDED_WSTRING: u8 = 22;
/// Added to a type id for `T[N]`, `T[<=N]` and `T[]`.
const ARRAY: u8 = 48;
const BOUNDED_SEQUENCE: u8 = 96;
const UNBOUNDED_SEQUENCE: u8 = 144;

/// One field's type as the description records it.
#[derive(Debug, Clone, PartialEq)]
struct FieldType {
    type_id: u8,
    capacity: u64,
    string_capacity: u64,
    nested_type_name: String,
}

/// `pkg/Name` or `Name` (in `owner_package`) as `pkg/msg/Name`; names that
/// already say `pkg/msg/` or `pkg/srv/` stay.
fn qualified(name: &str, owner_package: &str) -> String {
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, kind, n] => format!("{pkg}/{kind}/{n}"),
        [pkg, n] => format!("{pkg}/msg/{n}"),
        _ => format!("{owner_package}/msg/{name}"),
    }
}

/// Parses a `.msg` field type (`float64[9]`, `string<=8`, `Point[]`,
/// `std_msgs/Header`, `Range[<=1]`).
fn parse_field_type(ty: &str, owner_package: &str) -> Option<FieldType> {
    let (base, offset, capacity) = match ty.find('[') {
        None => (ty, 0, 0),
        Some(i) => {
            let inside = ty[i + 1..].strip_suffix(']')?;
            let base = &ty[..i];
            if inside.is_empty() {
                (base, UNBOUNDED_SEQUENCE, 0)
            } else if let Some(n) = inside.strip_prefix("<=") {
                (base, BOUNDED_SEQUENCE, n.parse().ok()?)
            } else {
                (base, ARRAY, inside.parse().ok()?)
            }
        }
    };
    let (type_id, string_capacity, nested_type_name) = if let Some((s, n)) = base.split_once("<=") {
        let id = match s {
            "string" => BOUNDED_STRING,
            "wstring" => BOUNDED_WSTRING,
            _ => return None,
        };
        (id, n.parse().ok()?, String::new())
    } else if let Some(id) = base_type_id(base) {
        (id, 0, String::new())
    } else if base
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        && base.chars().next()?.is_ascii_alphabetic()
    {
        (NESTED_TYPE, 0, qualified(base, owner_package))
    } else {
        return None;
    };
    Some(FieldType {
        type_id: type_id + offset,
        capacity,
        string_capacity,
        nested_type_name,
    })
}

/// Descriptions of named types (`pkg/msg/Name`, `pkg/srv/Name_Request`, ...):
/// their fields as `(name, ROS type)` in declaration order.
#[derive(Debug, Default, Clone)]
pub struct Registry {
    types: BTreeMap<String, Vec<(String, String)>>,
}

impl Registry {
    /// Adds a type from its fields (`(name, ROS type)`).
    pub fn add_fields(&mut self, full_name: &str, fields: Vec<(String, String)>) {
        // ROS gives an empty structure one placeholder member.
        let fields = if fields.is_empty() {
            vec![(
                "structure_needs_at_least_one_member".to_string(),
                "uint8".to_string(),
            )]
        } else {
            fields
        };
        self.types.insert(full_name.to_string(), fields);
    }

    /// Adds a type from the text of its `.msg` file (constants and comments
    /// are left out, as they are from the hash).
    pub fn add_msg(&mut self, full_name: &str, text: &str) {
        self.add_fields(full_name, msg_fields(text));
    }

    /// Adds a [`crate::Message`] type.
    pub fn add<M: crate::Message>(&mut self) {
        let fields = M::fields()
            .into_iter()
            .map(|(n, t)| (n.to_string(), t))
            .collect();
        self.add_fields(&format!("{}/msg/{}", M::PACKAGE, M::NAME), fields);
    }

    /// Adds a service `pkg/srv/Name` from its request and response fields,
    /// with the `_Request`, `_Response` and `_Event` types ROS generates.
    pub fn add_srv(&mut self, full_name: &str, request: &str, response: &str) {
        // Unqualified nested types are the package's messages, as for any
        // type of the package (`parse_field_type`).
        self.add_srv_fields(full_name, msg_fields(request), msg_fields(response));
    }

    /// Adds a service from its request and response fields (see [`Self::add_srv`]).
    fn add_srv_fields(
        &mut self,
        full_name: &str,
        request: Vec<(String, String)>,
        response: Vec<(String, String)>,
    ) {
        let req = format!("{full_name}_Request");
        let resp = format!("{full_name}_Response");
        let event = format!("{full_name}_Event");
        self.add_fields(&req, request);
        self.add_fields(&resp, response);
        self.add_fields(
            &event,
            vec![
                ("info".into(), "service_msgs/msg/ServiceEventInfo".into()),
                ("request".into(), format!("{req}[<=1]")),
                ("response".into(), format!("{resp}[<=1]")),
            ],
        );
        self.add_fields(
            full_name,
            vec![
                ("request_message".into(), req),
                ("response_message".into(), resp),
                ("event_message".into(), event),
            ],
        );
    }

    /// Adds an action `pkg/action/Name` from the text of its `.action`
    /// file (goal, result and feedback sections between `---` lines), with
    /// the types rosidl generates for it: `_Goal`, `_Result`, `_Feedback`,
    /// the services `_SendGoal` and `_GetResult`, `_FeedbackMessage`, and
    /// the action itself, which refers to all six.
    pub fn add_action(&mut self, full_name: &str, text: &str) -> Result<(), TypeHashError> {
        let lines: Vec<&str> = text.lines().collect();
        let parts: Vec<String> = lines
            .split(|l| l.trim() == "---")
            .map(|section| section.join("\n"))
            .collect();
        if parts.len() != 3 {
            return Err(TypeHashError::BadAction {
                action: full_name.to_string(),
                sections: parts.len(),
            });
        }
        let uuid = || {
            (
                "goal_id".to_string(),
                "unique_identifier_msgs/msg/UUID".to_string(),
            )
        };
        let part = |suffix: &str| format!("{full_name}_{suffix}");
        for (suffix, body) in ["Goal", "Result", "Feedback"].iter().zip(&parts) {
            self.add_fields(&part(suffix), msg_fields(body));
        }
        self.add_srv_fields(
            &part("SendGoal"),
            vec![uuid(), ("goal".into(), part("Goal"))],
            vec![
                ("accepted".into(), "bool".into()),
                ("stamp".into(), "builtin_interfaces/msg/Time".into()),
            ],
        );
        self.add_srv_fields(
            &part("GetResult"),
            vec![uuid()],
            vec![
                ("status".into(), "int8".into()),
                ("result".into(), part("Result")),
            ],
        );
        self.add_fields(
            &part("FeedbackMessage"),
            vec![uuid(), ("feedback".into(), part("Feedback"))],
        );
        let field = |name: &str, suffix: &str| (name.to_string(), part(suffix));
        self.add_fields(
            full_name,
            vec![
                field("goal", "Goal"),
                field("result", "Result"),
                field("feedback", "Feedback"),
                field("send_goal_service", "SendGoal"),
                field("get_result_service", "GetResult"),
                field("feedback_message", "FeedbackMessage"),
            ],
        );
        Ok(())
    }

    /// The names of every described type.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.types.keys().map(String::as_str)
    }

    /// The definition of `full_name` as rosbag2 stores it in a bag (the
    /// MCAP schema encoding `ros2msg`): its fields as `.msg` lines, then
    /// each type it refers to (sorted) after a line of 80 `=` and
    /// `MSG: pkg/Name`. Constants and comments are not kept by the
    /// registry, so they are not in it; readers decode the same.
    pub fn ros2msg(&self, full_name: &str) -> Result<String, TypeHashError> {
        let mut referenced = BTreeSet::new();
        self.collect_referenced(full_name, full_name, &mut referenced)?;
        referenced.remove(full_name);
        let text = |name: &str| -> String {
            self.types[name]
                .iter()
                .map(|(field, ty)| format!("{} {field}\n", ty.replace("/msg/", "/")))
                .collect()
        };
        let mut out = text(full_name);
        for name in &referenced {
            let _ = write!(
                out,
                "{}\nMSG: {}\n{}",
                "=".repeat(80),
                name.replace("/msg/", "/"),
                text(name)
            );
        }
        Ok(out)
    }

    /// The types a `ros2msg` definition text (as [`Self::ros2msg`] writes
    /// it, or a bag recorded elsewhere) declares: the main type as
    /// `full_name`, each `MSG: pkg/Name` section as `pkg/msg/Name`.
    pub fn from_ros2msg(full_name: &str, text: &str) -> Self {
        let mut r = Self::default();
        let mut sections = text.split("\nMSG: ");
        let main = sections.next().unwrap_or_default();
        r.add_msg(full_name, main.trim_end_matches(['=', '\n']));
        for section in sections {
            let (name, body) = section.split_once('\n').unwrap_or((section, ""));
            let body = body.trim_end_matches(['=', '\n']);
            let name = name.trim();
            let qualified = match name.split_once('/') {
                Some((pkg, n)) if !n.contains('/') => format!("{pkg}/msg/{n}"),
                _ => name.to_string(),
            };
            r.add_msg(&qualified, body);
        }
        r
    }

    /// The type hash of `full_name` (`RIHS01_` and 64 hex digits).
    pub fn hash(&self, full_name: &str) -> Result<String, TypeHashError> {
        let json = self.hashable_json(full_name)?;
        let digest = Sha256::digest(json.as_bytes());
        let mut out = String::from("RIHS01_");
        for b in digest {
            let _ = write!(out, "{b:02x}");
        }
        Ok(out)
    }

    /// The JSON text REP 2011 hashes: the type's description and those of
    /// every type it refers to (sorted by name), without default values,
    /// written as Python's `json.dumps` with `separators=(', ', ': ')`.
    fn hashable_json(&self, full_name: &str) -> Result<String, TypeHashError> {
        let mut referenced = BTreeSet::new();
        self.collect_referenced(full_name, full_name, &mut referenced)?;
        referenced.remove(full_name);
        let described = |name: &str| -> Result<String, TypeHashError> {
            let parts: Vec<String> = self
                .field_types(name, full_name)?
                .into_iter()
                .map(|(field, t)| format!(
                    "{{\"name\": \"{field}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": \"{}\"}}}}",
                    t.type_id, t.capacity, t.string_capacity, t.nested_type_name
                ))
                .collect();
            Ok(format!(
                "{{\"type_name\": \"{name}\", \"fields\": [{}]}}",
                parts.join(", ")
            ))
        };
        let refs = referenced
            .iter()
            .map(|n| described(n))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(format!(
            "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
            described(full_name)?,
            refs.join(", ")
        ))
    }

    /// The fields of `name` with their parsed types (`root`: the type
    /// whose hash needs them, for the error).
    fn field_types<'a>(
        &'a self,
        name: &str,
        root: &str,
    ) -> Result<Vec<(&'a str, FieldType)>, TypeHashError> {
        let fields = self
            .types
            .get(name)
            .ok_or_else(|| TypeHashError::Unknown(name.to_string(), root.to_string()))?;
        let package = name.split('/').next().unwrap_or_default();
        fields
            .iter()
            .map(|(field, ty)| {
                let t =
                    parse_field_type(ty, package).ok_or_else(|| TypeHashError::BadFieldType {
                        owner: name.to_string(),
                        field: field.clone(),
                        ty: ty.clone(),
                    })?;
                Ok((field.as_str(), t))
            })
            .collect()
    }

    fn collect_referenced(
        &self,
        name: &str,
        root: &str,
        seen: &mut BTreeSet<String>,
    ) -> Result<(), TypeHashError> {
        if !seen.insert(name.to_string()) {
            return Ok(());
        }
        for (_, t) in self.field_types(name, root)? {
            if !t.nested_type_name.is_empty() {
                self.collect_referenced(&t.nested_type_name, root, seen)?;
            }
        }
        Ok(())
    }
}

/// Fields of a `.msg` text: `(name, type)`; comments, constants and default
/// values left out.
pub fn msg_fields(text: &str) -> Vec<(String, String)> {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .filter_map(|l| {
            let mut parts = l.split_whitespace();
            let ty = parts.next()?;
            let name = parts.next()?;
            // `int32 N=3` (and `int32 N = 3`) declare constants.
            if name.contains('=') || parts.next() == Some("=") {
                return None;
            }
            Some((name.to_string(), ty.to_string()))
        })
        .collect()
}

/// Every type the suite puts on the wire, its own and ros2-client's.
pub fn registry() -> &'static Registry {
    static REGISTRY: OnceLock<Registry> = OnceLock::new();
    REGISTRY.get_or_init(|| {
        let mut r = Registry::default();
        crate::add_rust_types(&mut r);
        crate::definitions::add_to(&mut r);
        crate::action::add_to(&mut r);
        r
    })
}

/// The ROS name (`pkg/msg/Name`, or `pkg/srv/Name` for a service's request
/// and reply, `pkg/action/Name_SendGoal` for an action's) of a DDS type
/// name (`pkg::msg::dds_::Name_`, `pkg::srv::dds_::Name_Request_`,
/// `pkg::action::dds_::Name_SendGoal_Request_`).
pub fn ros_name_of_dds(dds: &str) -> Option<String> {
    let mut parts = dds.split("::");
    let (pkg, kind, dds_, name) = (parts.next()?, parts.next()?, parts.next()?, parts.next()?);
    if dds_ != "dds_" || parts.next().is_some() {
        return None;
    }
    let name = name.strip_suffix('_')?;
    match kind {
        "msg" => Some(format!("{pkg}/msg/{name}")),
        // Both topics of a service carry the service's hash, as the RMWs do.
        "srv" => {
            let base = name
                .strip_suffix("_Request")
                .or_else(|| name.strip_suffix("_Response"))?;
            Some(format!("{pkg}/srv/{base}"))
        }
        // An action's services carry their service's hash, its feedback
        // topic its `_FeedbackMessage`'s.
        "action" => {
            let base = name
                .strip_suffix("_Request")
                .or_else(|| name.strip_suffix("_Response"))
                .unwrap_or(name);
            Some(format!("{pkg}/action/{base}"))
        }
        _ => None,
    }
}

/// The type hash of a DDS type name, for the types in [`registry`].
pub fn hash_of_dds(dds: &str) -> Option<String> {
    static HASHES: OnceLock<HashMap<String, String>> = OnceLock::new();
    let hashes = HASHES.get_or_init(|| {
        let r = registry();
        r.names()
            .filter_map(|n| Some((n.to_string(), r.hash(n).ok()?)))
            .collect()
    });
    hashes.get(&ros_name_of_dds(dds)?).cloned()
}

/// The USER_DATA of an endpoint of DDS type `dds`: `typehash=RIHS01_...;`
/// (rmw_dds_common's encoding), or `None` for a type not in [`registry`].
pub fn endpoint_user_data(dds: &str) -> Option<Vec<u8>> {
    hash_of_dds(dds).map(|h| format!("typehash={h};").into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hashes ROS 2 Jazzy generates for these types
    /// (`share/<package>/msg/<Name>.json`, as `ros2 topic info -v` prints).
    const JAZZY: &[(&str, &str)] = &[
        (
            "std_msgs/msg/String",
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        ),
        (
            "builtin_interfaces/msg/Time",
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
        ),
        (
            "rosgraph_msgs/msg/Clock",
            "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
        ),
        (
            "sensor_msgs/msg/JointState",
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
        ),
        (
            "sensor_msgs/msg/Image",
            "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
        ),
        (
            "sensor_msgs/msg/CameraInfo",
            "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
        ),
        (
            "sensor_msgs/msg/CompressedImage",
            "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
        ),
        (
            "diagnostic_msgs/msg/DiagnosticArray",
            "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
        ),
        (
            "visualization_msgs/msg/MarkerArray",
            "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
        ),
        (
            "tf2_msgs/msg/TFMessage",
            "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
        ),
        (
            "rcl_interfaces/msg/ParameterEvent",
            "RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204",
        ),
        (
            "rcl_interfaces/srv/ListParameters",
            "RIHS01_3e6062bfbb27bfb8730d4cef2558221f51a11646d78e7bb30a1e83afac3aad9d",
        ),
        (
            "rcl_interfaces/srv/GetParameters",
            "RIHS01_bf9803d5c74cf989a5de3e0c2e99444599a627c7ff75f97b8c05b01003675cbc",
        ),
        (
            "rcl_interfaces/srv/GetParameterTypes",
            "RIHS01_da199c878688b3e530bdfe3ca8f74cb9fa0c303101e980a9e8f260e25e1c80ca",
        ),
        (
            "rcl_interfaces/srv/SetParameters",
            "RIHS01_56eed9a67e169f9cb6c1f987bc88f868c14a8fc9f743a263bc734c154015d7e0",
        ),
        (
            "rcl_interfaces/srv/SetParametersAtomically",
            "RIHS01_0e192ef259c07fc3c07a13191d27002222e65e00ccec653ca05e856f79285fcd",
        ),
        (
            "rcl_interfaces/srv/DescribeParameters",
            "RIHS01_845b484d71eb0673dae682f2e3ba3c4851a65a3dcfb97bddd82c5b57e91e4cff",
        ),
        (
            "geometry_msgs/msg/PointStamped",
            "RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897",
        ),
        (
            "geometry_msgs/msg/PoseStamped",
            "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
        ),
        (
            "geometry_msgs/msg/Twist",
            "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
        ),
        (
            "geometry_msgs/msg/TwistStamped",
            "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
        ),
        (
            "unique_identifier_msgs/msg/UUID",
            "RIHS01_1b8e8aca958cbea28fe6ef60bf6c19b683c97a9ef60bb34752067d0f2f7ab437",
        ),
        (
            "lifecycle_msgs/msg/TransitionEvent",
            "RIHS01_d5f8873a2f0146498f812d7885c7327ce27e463d36811d8792f35ee38c0d6c38",
        ),
        (
            "lifecycle_msgs/msg/State",
            "RIHS01_dd2d02b82f3ebc858e53c431b1e6e91f3ffc71436fc81d0715214ac6ee2107a0",
        ),
        (
            "action_msgs/msg/GoalStatusArray",
            "RIHS01_6c1684b00f177d37438febe6e709fc4e2b0d4248dca4854946f9ed8b30cda83e",
        ),
    ];

    /// An action's generated types hash as rosidl (Jazzy) hashes them: the
    /// `.action` of a public package (`robot_interfaces/NavigateToGoal`,
    /// the fields below) and the hashes its rosidl build generated into
    /// `navigate_to_goal__description.c`.
    #[test]
    fn action_hashes_equal_those_rosidl_generates() {
        let mut r = registry().clone();
        let text = "int32 robot_id\ngeometry_msgs/PoseStamped target_pose\n---\nbool success\nstring message\n---\ngeometry_msgs/PoseStamped current_pose\nstring current_status";
        r.add_action("robot_interfaces/action/NavigateToGoal", text)
            .unwrap();
        for (suffix, hash) in [
            (
                "",
                "2eb7694618e36a43a93246acd54c7ffe2139e450666d199d3d1310f4efb7fada",
            ),
            (
                "_Goal",
                "5041aaeb758a7265890c524170ff1cd7a27c2834263ce4d15f596a180fd0ef82",
            ),
            (
                "_Result",
                "23ac9e803d1e96bf6b8be5e2781b2c6cb716478e9b81b646eedd6d92762cfba0",
            ),
            (
                "_SendGoal",
                "9bcc1d4c51059d0dabe099d2817c45e6e665f11c66fd14c5b3d21f1c794ea765",
            ),
            (
                "_SendGoal_Request",
                "ed020abdab45ea31b1855fa5718e973fb01fcd836bc6194e3b4432dd7ac040e8",
            ),
            (
                "_GetResult",
                "916442c7a15ce3904f0d0a236aa2c0d95fce3ec90d5383cfc5bf2fdb5d2cad11",
            ),
            (
                "_GetResult_Response",
                "21fff52bf79b4a059d01c7af6ead4bf1749871057261c8422c067ed693159089",
            ),
            (
                "_FeedbackMessage",
                "604ebc5f2d6cdd380c610583db280686d7189a3f1aece06a34a569865195c524",
            ),
        ] {
            let name = format!("robot_interfaces/action/NavigateToGoal{suffix}");
            assert_eq!(r.hash(&name).unwrap(), format!("RIHS01_{hash}"), "{name}");
        }
        assert!(matches!(
            r.add_action("a/action/B", "int32 x\n---\nint32 y"),
            Err(TypeHashError::BadAction { sections: 2, .. })
        ));
    }

    #[test]
    fn the_goal_action_is_on_the_wire_with_its_hashes() {
        for dds in [
            "pqm_msgs::action::dds_::AchieveGoal_SendGoal_Request_",
            "pqm_msgs::action::dds_::AchieveGoal_GetResult_Response_",
            "pqm_msgs::action::dds_::AchieveGoal_FeedbackMessage_",
            "action_msgs::srv::dds_::CancelGoal_Request_",
            "action_msgs::msg::dds_::GoalStatusArray_",
        ] {
            assert!(hash_of_dds(dds).is_some(), "{dds}");
        }
        assert_eq!(
            hash_of_dds("pqm_msgs::action::dds_::AchieveGoal_SendGoal_Response_"),
            registry().hash("pqm_msgs/action/AchieveGoal_SendGoal").ok()
        );
    }

    #[test]
    fn hashes_equal_those_ros2_jazzy_generates() {
        let r = registry();
        let wrong: Vec<String> = JAZZY
            .iter()
            .filter_map(|(name, want)| match r.hash(name) {
                Ok(got) if got == *want => None,
                got => Some(format!("{name}: {got:?}, Jazzy {want}")),
            })
            .collect();
        assert!(wrong.is_empty(), "{wrong:#?}");
    }

    #[test]
    fn a_ros2msg_definition_reads_back_to_the_same_hashes() {
        let r = registry();
        for name in [
            "tf2_msgs/msg/TFMessage",
            "visualization_msgs/msg/MarkerArray",
            "pqm_msgs/msg/TransitionBatch",
        ] {
            let text = r.ros2msg(name).unwrap();
            assert!(text.contains("\nMSG: "), "{text}");
            let back = Registry::from_ros2msg(name, &text);
            assert_eq!(back.hash(name), r.hash(name), "{text}");
        }
        let other = Registry::from_ros2msg("p/msg/A", "float32 x\n");
        assert_ne!(
            other.hash("p/msg/A"),
            Registry::from_ros2msg("p/msg/A", "float64 x\n").hash("p/msg/A")
        );
    }

    #[test]
    fn a_changed_field_changes_the_hash() {
        let mut r = Registry::default();
        r.add_msg("p/msg/A", "float32 x");
        let before = r.hash("p/msg/A").unwrap();
        r.add_msg("p/msg/A", "float64 x");
        assert_ne!(r.hash("p/msg/A").unwrap(), before);
        r.add_msg("p/msg/A", "float32 y");
        assert_ne!(r.hash("p/msg/A").unwrap(), before);
        // Comments, constants and default values do not count.
        r.add_msg("p/msg/A", "# c\nint32 N=3\nfloat32 x 1.5  # d");
        assert_eq!(r.hash("p/msg/A").unwrap(), before);
    }

    #[test]
    fn every_type_on_the_wire_has_a_hash() {
        let r = registry();
        for name in r.names() {
            let h = r.hash(name).unwrap_or_else(|e| panic!("{e}"));
            assert!(h.starts_with("RIHS01_") && h.len() == 71, "{name}: {h}");
        }
        for dds in [
            "pqm_msgs::msg::dds_::State_",
            "visualization_msgs::msg::dds_::MarkerArray_",
            "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_",
            "rcl_interfaces::msg::dds_::Log_",
            "rcl_interfaces::srv::dds_::ListParameters_Request_",
            "std_srvs::srv::dds_::Trigger_Response_",
        ] {
            let u = endpoint_user_data(dds).unwrap_or_else(|| panic!("{dds}: no hash"));
            let u = String::from_utf8(u).unwrap();
            assert!(u.starts_with("typehash=RIHS01_") && u.ends_with(';'), "{u}");
        }
        assert_eq!(
            hash_of_dds("rcl_interfaces::srv::dds_::ListParameters_Response_"),
            r.hash("rcl_interfaces/srv/ListParameters").ok()
        );
        assert_eq!(endpoint_user_data("nobody::msg::dds_::Unknown_"), None);
    }

    #[test]
    fn unknown_and_malformed_types_are_named() {
        let mut r = Registry::default();
        r.add_msg("p/msg/A", "q/B b");
        assert_eq!(
            r.hash("p/msg/A"),
            Err(TypeHashError::Unknown("q/msg/B".into(), "p/msg/A".into()))
        );
        r.add_msg("p/msg/C", "float32[x] v");
        assert!(matches!(
            r.hash("p/msg/C"),
            Err(TypeHashError::BadFieldType { .. })
        ));
    }

    #[test]
    fn field_types_parse_as_rosidl_records_them() {
        let t = |s| parse_field_type(s, "p").unwrap();
        assert_eq!((t("float64[9]").type_id, t("float64[9]").capacity), (59, 9));
        assert_eq!(t("uint8[]").type_id, 3 + 144);
        assert_eq!((t("Range[<=1]").type_id, t("Range[<=1]").capacity), (97, 1));
        assert_eq!(t("Range[<=1]").nested_type_name, "p/msg/Range");
        assert_eq!(
            (t("string<=256").type_id, t("string<=256").string_capacity),
            (21, 256)
        );
        assert_eq!(t("std_msgs/Header").nested_type_name, "std_msgs/msg/Header");
        assert_eq!(
            ros_name_of_dds("a::srv::dds_::B_Request_").as_deref(),
            Some("a/srv/B")
        );
        assert_eq!(ros_name_of_dds("a::msg::B_"), None);
    }
}

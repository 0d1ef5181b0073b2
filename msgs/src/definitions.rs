//! Upstream definitions (ROS 2 Jazzy, comments and constants left out) of
//! the types that ros2-client puts on the wire for the suite's nodes and
//! that have no Rust type here: parameters and their services, `/rosout`,
//! `ros_discovery_info`, `std_srvs/Trigger`, and the actions' status
//! and cancel types (`action_msgs`). [`crate::type_hash`]
//! hashes them like the suite's own types.

use crate::type_hash::Registry;

/// `(type, .msg text)`.
const MESSAGES: &[(&str, &str)] = &[
    (
        "rcl_interfaces/msg/Log",
        "builtin_interfaces/Time stamp\nuint8 level\nstring name\nstring msg\nstring file\nstring function\nuint32 line",
    ),
    (
        "rcl_interfaces/msg/ParameterEvent",
        "builtin_interfaces/Time stamp\nstring node\nParameter[] new_parameters\nParameter[] changed_parameters\nParameter[] deleted_parameters",
    ),
    ("rcl_interfaces/msg/Parameter", "string name\nParameterValue value"),
    (
        "rcl_interfaces/msg/ParameterValue",
        "uint8 type\nbool bool_value\nint64 integer_value\nfloat64 double_value\nstring string_value\nbyte[] byte_array_value\nbool[] bool_array_value\nint64[] integer_array_value\nfloat64[] double_array_value\nstring[] string_array_value",
    ),
    (
        "rcl_interfaces/msg/ParameterDescriptor",
        "string name\nuint8 type\nstring description\nstring additional_constraints\nbool read_only false\nbool dynamic_typing false\nFloatingPointRange[<=1] floating_point_range\nIntegerRange[<=1] integer_range",
    ),
    (
        "rcl_interfaces/msg/FloatingPointRange",
        "float64 from_value\nfloat64 to_value\nfloat64 step",
    ),
    (
        "rcl_interfaces/msg/IntegerRange",
        "int64 from_value\nint64 to_value\nuint64 step",
    ),
    ("rcl_interfaces/msg/ListParametersResult", "string[] names\nstring[] prefixes"),
    ("rcl_interfaces/msg/SetParametersResult", "bool successful\nstring reason"),
    (
        "service_msgs/msg/ServiceEventInfo",
        "uint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\nint64 sequence_number",
    ),
    // Actions (`/pqm/achieve_goal`: status topic, cancel service).
    ("unique_identifier_msgs/msg/UUID", "uint8[16] uuid"),
    (
        "action_msgs/msg/GoalInfo",
        "unique_identifier_msgs/UUID goal_id\nbuiltin_interfaces/Time stamp",
    ),
    ("action_msgs/msg/GoalStatus", "GoalInfo goal_info\nint8 status"),
    ("action_msgs/msg/GoalStatusArray", "GoalStatus[] status_list"),
    // Iron and later: 16-byte GIDs (Humble's were 24 bytes, not supported).
    ("rmw_dds_common/msg/Gid", "char[16] data"),
    (
        "rmw_dds_common/msg/NodeEntitiesInfo",
        "string<=256 node_namespace\nstring<=256 node_name\nGid[] reader_gid_seq\nGid[] writer_gid_seq",
    ),
    (
        "rmw_dds_common/msg/ParticipantEntitiesInfo",
        "Gid gid\nNodeEntitiesInfo[] node_entities_info_seq",
    ),
];

/// `(service, request text, response text)`.
const SERVICES: &[(&str, &str, &str)] = &[
    (
        "rcl_interfaces/srv/ListParameters",
        "string[] prefixes\nuint64 depth",
        "ListParametersResult result",
    ),
    (
        "rcl_interfaces/srv/GetParameters",
        "string[] names",
        "ParameterValue[] values",
    ),
    (
        "rcl_interfaces/srv/GetParameterTypes",
        "string[] names",
        "uint8[] types",
    ),
    (
        "rcl_interfaces/srv/SetParameters",
        "Parameter[] parameters",
        "SetParametersResult[] results",
    ),
    (
        "rcl_interfaces/srv/SetParametersAtomically",
        "Parameter[] parameters",
        "SetParametersResult result",
    ),
    (
        "rcl_interfaces/srv/DescribeParameters",
        "string[] names",
        "ParameterDescriptor[] descriptors",
    ),
    ("std_srvs/srv/Trigger", "", "bool success\nstring message"),
    // Managed nodes (`~/change_state`, ...).
    (
        "lifecycle_msgs/srv/ChangeState",
        "Transition transition",
        "bool success",
    ),
    ("lifecycle_msgs/srv/GetState", "", "State current_state"),
    (
        "lifecycle_msgs/srv/GetAvailableStates",
        "",
        "State[] available_states",
    ),
    (
        "lifecycle_msgs/srv/GetAvailableTransitions",
        "",
        "TransitionDescription[] available_transitions",
    ),
    (
        "lifecycle_msgs/srv/GetTransitionGraph",
        "",
        "TransitionDescription[] available_transitions",
    ),
    (
        "action_msgs/srv/CancelGoal",
        "GoalInfo goal_info",
        "int8 return_code\nGoalInfo[] goals_canceling",
    ),
];

/// Adds every definition above to `registry`.
pub fn add_to(registry: &mut Registry) {
    for (name, text) in MESSAGES {
        registry.add_msg(name, text);
    }
    for (name, request, response) in SERVICES {
        registry.add_srv(name, request, response);
    }
}

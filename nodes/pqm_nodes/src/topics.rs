//! Every topic of the suite with its message type and QoS, in one table
//! (the README's topic table is this list). Names are relative, so `-r
//! __ns:=/robot1` moves a whole suite; `/clock`, `/diagnostics` and
//! `/rosout` stay global as in ROS 2.
//!
//! QoS choices: writers offer what the most demanding reader may ask
//! (reliable; transient-local where a late joiner needs the latest value),
//! readers ask for the least they need (volatile), so `ros2 topic echo`
//! and `ros2 topic pub` with default settings match every topic.

use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use std::time::Duration;

/// A topic: name, type, and the QoS of its writers and readers.
#[derive(Debug, Clone)]
pub struct TopicSpec {
    pub name: &'static str,
    /// `package/Type`.
    pub type_name: &'static str,
    pub writer: QosProfile,
    pub reader: QosProfile,
    /// Who writes, who reads, what for.
    pub about: &'static str,
}

/// Reliable, volatile, keep the last `depth`.
pub const fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(50)))
        .history(History::KeepLast { depth })
}

/// Reliable and transient-local: late joiners get the last `depth` samples.
pub const fn latched(depth: usize) -> QosProfile {
    reliable(depth).durability(Durability::TransientLocal)
}

pub const GOAL: TopicSpec = TopicSpec {
    name: "pqm/goal",
    type_name: "pqm_msgs/Goal",
    writer: latched(1),
    reader: reliable(16),
    about: "goals for a task (users, `pqm goal`, fetch_sim in training) -> aimer_node of that task",
};
pub const STATE: TopicSpec = TopicSpec {
    name: "pqm/state",
    type_name: "pqm_msgs/State",
    writer: reliable(16),
    reader: reliable(16),
    about: "fetch_sim -> aimer_node, pqm_node: the observation after every step",
};
pub const TARGET: TopicSpec = TopicSpec {
    name: "pqm/target",
    type_name: "pqm_msgs/Target",
    writer: reliable(16),
    reader: reliable(16),
    about: "aimer_node -> pqm_node: target state h(s, g) and estimated steps to go",
};
pub const ACTION: TopicSpec = TopicSpec {
    name: "pqm/action",
    type_name: "pqm_msgs/Action",
    writer: reliable(16),
    reader: reliable(16),
    about: "pqm_node -> fetch_sim: action a(s, s') for the state of the same step",
};
pub const TRANSITIONS: TopicSpec = TopicSpec {
    name: "pqm/transitions",
    type_name: "pqm_msgs/TransitionBatch",
    writer: QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Block)
        .history(History::KeepLast { depth: 256 }),
    reader: reliable(256),
    about:
        "fetch_sim (training) -> trainer_node: one message per finished episode, sequence-numbered",
};
pub const WEIGHTS: TopicSpec = TopicSpec {
    name: "pqm/weights",
    type_name: "pqm_msgs/WeightsChunk",
    writer: QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Block)
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 512 }),
    reader: reliable(512),
    about: "trainer_node -> pqm_node, aimer_node: new weights in chunks, hot-swapped when complete",
};
pub const CLOCK: TopicSpec = TopicSpec {
    name: "/clock",
    type_name: "rosgraph_msgs/Clock",
    writer: reliable(1),
    reader: QosProfile::subscription_default(),
    about: "fetch_sim -> nodes with use_sim_time: simulation time",
};
pub const JOINT_STATES: TopicSpec = TopicSpec {
    name: "joint_states",
    type_name: "sensor_msgs/JointState",
    writer: reliable(16),
    reader: reliable(16),
    about: "fetch_sim -> robot_state_publisher, rviz: arm and gripper joints",
};
pub const CAMERA_IMAGE: TopicSpec = TopicSpec {
    name: "camera/image_raw",
    type_name: "sensor_msgs/Image",
    writer: reliable(2),
    reader: reliable(2),
    about: "fetch_sim (camera_hz > 0) -> rviz2, image viewers, `pqm echo --save`: the scene rendered by MuJoCo (rgb8)",
};
pub const CAMERA_INFO: TopicSpec = TopicSpec {
    name: "camera/camera_info",
    type_name: "sensor_msgs/CameraInfo",
    writer: reliable(2),
    reader: reliable(2),
    about: "fetch_sim (camera_hz > 0): the camera's intrinsics, one per image, same stamp",
};
pub const DIAGNOSTICS: TopicSpec = TopicSpec {
    name: "/diagnostics",
    type_name: "diagnostic_msgs/DiagnosticArray",
    writer: reliable(16),
    reader: reliable(16),
    about: "every node, once a second: health, counters of rejected input",
};

pub const TF: TopicSpec = TopicSpec {
    name: "/tf",
    type_name: "tf2_msgs/TFMessage",
    writer: reliable(100),
    reader: reliable(100),
    about: "fetch_sim -> tf2, rviz2: every link on a moving joint in its parent link, the gripper and the object in `world`, every step",
};
pub const TF_STATIC: TopicSpec = TopicSpec {
    name: "/tf_static",
    type_name: "tf2_msgs/TFMessage",
    // As tf2_ros' static broadcaster: late joiners get the fixed frames.
    writer: latched(1),
    reader: latched(1),
    about:
        "fetch_sim -> tf2, rviz2: the robot's base_link and the table in `world`, every link on a fixed joint in its parent link",
};
pub const ROBOT_DESCRIPTION: TopicSpec = TopicSpec {
    name: "/robot_description",
    type_name: "std_msgs/String",
    // As robot_state_publisher: late joiners (rviz2, MoveIt) get the model.
    writer: latched(1),
    reader: latched(1),
    about: "fetch_sim -> rviz2, MoveIt, robot_state_publisher's users: the robot's URDF, generated from the simulated MuJoCo model",
};
pub const MARKERS: TopicSpec = TopicSpec {
    name: "pqm/markers",
    type_name: "visualization_msgs/MarkerArray",
    writer: reliable(4),
    reader: reliable(4),
    about: "fetch_sim (goal, object), aimer_node (its target: gripper and object where the target state puts them) -> rviz2, at most 10 Hz each",
};

pub const CLICKED_POINT: TopicSpec = TopicSpec {
    name: "/clicked_point",
    type_name: "geometry_msgs/PointStamped",
    writer: reliable(10),
    reader: reliable(10),
    about: "rviz2's Publish Point, perception nodes -> fetch_sim (serve, `clicked_point_task` set): a goal of that task at the point, its frame `world` or one of `/tf_static`'s in `world`",
};
pub const GOAL_POSE: TopicSpec = TopicSpec {
    name: "/goal_pose",
    type_name: "geometry_msgs/PoseStamped",
    writer: reliable(10),
    reader: reliable(10),
    about: "rviz2's Goal Pose, Nav2-style senders -> fetch_sim (serve, `goal_pose_task` set): a goal of that task at the pose's position (its orientation unused)",
};
pub const CMD_TWIST: TopicSpec = TopicSpec {
    name: "cmd_twist",
    type_name: "geometry_msgs/TwistStamped",
    writer: reliable(10),
    reader: reliable(10),
    about: "teleop_twist_keyboard / teleop_twist_joy (remapped from cmd_vel) -> fetch_sim (serve, no goal executing): the gripper's velocity by hand (`teleop_stamped: false` takes plain geometry_msgs/Twist)",
};
pub const PQM_CMD_TWIST: TopicSpec = TopicSpec {
    name: "pqm/cmd_twist",
    type_name: "geometry_msgs/TwistStamped",
    writer: reliable(16),
    reader: reliable(16),
    about: "pqm_node -> MoveIt Servo's delta_twist_cmds (remapped), a real arm's controller: each action as the gripper's velocity in base_link, stamped with its state's time",
};

/// Every topic of the suite.
pub const ALL: [&TopicSpec; 19] = [
    &GOAL,
    &STATE,
    &TARGET,
    &ACTION,
    &TRANSITIONS,
    &WEIGHTS,
    &CLOCK,
    &JOINT_STATES,
    &CAMERA_IMAGE,
    &CAMERA_INFO,
    &DIAGNOSTICS,
    &TF,
    &TF_STATIC,
    &ROBOT_DESCRIPTION,
    &MARKERS,
    &CLICKED_POINT,
    &GOAL_POSE,
    &CMD_TWIST,
    &PQM_CMD_TWIST,
];

/// The topic whose name (as written or resolved under `/`) is `name`.
pub fn find(name: &str) -> Option<&'static TopicSpec> {
    let bare = name.trim_start_matches('/');
    ALL.into_iter()
        .find(|t| t.name.trim_start_matches('/') == bare)
}

/// A QoS profile in words, for the README table and `--help`.
pub fn describe(q: &QosProfile) -> String {
    use ros2_client::qos::Reliability;
    let r = match q.reliability {
        Reliability::BestEffort => "best effort",
        Reliability::Reliable { .. } => "reliable",
    };
    let d = match q.durability {
        Durability::Volatile => "volatile",
        Durability::TransientLocal => "transient local",
    };
    let h = match q.history {
        History::KeepLast { depth } => format!("keep last {depth}"),
        History::KeepAll => "keep all".into(),
    };
    format!("{r}, {d}, {h}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use ros2_client::qos::Reliability;

    /// A reader may not ask for more than a writer offers (DDS request/offer
    /// rules): for every topic our own reader must match our own writer.
    #[test]
    fn every_reader_is_compatible_with_its_writer() {
        for t in ALL {
            let reliable = |q: &QosProfile| matches!(q.reliability, Reliability::Reliable { .. });
            assert!(
                reliable(&t.writer) || !reliable(&t.reader),
                "{}: reader asks reliable from a best-effort writer",
                t.name
            );
            assert!(
                t.writer.durability == Durability::TransientLocal
                    || t.reader.durability == Durability::Volatile,
                "{}: reader asks transient-local from a volatile writer",
                t.name
            );
        }
    }

    #[test]
    fn names_are_found_with_or_without_a_leading_slash() {
        assert_eq!(find("/pqm/goal").unwrap().type_name, "pqm_msgs/Goal");
        assert_eq!(find("clock").unwrap().name, "/clock");
        assert!(find("/nope").is_none());
    }
}

//! The messages of the pqm node suite as serde types, serialised as CDR by
//! ros2-client exactly as a ROS 2 node built from `msg/*.msg` would.
//!
//! - [`msg`]: this package's interfaces (`pqm_msgs/msg/*.msg` beside this
//!   crate, buildable with colcon);
//! - [`builtin_interfaces`], [`std_msgs`], [`rosgraph_msgs`],
//!   [`sensor_msgs`], [`diagnostic_msgs`]: the standard messages the suite
//!   publishes, with their upstream field layout.
//!
//! Every type is declared through [`message!`], which also records its
//! fields and their ROS types ([`Message::fields`]); a test parses the
//! `.msg` files and compares them with these lists, so the Rust types and
//! the interface files cannot drift apart.

use serde::de::DeserializeOwned;
use serde::Serialize;

pub mod definitions;
pub mod type_hash;

/// Adds every Rust message type of this crate to `registry`.
fn add_rust_types(registry: &mut type_hash::Registry) {
    use crate::*;
    registry.add::<builtin_interfaces::Time>();
    registry.add::<builtin_interfaces::Duration>();
    registry.add::<std_msgs::Header>();
    registry.add::<std_msgs::ColorRGBA>();
    registry.add::<std_msgs::String>();
    registry.add::<rosgraph_msgs::Clock>();
    registry.add::<geometry_msgs::Vector3>();
    registry.add::<geometry_msgs::Point>();
    registry.add::<geometry_msgs::Quaternion>();
    registry.add::<geometry_msgs::Pose>();
    registry.add::<geometry_msgs::Transform>();
    registry.add::<geometry_msgs::TransformStamped>();
    registry.add::<geometry_msgs::PointStamped>();
    registry.add::<geometry_msgs::PoseStamped>();
    registry.add::<geometry_msgs::Twist>();
    registry.add::<geometry_msgs::TwistStamped>();
    registry.add::<control_msgs::GripperCommand>();
    registry.add::<lifecycle_msgs::State>();
    registry.add::<lifecycle_msgs::Transition>();
    registry.add::<lifecycle_msgs::TransitionDescription>();
    registry.add::<lifecycle_msgs::TransitionEvent>();
    registry.add::<tf2_msgs::TFMessage>();
    registry.add::<sensor_msgs::Image>();
    registry.add::<sensor_msgs::CompressedImage>();
    registry.add::<sensor_msgs::RegionOfInterest>();
    registry.add::<sensor_msgs::CameraInfo>();
    registry.add::<sensor_msgs::JointState>();
    registry.add::<diagnostic_msgs::KeyValue>();
    registry.add::<diagnostic_msgs::DiagnosticStatus>();
    registry.add::<diagnostic_msgs::DiagnosticArray>();
    registry.add::<visualization_msgs::UVCoordinate>();
    registry.add::<visualization_msgs::MeshFile>();
    registry.add::<visualization_msgs::Marker>();
    registry.add::<visualization_msgs::MarkerArray>();
    registry.add::<msg::Goal>();
    registry.add::<msg::State>();
    registry.add::<msg::Target>();
    registry.add::<msg::Action>();
    registry.add::<msg::TransitionBatch>();
    registry.add::<msg::WeightsChunk>();
}

/// The ROS interface type of a Rust field type (`float32`, `string`,
/// `std_msgs/Header`, `float32[]`, ...).
pub trait RosType {
    /// The type as written in a `.msg` file.
    fn ros_type() -> String;
}

macro_rules! primitive {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl RosType for $t {
            fn ros_type() -> String {
                $name.to_string()
            }
        })*
    };
}

primitive!(
    bool => "bool", u8 => "uint8", i8 => "int8", u16 => "uint16", i16 => "int16",
    u32 => "uint32", i32 => "int32", u64 => "uint64", i64 => "int64",
    f32 => "float32", f64 => "float64", String => "string",
);

impl<T: RosType> RosType for Vec<T> {
    fn ros_type() -> String {
        format!("{}[]", T::ros_type())
    }
}

/// A `.msg` `byte` (IDL `octet`): one byte on the wire like `uint8`, but a
/// type of its own in the type description (and so in the type hash).
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, serde::Deserialize,
)]
#[serde(transparent)]
pub struct Byte(pub u8);

impl RosType for Byte {
    fn ros_type() -> String {
        "byte".to_string()
    }
}

/// A fixed-size array (`float64[9]`): on the wire, its values without a
/// length.
impl<T: RosType, const N: usize> RosType for [T; N] {
    fn ros_type() -> String {
        format!("{}[{N}]", T::ros_type())
    }
}

/// A ROS 2 message type.
pub trait Message: Serialize + DeserializeOwned + Clone + Default + Send + 'static {
    /// ROS package (`pqm_msgs`, `std_msgs`, ...).
    const PACKAGE: &'static str;
    /// Type name within the package (`Goal`, `Header`, ...).
    const NAME: &'static str;
    /// Fields in wire order: `(name, ROS type)`.
    fn fields() -> Vec<(&'static str, String)>;
    /// `package/Name`, as `ros2 topic echo` and launch files write it.
    fn full_name() -> String {
        format!("{}/{}", Self::PACKAGE, Self::NAME)
    }
    /// The DDS type name ROS 2 puts on the wire: `package::msg::dds_::Name_`.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }
}

/// Declares a message struct and its [`Message`] schema from one list of
/// fields, so the two cannot differ.
#[macro_export]
macro_rules! message {
    ($(#[$meta:meta])* $package:literal / $name:ident {
        $($(#[$fmeta:meta])* $field:ident : $ty:ty),* $(,)?
    }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty,)*
        }

        impl $crate::Message for $name {
            const PACKAGE: &'static str = $package;
            const NAME: &'static str = stringify!($name);
            fn fields() -> Vec<(&'static str, ::std::string::String)> {
                // A raw identifier (`r#type`) is the ROS field `type`.
                vec![$((
                    stringify!($field).trim_start_matches("r#"),
                    <$ty as $crate::RosType>::ros_type(),
                )),*]
            }
        }

        impl $crate::RosType for $name {
            fn ros_type() -> ::std::string::String {
                format!("{}/{}", $package, stringify!($name))
            }
        }
    };
}

pub mod builtin_interfaces {
    //! `builtin_interfaces`: time stamps.
    crate::message!(
        /// A point in time: seconds and nanoseconds since the epoch (or since
        /// the simulation's start, on `/clock`).
        "builtin_interfaces" / Time { sec: i32, nanosec: u32 }
    );
    crate::message!(
        /// A span of time (a marker's lifetime; zero: for ever).
        "builtin_interfaces" / Duration { sec: i32, nanosec: u32 }
    );

    impl Time {
        /// From nanoseconds.
        pub fn from_nanos(nanos: u64) -> Self {
            Self {
                sec: (nanos / 1_000_000_000) as i32,
                nanosec: (nanos % 1_000_000_000) as u32,
            }
        }

        /// In nanoseconds (negative seconds read as 0).
        pub fn as_nanos(&self) -> u64 {
            u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
        }

        /// The system clock now.
        pub fn now() -> Self {
            let d = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap_or_default();
            Self::from_nanos(d.as_nanos() as u64)
        }
    }
}

pub mod std_msgs {
    //! `std_msgs/Header`, `ColorRGBA` and `String` (`/robot_description`).
    //! Inside this module `String` is the message; Rust's is spelled out.
    use crate::builtin_interfaces::Time;
    crate::message!(
        /// Stamp and frame of a message.
        "std_msgs" / Header { stamp: Time, frame_id: std::string::String }
    );
    crate::message!(
        /// A text (the robot's URDF on `/robot_description`).
        "std_msgs" / String { data: std::string::String }
    );
    crate::message!(
        /// A colour, each channel in [0, 1].
        "std_msgs" / ColorRGBA { r: f32, g: f32, b: f32, a: f32 }
    );

    impl Header {
        /// A header stamped `stamp` in `frame_id`.
        pub fn new(stamp: Time, frame_id: &str) -> Self {
            Self {
                stamp,
                frame_id: frame_id.to_string(),
            }
        }
    }
}

pub mod rosgraph_msgs {
    //! `rosgraph_msgs/Clock` (`/clock`, for `use_sim_time`).
    use crate::builtin_interfaces::Time;
    crate::message!(
        /// Simulation time.
        "rosgraph_msgs" / Clock { clock: Time }
    );
}

pub mod geometry_msgs {
    //! `geometry_msgs`: points, rotations, poses and transforms (`/tf`,
    //! markers).
    use crate::std_msgs::Header;
    crate::message!(
        /// A vector (metres).
        "geometry_msgs" / Vector3 { x: f64, y: f64, z: f64 }
    );
    crate::message!(
        /// A point (metres).
        "geometry_msgs" / Point { x: f64, y: f64, z: f64 }
    );
    crate::message!(
        /// A rotation as a unit quaternion.
        "geometry_msgs" / Quaternion { x: f64, y: f64, z: f64, w: f64 }
    );
    crate::message!(
        /// A position and orientation.
        "geometry_msgs" / Pose { position: Point, orientation: Quaternion }
    );
    crate::message!(
        /// A frame's placement in its parent.
        "geometry_msgs" / Transform { translation: Vector3, rotation: Quaternion }
    );
    crate::message!(
        /// `child_frame_id` in `header.frame_id` at `header.stamp`.
        "geometry_msgs" / TransformStamped {
            header: Header,
            child_frame_id: String,
            transform: Transform,
        }
    );

    crate::message!(
        /// A point in a frame (rviz2's Publish Point on `/clicked_point`).
        "geometry_msgs" / PointStamped { header: Header, point: Point }
    );
    crate::message!(
        /// A pose in a frame (rviz2's 2D Goal Pose on `/goal_pose`).
        "geometry_msgs" / PoseStamped { header: Header, pose: Pose }
    );
    crate::message!(
        /// Linear (m/s) and angular (rad/s) velocity.
        "geometry_msgs" / Twist { linear: Vector3, angular: Vector3 }
    );
    crate::message!(
        /// A velocity in a frame at a time (MoveIt Servo's command,
        /// teleop_twist_keyboard's with `stamped`).
        "geometry_msgs" / TwistStamped { header: Header, twist: Twist }
    );

    impl Quaternion {
        /// No rotation.
        pub const IDENTITY: Self = Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        };
    }
}

pub mod tf2_msgs {
    //! `tf2_msgs/TFMessage` (`/tf`, `/tf_static`).
    use crate::geometry_msgs::TransformStamped;
    crate::message!(
        /// Transforms published together.
        "tf2_msgs" / TFMessage { transforms: Vec<TransformStamped> }
    );
}

pub mod visualization_msgs {
    //! `visualization_msgs/MarkerArray` (`/pqm/markers`, for rviz2).
    use crate::builtin_interfaces::Duration;
    use crate::geometry_msgs::{Point, Pose, Vector3};
    use crate::sensor_msgs::CompressedImage;
    use crate::std_msgs::{ColorRGBA, Header};
    crate::message!(
        /// A texture coordinate.
        "visualization_msgs" / UVCoordinate { u: f32, v: f32 }
    );
    crate::message!(
        /// An embedded mesh file.
        "visualization_msgs" / MeshFile { filename: String, data: Vec<u8> }
    );
    crate::message!(
        /// A shape for rviz2 (`type`: 1 cube, 2 sphere, 3 cylinder, ...;
        /// `action`: 0 add or modify, 2 delete, 3 delete all).
        "visualization_msgs" / Marker {
            header: Header,
            ns: String,
            id: i32,
            r#type: i32,
            action: i32,
            pose: Pose,
            scale: Vector3,
            color: ColorRGBA,
            lifetime: Duration,
            frame_locked: bool,
            points: Vec<Point>,
            colors: Vec<ColorRGBA>,
            texture_resource: String,
            texture: CompressedImage,
            uv_coordinates: Vec<UVCoordinate>,
            text: String,
            mesh_resource: String,
            mesh_file: MeshFile,
            mesh_use_embedded_materials: bool,
        }
    );
    crate::message!(
        /// Markers published together.
        "visualization_msgs" / MarkerArray { markers: Vec<Marker> }
    );

    /// `Marker.type` values.
    pub mod shape {
        pub const CUBE: i32 = 1;
        pub const SPHERE: i32 = 2;
        pub const CYLINDER: i32 = 3;
    }
}

pub mod sensor_msgs {
    //! `sensor_msgs/JointState` (`/joint_states`), `Image` and `CameraInfo`
    //! (`/camera/image_raw`, `/camera/camera_info`).
    use crate::std_msgs::Header;
    crate::message!(
        /// An uncompressed image: `height` rows of `step` bytes each.
        "sensor_msgs" / Image {
            header: Header,
            height: u32,
            width: u32,
            encoding: String,
            is_bigendian: u8,
            step: u32,
            data: Vec<u8>,
        }
    );
    crate::message!(
        /// A compressed image (`format`: `jpeg`, `png`, ...).
        "sensor_msgs" / CompressedImage { header: Header, format: String, data: Vec<u8> }
    );
    crate::message!(
        /// A sub-window of an image (all zeros: the whole image).
        "sensor_msgs" / RegionOfInterest {
            x_offset: u32,
            y_offset: u32,
            height: u32,
            width: u32,
            do_rectify: bool,
        }
    );
    crate::message!(
        /// A camera's calibration: intrinsics `k`, rectification `r`,
        /// projection `p` (row-major), distortion `d` of `distortion_model`.
        "sensor_msgs" / CameraInfo {
            header: Header,
            height: u32,
            width: u32,
            distortion_model: String,
            d: Vec<f64>,
            k: [f64; 9],
            r: [f64; 9],
            p: [f64; 12],
            binning_x: u32,
            binning_y: u32,
            roi: RegionOfInterest,
        }
    );
    crate::message!(
        /// Positions, velocities and efforts of named joints.
        "sensor_msgs" / JointState {
            header: Header,
            name: Vec<String>,
            position: Vec<f64>,
            velocity: Vec<f64>,
            effort: Vec<f64>,
        }
    );
}

pub mod diagnostic_msgs {
    //! `diagnostic_msgs/DiagnosticArray` (`/diagnostics`).
    use crate::std_msgs::Header;
    crate::message!(
        /// A named value.
        "diagnostic_msgs" / KeyValue { key: String, value: String }
    );
    crate::message!(
        /// The health of one component (`level`: 0 OK, 1 WARN, 2 ERROR, 3 STALE).
        "diagnostic_msgs" / DiagnosticStatus {
            level: crate::Byte,
            name: String,
            message: String,
            hardware_id: String,
            values: Vec<KeyValue>,
        }
    );
    crate::message!(
        /// Statuses published together.
        "diagnostic_msgs" / DiagnosticArray { header: Header, status: Vec<DiagnosticStatus> }
    );

    /// `DiagnosticStatus` levels.
    pub mod level {
        pub const OK: u8 = 0;
        pub const WARN: u8 = 1;
        pub const ERROR: u8 = 2;
        pub const STALE: u8 = 3;
    }
}

pub mod msg {
    //! `pqm_msgs/msg`: the suite's own interfaces (see `msgs/msg/*.msg`).
    use crate::builtin_interfaces::Time;
    use crate::std_msgs::Header;

    crate::message!(
        /// A goal for one task (`/pqm/goal`).
        "pqm_msgs" / Goal { stamp: Time, task: String, values: Vec<f64> }
    );
    crate::message!(
        /// The simulator's state after a step (`/pqm/state`).
        "pqm_msgs" / State {
            header: Header,
            episode: u64,
            step: u32,
            observation: Vec<f32>,
            achieved_goal: Vec<f32>,
            desired_goal: Vec<f32>,
            explore: bool,
        }
    );
    crate::message!(
        /// An aimer's target state for a goal (`/pqm/target`).
        "pqm_msgs" / Target {
            header: Header,
            task: String,
            goal: Vec<f32>,
            episode: u64,
            step: u32,
            target_state: Vec<f32>,
            steps_to_go: f32,
        }
    );
    crate::message!(
        /// The actor's command for a state (`/pqm/action`).
        "pqm_msgs" / Action {
            header: Header,
            episode: u64,
            step: u32,
            action: Vec<f32>,
            steps_to_go: f32,
            weights_version: u64,
        }
    );
    crate::message!(
        /// One finished episode for the trainer (`/pqm/transitions`).
        "pqm_msgs" / TransitionBatch {
            header: Header,
            sim_id: String,
            seq: u64,
            episode: u64,
            env: String,
            task: String,
            test: bool,
            success: bool,
            weights_version: u64,
            state_dim: u32,
            action_dim: u32,
            states: Vec<f32>,
            actions: Vec<f32>,
            goal: Vec<f32>,
        }
    );
    crate::message!(
        /// A slice of a weights file (`/pqm/weights`).
        "pqm_msgs" / WeightsChunk {
            header: Header,
            version: u64,
            part: String,
            index: u32,
            count: u32,
            total_bytes: u64,
            hash: u64,
            data: Vec<u8>,
        }
    );

    impl State {
        /// Euclidean distance between the achieved and the desired goal,
        /// coordinate by coordinate as far as both go (Fetch: metres).
        pub fn goal_distance(&self) -> f32 {
            self.achieved_goal
                .iter()
                .zip(&self.desired_goal)
                .map(|(a, g)| (a - g).powi(2))
                .sum::<f32>()
                .sqrt()
        }
    }
}

pub mod lifecycle_msgs {
    //! `lifecycle_msgs`: managed nodes' states and transitions (REP-less
    //! ROS 2 design "Managed nodes"; rclcpp_lifecycle's services).
    crate::message!(
        /// A lifecycle state: `id` one of [`state`], `label` its name.
        "lifecycle_msgs" / State { id: u8, label: String }
    );
    crate::message!(
        /// A lifecycle transition: `id` one of [`transition`], `label` its name.
        "lifecycle_msgs" / Transition { id: u8, label: String }
    );
    crate::message!(
        /// A transition and the states it goes between.
        "lifecycle_msgs" / TransitionDescription {
            transition: Transition,
            start_state: State,
            goal_state: State,
        }
    );
    crate::message!(
        /// `~/transition_event`: a transition taken (`timestamp` in ns).
        "lifecycle_msgs" / TransitionEvent {
            timestamp: u64,
            transition: Transition,
            start_state: State,
            goal_state: State,
        }
    );

    /// `State.id` values.
    pub mod state {
        pub const UNKNOWN: u8 = 0;
        pub const UNCONFIGURED: u8 = 1;
        pub const INACTIVE: u8 = 2;
        pub const ACTIVE: u8 = 3;
        pub const FINALIZED: u8 = 4;
        pub const CONFIGURING: u8 = 10;
        pub const CLEANINGUP: u8 = 11;
        pub const SHUTTINGDOWN: u8 = 12;
        pub const ACTIVATING: u8 = 13;
        pub const DEACTIVATING: u8 = 14;
        pub const ERRORPROCESSING: u8 = 15;
    }

    /// `Transition.id` values.
    pub mod transition {
        pub const CONFIGURE: u8 = 1;
        pub const CLEANUP: u8 = 2;
        pub const ACTIVATE: u8 = 3;
        pub const DEACTIVATE: u8 = 4;
        pub const UNCONFIGURED_SHUTDOWN: u8 = 5;
        pub const INACTIVE_SHUTDOWN: u8 = 6;
        pub const ACTIVE_SHUTDOWN: u8 = 7;
        pub const ON_CONFIGURE_SUCCESS: u8 = 10;
        pub const ON_CONFIGURE_FAILURE: u8 = 11;
        pub const ON_CLEANUP_SUCCESS: u8 = 20;
        pub const ON_ACTIVATE_SUCCESS: u8 = 30;
        pub const ON_DEACTIVATE_SUCCESS: u8 = 40;
        pub const ON_SHUTDOWN_SUCCESS: u8 = 50;
    }
}

pub mod control_msgs {
    //! `control_msgs`: the gripper command ros2_control's gripper
    //! controllers take (`GripperCommand` action).
    crate::message!(
        /// A gripper gap (m) and the effort (N) it may use to get there.
        "control_msgs" / GripperCommand { position: f64, max_effort: f64 }
    );

    /// `control_msgs/action/GripperCommand` (ros2_control's
    /// `parallel_gripper_action_controller`, `gripper_action_controller`).
    pub mod gripper_command {
        /// Its `.action` definition (Jazzy's control_msgs, comments left out).
        pub const DEFINITION: &str = "GripperCommand command\n---\nfloat64 position\nfloat64 effort\nbool stalled\nbool reached_goal\n---\nfloat64 position\nfloat64 effort\nbool stalled\nbool reached_goal\n";
        /// The action's ROS name.
        pub const NAME: &str = "control_msgs/action/GripperCommand";

        crate::message!(
            /// The goal: the gap to reach.
            "control_msgs" / Goal { command: super::GripperCommand }
        );
        crate::message!(
            /// Where the gripper ended.
            "control_msgs" / Result { position: f64, effort: f64, stalled: bool, reached_goal: bool }
        );
        crate::message!(
            /// Where the gripper is.
            "control_msgs" / Feedback { position: f64, effort: f64, stalled: bool, reached_goal: bool }
        );
    }
}

pub mod action {
    //! `pqm_msgs/action`: the suite's actions (see `msgs/action/*.action`).
    //! Their parts are hashed from the `.action` text itself
    //! ([`add_to`]); a test compares these Rust types with its sections.

    /// `pqm_msgs/action/AchieveGoal`: take the arm to a goal of one task
    /// (`/pqm/achieve_goal`, served by fetch_sim in serve mode).
    pub mod achieve_goal {
        /// The `.action` file.
        pub const DEFINITION: &str = include_str!("../action/AchieveGoal.action");
        /// The action's ROS name.
        pub const NAME: &str = "pqm_msgs/action/AchieveGoal";

        crate::message!(
            /// The goal: a task's goal values, with an optional tolerance and
            /// time limit.
            "pqm_msgs" / Goal { task: String, values: Vec<f64>, tolerance: f64, timeout_s: f64 }
        );
        crate::message!(
            /// How the goal ended.
            "pqm_msgs" / Result {
                success: bool,
                error_code: u8,
                distance: f64,
                steps: u32,
                message: String,
            }
        );
        crate::message!(
            /// After every step.
            "pqm_msgs" / Feedback { distance: f64, steps_to_go: f32, step: u32, achieved: Vec<f64> }
        );

        /// `Result.error_code` values.
        pub mod error_code {
            pub const NONE: u8 = 0;
            pub const UNKNOWN_TASK: u8 = 1;
            pub const BAD_GOAL: u8 = 2;
            pub const TIMEOUT: u8 = 3;
            pub const PREEMPTED: u8 = 4;
            pub const CANCELED: u8 = 5;
            pub const NOT_ACTIVE: u8 = 6;
        }
    }

    /// Adds every action of this package (and the standard ones the
    /// suite uses) to `registry`.
    pub(crate) fn add_to(registry: &mut crate::type_hash::Registry) {
        use crate::control_msgs::gripper_command;
        registry
            .add_action(achieve_goal::NAME, achieve_goal::DEFINITION)
            .expect("AchieveGoal.action has three sections");
        registry
            .add_action(gripper_command::NAME, gripper_command::DEFINITION)
            .expect("GripperCommand has three sections");
    }
}

#[cfg(test)]
mod tests {
    use super::msg::*;
    use super::*;

    fn check<M: Message>() {
        let path = format!("{}/msg/{}.msg", env!("CARGO_MANIFEST_DIR"), M::NAME);
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let from_file = type_hash::msg_fields(&text);
        let from_rust: Vec<(String, String)> = M::fields()
            .into_iter()
            .map(|(n, t)| (n.to_string(), t))
            .collect();
        assert_eq!(
            from_rust,
            from_file,
            "{} differs from {path}",
            M::full_name()
        );
    }

    /// The standard types as their upstream `.msg` files (ROS 2 Jazzy's
    /// common_interfaces) declare them, comments left out.
    #[test]
    fn standard_types_match_their_upstream_definitions() {
        let upstream: [(Vec<(&str, String)>, &str); 4] = [
            (
                // Its field `type` is the Rust raw identifier `r#type`.
                visualization_msgs::Marker::fields(),
                "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\nvisualization_msgs/UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nvisualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials",
            ),
            (
                sensor_msgs::Image::fields(),
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data",
            ),
            (
                sensor_msgs::CameraInfo::fields(),
                "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi",
            ),
            (
                sensor_msgs::RegionOfInterest::fields(),
                "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify",
            ),
        ];
        for (ours, text) in upstream {
            let ours: Vec<(String, String)> =
                ours.into_iter().map(|(n, t)| (n.to_string(), t)).collect();
            assert_eq!(ours, type_hash::msg_fields(text));
        }
    }

    #[test]
    fn rust_types_match_their_msg_files() {
        check::<Goal>();
        check::<State>();
        check::<Target>();
        check::<Action>();
        check::<TransitionBatch>();
        check::<WeightsChunk>();
    }

    /// The goal action's Rust types are its `.action` file's sections, and
    /// its result codes the file's constants.
    #[test]
    fn the_goal_action_matches_its_action_file() {
        use crate::action::achieve_goal::{self, error_code};
        let text = achieve_goal::DEFINITION;
        let lines: Vec<&str> = text.lines().collect();
        let sections: Vec<String> = lines
            .split(|l| l.trim() == "---")
            .map(|s| s.join("\n"))
            .collect();
        let fields = |f: Vec<(&str, String)>| -> Vec<(String, String)> {
            f.into_iter().map(|(n, t)| (n.to_string(), t)).collect()
        };
        assert_eq!(
            fields(achieve_goal::Goal::fields()),
            type_hash::msg_fields(&sections[0])
        );
        assert_eq!(
            fields(achieve_goal::Result::fields()),
            type_hash::msg_fields(&sections[1])
        );
        assert_eq!(
            fields(achieve_goal::Feedback::fields()),
            type_hash::msg_fields(&sections[2])
        );
        for (name, code) in [
            ("NONE", error_code::NONE),
            ("UNKNOWN_TASK", error_code::UNKNOWN_TASK),
            ("BAD_GOAL", error_code::BAD_GOAL),
            ("TIMEOUT", error_code::TIMEOUT),
            ("PREEMPTED", error_code::PREEMPTED),
            ("CANCELED", error_code::CANCELED),
            ("NOT_ACTIVE", error_code::NOT_ACTIVE),
        ] {
            assert!(
                sections[1].contains(&format!("uint8 {name}={code}\n")),
                "{name}"
            );
        }
        let cmake = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/CMakeLists.txt"))
            .unwrap();
        assert!(
            cmake.contains("\"action/AchieveGoal.action\""),
            "CMakeLists.txt"
        );
    }

    #[test]
    fn the_gripper_command_types_match_their_definition() {
        use crate::control_msgs::gripper_command::{self, Feedback, Goal, Result};
        let lines: Vec<&str> = gripper_command::DEFINITION.lines().collect();
        let sections: Vec<String> = lines
            .split(|l| l.trim() == "---")
            .map(|s| s.join("\n"))
            .collect();
        let fields = |f: Vec<(&str, String)>| -> Vec<(String, String)> {
            f.into_iter().map(|(n, t)| (n.to_string(), t)).collect()
        };
        // The Rust field type names the package; the definition leaves it implicit.
        let goal = type_hash::msg_fields(
            &sections[0].replace("GripperCommand", "control_msgs/GripperCommand"),
        );
        assert_eq!(fields(Goal::fields()), goal);
        assert_eq!(
            fields(Result::fields()),
            type_hash::msg_fields(&sections[1])
        );
        assert_eq!(
            fields(Feedback::fields()),
            type_hash::msg_fields(&sections[2])
        );
    }

    #[test]
    fn every_msg_file_has_a_rust_type_and_is_in_cmakelists() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/msg");
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let mut ours = [
            Goal::NAME,
            State::NAME,
            Target::NAME,
            Action::NAME,
            TransitionBatch::NAME,
            WeightsChunk::NAME,
        ]
        .map(|n| format!("{n}.msg"))
        .to_vec();
        ours.sort();
        assert_eq!(names, ours);
        let cmake = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/CMakeLists.txt"))
            .unwrap();
        for n in &ours {
            assert!(
                cmake.contains(&format!("\"msg/{n}\"")),
                "{n} missing from CMakeLists.txt"
            );
        }
    }

    #[test]
    fn the_parser_sees_a_changed_field() {
        // The comparison above is only as good as the parser: a renamed or
        // retyped field must show up.
        let f = type_hash::msg_fields("# c\nfloat32 x  # trailing\nint32 N=3\nstring[] names\n");
        assert_eq!(
            f,
            vec![
                ("x".to_string(), "float32".to_string()),
                ("names".to_string(), "string[]".to_string())
            ]
        );
        assert_ne!(Goal::fields()[2], ("values", "float32[]".to_string()));
    }

    #[test]
    fn wire_names_follow_ros2() {
        assert_eq!(Goal::dds_type_name(), "pqm_msgs::msg::dds_::Goal_");
        assert_eq!(
            diagnostic_msgs::DiagnosticArray::full_name(),
            "diagnostic_msgs/DiagnosticArray"
        );
        assert_eq!(
            State::fields()[0],
            ("header", "std_msgs/Header".to_string())
        );
    }
}

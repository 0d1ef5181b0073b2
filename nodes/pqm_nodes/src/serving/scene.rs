//! The simulated scene as ROS 2 tools draw it: the robot's URDF on
//! `/robot_description`; `/tf` (every link on a moving joint in its
//! parent, the gripper and the object in `world`, every step);
//! `/tf_static` (the robot's base and the table in `world`, every link on
//! a fixed joint); and markers on `pqm/markers` for rviz2 (the goal and
//! the object from fetch_sim; an aimer's target from aimer_node, see
//! [`target_markers`]). Also the simulator's running clock, which `/clock`
//! and every stamp of a `use_sim_time` suite carry.

use crate::runtime::node::RosNode;
use crate::topics;
use anyhow::Result;
use pqm_envs::fetch::frames::{gripper_and_object, Frame, WORLD};
use pqm_envs::fetch::urdf::MeshUris;
use pqm_envs::fetch::FetchEnv;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::geometry_msgs::{Point, Pose, Quaternion, Transform, TransformStamped, Vector3};
use pqm_msgs::std_msgs::{self, ColorRGBA, Header};
use pqm_msgs::tf2_msgs::TFMessage;
use pqm_msgs::visualization_msgs::{shape, Marker, MarkerArray};
use ros2_client::Publisher;
use std::time::{Duration, Instant};

/// Markers go out at most this often per node (rviz2 redraws at ~30 Hz;
/// each sample costs the control loop's participant time).
const MARKER_PERIOD: Duration = Duration::from_millis(100);

/// The simulator's running time: the sum of every step's simulated
/// seconds since start-up, across episodes and resets, so it never goes
/// back (MuJoCo's own `time` restarts at each reset).
#[derive(Debug, Default, Clone, Copy)]
pub struct SimClock {
    nanos: u64,
}

impl SimClock {
    /// One step of `seconds` of simulated time.
    pub fn advance(&mut self, seconds: f64) {
        self.nanos += (seconds * 1e9).round() as u64;
    }

    /// The time now, as a stamp.
    pub fn stamp(&self) -> Time {
        Time::from_nanos(self.nanos)
    }
}

fn transform(f: &Frame, stamp: &Time) -> TransformStamped {
    let [x, y, z] = f.translation;
    let [qx, qy, qz, qw] = f.rotation;
    TransformStamped {
        header: Header::new(stamp.clone(), &f.parent),
        child_frame_id: f.child.clone(),
        transform: Transform {
            translation: Vector3 { x, y, z },
            rotation: Quaternion {
                x: qx,
                y: qy,
                z: qz,
                w: qw,
            },
        },
    }
}

/// A marker of `shape` at `at` in `world`, `size` metres across.
fn marker(
    ns: &str,
    id: i32,
    kind: i32,
    at: [f32; 3],
    size: f64,
    rgba: [f32; 4],
    stamp: &Time,
) -> Marker {
    let [r, g, b, a] = rgba;
    Marker {
        header: Header::new(stamp.clone(), WORLD),
        ns: ns.to_string(),
        id,
        r#type: kind,
        action: 0,
        pose: Pose {
            position: Point {
                x: f64::from(at[0]),
                y: f64::from(at[1]),
                z: f64::from(at[2]),
            },
            orientation: Quaternion::IDENTITY,
        },
        scale: Vector3 {
            x: size,
            y: size,
            z: size,
        },
        color: ColorRGBA { r, g, b, a },
        ..Marker::default()
    }
}

/// An aimer's target as markers (namespace `target/<task>`): a blue
/// sphere where the target state puts the gripper and, in the object
/// tasks, a green cube where it puts the object.
pub fn target_markers(task: &str, target_state: &[f32], stamp: &Time) -> Option<MarkerArray> {
    let (gripper, object) = gripper_and_object(target_state)?;
    let ns = format!("target/{task}");
    let mut markers = vec![marker(
        &ns,
        0,
        shape::SPHERE,
        gripper,
        0.04,
        [0.2, 0.4, 1.0, 0.6],
        stamp,
    )];
    if let Some(o) = object {
        markers.push(marker(
            &ns,
            1,
            shape::CUBE,
            o,
            0.05,
            [0.2, 0.9, 0.3, 0.6],
            stamp,
        ));
    }
    Some(MarkerArray { markers })
}

/// Throttles a node's markers to [`MARKER_PERIOD`].
#[derive(Debug, Default)]
pub struct MarkerPace {
    last: Option<Instant>,
}

impl MarkerPace {
    /// Whether markers are due now (and if so, counts them as sent).
    pub fn due(&mut self) -> bool {
        let due = self.last.is_none_or(|t| t.elapsed() >= MARKER_PERIOD);
        if due {
            self.last = Some(Instant::now());
        }
        due
    }
}

/// fetch_sim's scene publishers.
pub struct Scene {
    /// Kept for late joiners of `/tf_static` and `/robot_description`
    /// (transient-local).
    _fixed: Publisher<TFMessage>,
    _description: Publisher<std_msgs::String>,
    tf: Publisher<TFMessage>,
    markers: Publisher<MarkerArray>,
    pace: MarkerPace,
}

impl Scene {
    /// Creates the writers and publishes the robot's URDF on
    /// `/robot_description` and the fixed frames on `/tf_static`
    /// (transient-local: late joiners get them too).
    pub fn start(node: &mut RosNode, env: &FetchEnv, stamp: &Time) -> Result<Self> {
        let description = node.publisher::<std_msgs::String>(&topics::ROBOT_DESCRIPTION)?;
        let _ = description.publish(std_msgs::String {
            data: env.urdf(&MeshUris::LocalFiles),
        });
        let fixed = node.publisher::<TFMessage>(&topics::TF_STATIC)?;
        let _ = fixed.publish(TFMessage {
            transforms: env
                .fixed_frames()
                .iter()
                .map(|f| transform(f, stamp))
                .collect(),
        });
        Ok(Self {
            _fixed: fixed,
            _description: description,
            tf: node.publisher::<TFMessage>(&topics::TF)?,
            markers: node.publisher::<MarkerArray>(&topics::MARKERS)?,
            pace: MarkerPace::default(),
        })
    }

    /// `/tf` for the scene now and, when due, the markers of the object
    /// and of `goal` (a red sphere of the success distance's diameter;
    /// deleted when there is none).
    pub fn publish(&mut self, env: &FetchEnv, goal: Option<&[f32]>, stamp: &Time) {
        let moving = env.moving_frames();
        let _ = self.tf.publish(TFMessage {
            transforms: moving.iter().map(|f| transform(f, stamp)).collect(),
        });
        if !self.pace.due() {
            return;
        }
        let mut markers = Vec::new();
        if let Some(object) = moving.iter().find(|f| f.child == "object") {
            let at = object.translation.map(|x| x as f32);
            let mut m = marker(
                "object",
                0,
                shape::CUBE,
                at,
                0.05,
                [0.9, 0.6, 0.1, 1.0],
                stamp,
            );
            let [x, y, z, w] = object.rotation;
            m.pose.orientation = Quaternion { x, y, z, w };
            markers.push(m);
        }
        let diameter = 2.0 * pqm_envs::fetch::DISTANCE_THRESHOLD;
        match goal.filter(|g| g.len() == 3) {
            Some(g) => markers.push(marker(
                "goal",
                0,
                shape::SPHERE,
                [g[0], g[1], g[2]],
                diameter,
                [1.0, 0.1, 0.1, 0.5],
                stamp,
            )),
            None => {
                let mut m = marker(
                    "goal",
                    0,
                    shape::SPHERE,
                    [0.0; 3],
                    diameter,
                    [0.0; 4],
                    stamp,
                );
                m.action = 2;
                markers.push(m);
            }
        }
        let _ = self.markers.publish(MarkerArray { markers });
    }
}

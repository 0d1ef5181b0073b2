//! Goals in standard types, as rviz2 and perception nodes send them:
//! `geometry_msgs/PointStamped` on `/clicked_point` (rviz2's Publish Point)
//! and `geometry_msgs/PoseStamped` on `/goal_pose` (rviz2's Goal Pose),
//! each a goal of a configured task (`clicked_point_task`,
//! `goal_pose_task`) at the point, or the pose's position. The point's
//! frame is `world` or one that `/tf_static` places in `world` (`base_link`,
//! `table`); another frame is refused and counted. The goal then goes
//! through the same check as `pqm/goal`'s.

use crate::counters::Counter;
use crate::runtime::node::{BadParameter, Health, RosNode};
use crate::topics;
use anyhow::Result;
use pqm_envs::fetch::frames::WORLD;
use pqm_envs::fetch::pose::Pose;
use pqm_envs::fetch::FetchEnv;
use pqm_envs::GoalSpace;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::geometry_msgs::{Point, PointStamped, PoseStamped};
use pqm_msgs::msg::Goal;
use ros2_client::Subscription;

/// Where a standard goal comes from, and the task it is a goal of.
enum Input {
    Point(Subscription<PointStamped>),
    Pose(Subscription<PoseStamped>),
}

/// A standard input and its task: name, and the axis of each goal value.
struct Source {
    input: Input,
    task: String,
    axes: Vec<usize>,
}

/// The standard goal inputs that are on, and the frames they resolve.
pub(super) struct StandardGoals {
    sources: Vec<Source>,
    /// Frames a goal may be given in, each as its pose in `world`.
    frames: Vec<(String, Pose)>,
}

impl StandardGoals {
    /// The inputs whose task parameter is set (`None`: none is); a task
    /// the arm does not serve stops start-up naming the parameter.
    pub(super) fn start(
        node: &mut RosNode,
        clicked_point_task: &str,
        goal_pose_task: &str,
        spaces: &[GoalSpace],
        env: &FetchEnv,
    ) -> Result<Option<Self>> {
        let mut sources = Vec::new();
        for (param, task) in [
            ("clicked_point_task", clicked_point_task),
            ("goal_pose_task", goal_pose_task),
        ] {
            if task.is_empty() {
                continue;
            }
            let space = spaces.iter().find(|s| s.name == task).ok_or_else(|| {
                let served: Vec<&str> = spaces.iter().map(|s| s.name.as_str()).collect();
                BadParameter(format!(
                    "parameter `{param}` = {task}: the arm serves {}",
                    served.join(", ")
                ))
            })?;
            let input = if param == "clicked_point_task" {
                Input::Point(node.subscription(&topics::CLICKED_POINT)?)
            } else {
                Input::Pose(node.subscription(&topics::GOAL_POSE)?)
            };
            sources.push(Source {
                input,
                task: task.to_string(),
                axes: space.coordinates.iter().map(|c| c.axis()).collect(),
            });
        }
        if sources.is_empty() {
            return Ok(None);
        }
        Ok(Some(Self {
            sources,
            frames: world_frames(env),
        }))
    }

    /// The next goal waiting on an input, as a `pqm/goal` goal of its task
    /// in `world` (points in an unknown frame refused and counted).
    pub(super) fn take(&self, health: &Health, stamp: &Time) -> Option<Goal> {
        for source in &self.sources {
            loop {
                let (frame, point) = match &source.input {
                    Input::Point(sub) => match sub.take() {
                        Ok(Some((m, _))) => (m.header.frame_id, m.point),
                        _ => break,
                    },
                    Input::Pose(sub) => match sub.take() {
                        Ok(Some((m, _))) => (m.header.frame_id, m.pose.position),
                        _ => break,
                    },
                };
                let Some(p) = self.in_world(&frame, &point) else {
                    let known: Vec<&str> = self.frames.iter().map(|(f, _)| f.as_str()).collect();
                    health.warn(
                        Counter::GoalsUnknownFrame,
                        format_args!(
                            "goal for `{}` refused: unknown frame `{}` (frames: {})",
                            source.task,
                            frame.escape_debug(),
                            known.join(", ")
                        ),
                    );
                    continue;
                };
                return Some(Goal {
                    stamp: stamp.clone(),
                    task: source.task.clone(),
                    values: source.axes.iter().map(|&a| p[a]).collect(),
                });
            }
        }
        None
    }

    /// `point` of `frame` in `world` (`None`: a frame not known).
    fn in_world(&self, frame: &str, point: &Point) -> Option<[f64; 3]> {
        let frame = frame.trim_start_matches('/');
        let (_, pose) = self.frames.iter().find(|(f, _)| f == frame)?;
        Some(pose.apply([point.x, point.y, point.z]))
    }
}

/// `world` and the fixed frames `/tf_static` places in it, as poses in `world`.
pub(super) fn world_frames(env: &FetchEnv) -> Vec<(String, Pose)> {
    let mut frames = vec![(WORLD.to_string(), Pose::IDENTITY)];
    for f in env.fixed_frames().into_iter().filter(|f| f.parent == WORLD) {
        let [x, y, z, w] = f.rotation;
        frames.push((f.child, Pose::new(f.translation, [w, x, y, z])));
    }
    frames
}

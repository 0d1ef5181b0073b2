//! Teleop in: `geometry_msgs/TwistStamped` (or, with `teleop_stamped:
//! false`, plain `geometry_msgs/Twist`) on `cmd_twist`, as
//! teleop_twist_keyboard and teleop_twist_joy publish them (remapped from
//! `cmd_vel`), moves the idle arm's gripper at the commanded linear
//! velocity; the fingers keep their last command. A command lasts
//! `teleop_timeout_s`; while a goal executes, commands are refused and
//! counted. The velocity's frame is the header's (`base_link` when empty,
//! or `world`, or another frame `/tf_static` places in `world`).

use super::standard_goals::world_frames;
use crate::counters::Counter;
use crate::runtime::node::{Health, RosNode};
use crate::topics;
use anyhow::Result;
use pqm_envs::fetch::pose::Pose;
use pqm_envs::fetch::FetchEnv;
use pqm_msgs::geometry_msgs::{Twist, TwistStamped};
use ros2_client::Subscription;
use std::time::{Duration, Instant};

/// The command reader, of the type `teleop_stamped` chose (one type per topic).
enum Input {
    Stamped(Subscription<TwistStamped>),
    Plain(Subscription<Twist>),
}

/// Teleop commands and the latest one.
pub(super) struct Teleop {
    input: Input,
    /// Frames a command may be given in, each as its pose in `world`.
    frames: Vec<(String, Pose)>,
    /// The latest command's velocity in world axes, and when it came.
    latest: Option<([f64; 3], Instant)>,
    timeout: Duration,
}

/// The frame of a twist without one (teleop_twist_keyboard's `cmd_vel` is
/// the robot base's).
const DEFAULT_FRAME: &str = "base_link";

impl Teleop {
    /// Reads `cmd_twist` as `TwistStamped` (`stamped`) or `Twist`.
    pub(super) fn start(
        node: &mut RosNode,
        stamped: bool,
        timeout: Duration,
        env: &FetchEnv,
    ) -> Result<Self> {
        let input = if stamped {
            Input::Stamped(node.subscription(&topics::CMD_TWIST)?)
        } else {
            Input::Plain(
                node.subscription_named(topics::CMD_TWIST.name, &topics::CMD_TWIST.reader)?,
            )
        };
        Ok(Self {
            input,
            frames: world_frames(env),
            latest: None,
            timeout,
        })
    }

    /// The gripper velocity (m/s, world axes) commanded now: the newest
    /// command, while it is younger than the timeout.
    pub(super) fn velocity(&mut self, health: &Health) -> Option<[f64; 3]> {
        while let Some((frame, twist)) = self.take() {
            match self.in_world(&frame, &twist) {
                Some(v) => {
                    health.count(Counter::TeleopCommands, 1);
                    self.latest = Some((v, Instant::now()));
                }
                None => health.warn(
                    Counter::TeleopRefused,
                    format_args!(
                        "teleop command refused: frame `{}` unknown or velocity not finite ({:?})",
                        frame.escape_debug(),
                        twist.linear
                    ),
                ),
            }
        }
        let (v, at) = self.latest?;
        (at.elapsed() <= self.timeout).then_some(v)
    }

    /// Refuses (and counts) the commands that came while a goal executes.
    pub(super) fn refuse_pending(&mut self, health: &Health) {
        self.latest = None;
        while self.take().is_some() {
            health.warn(
                Counter::TeleopRefused,
                "teleop command refused: a goal is executing (cancel it first)",
            );
        }
    }

    /// The next command and its frame.
    fn take(&self) -> Option<(String, Twist)> {
        match &self.input {
            Input::Stamped(sub) => match sub.take() {
                Ok(Some((m, _))) => Some((m.header.frame_id, m.twist)),
                _ => None,
            },
            Input::Plain(sub) => match sub.take() {
                Ok(Some((m, _))) => Some((String::new(), m)),
                _ => None,
            },
        }
    }

    /// The linear velocity of `twist` (given in `frame`) in world axes.
    fn in_world(&self, frame: &str, twist: &Twist) -> Option<[f64; 3]> {
        let v = [twist.linear.x, twist.linear.y, twist.linear.z];
        if v.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let frame = match frame.trim_start_matches('/') {
            "" => DEFAULT_FRAME,
            f => f,
        };
        let (_, pose) = self.frames.iter().find(|(f, _)| f == frame)?;
        Some(Pose::new([0.0; 3], pose.rotation).apply(v))
    }
}

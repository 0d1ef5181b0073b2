//! pqm_node's standard command output: each action as the gripper's
//! velocity, `geometry_msgs/TwistStamped` on `pqm/cmd_twist` in frame
//! `base_link`, as MoveIt Servo's `delta_twist_cmds` takes it (remap the
//! topic there): linear = the action's Cartesian step over the control
//! period, capped at `twist_max_speed_m_s` (direction kept), angular zero,
//! stamped with the state's time (Servo drops commands 0.1 s old). The
//! velocity is turned from `world` into `base_link` by the base's rotation
//! on `/tf_static` (the identity until it is heard).

use crate::runtime::node::RosNode;
use crate::topics;
use anyhow::Result;
use pqm_envs::fetch::pose::Pose;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::geometry_msgs::{Twist, TwistStamped, Vector3};
use pqm_msgs::std_msgs::Header;
use pqm_msgs::tf2_msgs::TFMessage;
use ros2_client::{Publisher, Subscription};

/// The frame the twist is given in.
pub const TWIST_FRAME: &str = "base_link";

/// The twist writer and what it converts with.
pub struct TwistOut {
    publisher: Publisher<TwistStamped>,
    tf_static: Subscription<TFMessage>,
    /// `world` axes to `base_link` axes.
    to_base: Pose,
    period_s: f64,
    max_speed: f64,
}

impl TwistOut {
    /// Publishes on `pqm/cmd_twist` for a control period of `period_s`.
    pub fn start(node: &mut RosNode, period_s: f64, max_speed: f64) -> Result<Self> {
        Ok(Self {
            publisher: node.publisher(&topics::PQM_CMD_TWIST)?,
            tf_static: node.subscription(&topics::TF_STATIC)?,
            to_base: Pose::IDENTITY,
            period_s,
            max_speed,
        })
    }

    /// A new speed cap (the parameter is dynamic).
    pub fn set_max_speed(&mut self, max_speed: f64) {
        self.max_speed = max_speed;
    }

    /// The twist of `action` (its first three values the position step),
    /// stamped `stamp`.
    pub fn publish(&mut self, action: &[f32], stamp: &Time) {
        self.follow_tf_static();
        let _ = self.publisher.publish(self.twist_of(action, stamp));
    }

    /// [`Self::publish`]'s message.
    fn twist_of(&self, action: &[f32], stamp: &Time) -> TwistStamped {
        let [x, y, z] = base_velocity(action, self.period_s, self.max_speed, &self.to_base);
        TwistStamped {
            header: Header::new(stamp.clone(), TWIST_FRAME),
            twist: Twist {
                linear: Vector3 { x, y, z },
                angular: Vector3::default(),
            },
        }
    }

    /// Takes `base_link`'s rotation in `world` from `/tf_static`.
    fn follow_tf_static(&mut self) {
        while let Ok(Some((m, _))) = self.tf_static.take() {
            let base = m.transforms.iter().find(|t| {
                t.header.frame_id == pqm_envs::fetch::frames::WORLD
                    && t.child_frame_id == TWIST_FRAME
            });
            if let Some(t) = base {
                let q = &t.transform.rotation;
                self.to_base = Pose::new([0.0; 3], [q.w, q.x, q.y, q.z]).inverse();
            }
        }
    }
}

/// The gripper velocity of `action` taken every `period_s` (m/s), at most
/// `max_speed` (its direction kept), in the axes `to_base` turns world's into.
fn base_velocity(action: &[f32], period_s: f64, max_speed: f64, to_base: &Pose) -> [f64; 3] {
    let world = pqm_envs::fetch::velocity_of_action(action, period_s);
    let speed = world.iter().map(|v| v * v).sum::<f64>().sqrt();
    let scale = if speed > max_speed {
        max_speed / speed
    } else {
        1.0
    };
    to_base.apply(world.map(|v| v * scale))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_action_is_its_step_over_the_period_capped_and_in_base_axes() {
        // 0.5 of the 0.05 m step in 0.04 s: 0.625 m/s along x.
        let v = base_velocity(&[0.5, 0.0, -0.2, 1.0], 0.04, 10.0, &Pose::IDENTITY);
        assert!(
            (v[0] - 0.625).abs() < 1e-6 && (v[2] + 0.25).abs() < 1e-6,
            "{v:?}"
        );
        let capped = base_velocity(&[0.0, 0.0, -1.0, 0.0], 0.04, 0.5, &Pose::IDENTITY);
        assert!((capped[2] + 0.5).abs() < 1e-9, "{capped:?}");
        // A base turned 90 degrees about z sees world x as its -y.
        let turned = Pose::turn([0.0, 0.0, 1.0], std::f64::consts::FRAC_PI_2).inverse();
        let b = base_velocity(&[0.4, 0.0, 0.0, 0.0], 0.04, 10.0, &turned);
        assert!(b[0].abs() < 1e-6 && (b[1] + 0.5).abs() < 1e-6, "{b:?}");
    }
}

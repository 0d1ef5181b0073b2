//! pqm_node's gripper command for a real arm: the finger part of each
//! action as a `control_msgs/action/GripperCommand` goal to the action
//! `gripper_action` (ros2_control's gripper controllers serve it, e.g.
//! `/gripper_controller/gripper_cmd`); off while the name is empty. The
//! finger command in [-1, 1] maps linearly onto the gap
//! `gripper_closed_m`..`gripper_open_m`; a goal goes out when the gap
//! moves by more than a fifth of its range, at most every 0.2 s, so the
//! controller is not flooded with one goal per step.

use crate::runtime::actions::Wire;
use crate::runtime::node::RosNode;
use anyhow::{anyhow, Result};
use pqm_msgs::control_msgs::gripper_command::{Feedback, Goal, Result as Outcome};
use pqm_msgs::control_msgs::GripperCommand;
use ros2_client::ActionTypeName;
use std::time::{Duration, Instant};

type Client = ros2_client::ActionClient<Wire<Goal>, Wire<Outcome>, Wire<Feedback>>;

/// Goals are sent at most this often.
const MIN_INTERVAL: Duration = Duration::from_millis(200);

/// The gripper action client and what it last sent.
pub struct GripperOut {
    client: Client,
    closed_m: f64,
    open_m: f64,
    max_effort: f64,
    last: Option<(f64, Instant)>,
    /// Goals sent (for the log at the end).
    pub sent: u64,
}

impl GripperOut {
    /// A client of the action `name` (resolved in the node's namespace).
    pub fn start(
        node: &mut RosNode,
        name: &str,
        closed_m: f64,
        open_m: f64,
        max_effort: f64,
    ) -> Result<Self> {
        let action_name = node.name_of(name)?;
        let mapping = node.service_mapping();
        let client = node
            .ros2()
            .create_action_client(
                mapping,
                &action_name,
                &ActionTypeName::new("control_msgs", "GripperCommand"),
                crate::runtime::actions::client_qos(),
            )
            .map_err(|e| anyhow!("gripper action {name}: {e:?}"))?;
        Ok(Self {
            client,
            closed_m,
            open_m,
            max_effort,
            last: None,
            sent: 0,
        })
    }

    /// Sends the gap of finger command `fingers` when it moved enough.
    pub fn command(&mut self, fingers: f32) {
        // Replies are not waited for; drop them as they come.
        while let Ok(Some(_)) = self.client.goal_client().receive_response() {}
        let position = gap_of(fingers, self.closed_m, self.open_m);
        let due = match self.last {
            None => true,
            Some((last, at)) => {
                (position - last).abs() > 0.2 * (self.open_m - self.closed_m).abs()
                    && at.elapsed() >= MIN_INTERVAL
            }
        };
        if !due {
            return;
        }
        let goal = Goal {
            command: GripperCommand {
                position,
                max_effort: self.max_effort,
            },
        };
        if self.client.send_goal(Wire(goal)).is_ok() {
            self.last = Some((position, Instant::now()));
            self.sent += 1;
        }
    }
}

/// The gap (m) of finger command `fingers` in [-1, 1]: -1 closed, 1 open.
fn gap_of(fingers: f32, closed_m: f64, open_m: f64) -> f64 {
    let open_share = (f64::from(fingers.clamp(-1.0, 1.0)) + 1.0) / 2.0;
    closed_m + open_share * (open_m - closed_m)
}

#[cfg(test)]
mod tests {
    use super::gap_of;

    #[test]
    fn finger_commands_map_onto_the_gap_range() {
        assert_eq!(gap_of(-1.0, 0.0, 0.1), 0.0);
        assert_eq!(gap_of(1.0, 0.0, 0.1), 0.1);
        assert!((gap_of(0.0, 0.0, 0.1) - 0.05).abs() < 1e-12);
        assert_eq!(gap_of(7.0, 0.02, 0.08), 0.08);
    }
}

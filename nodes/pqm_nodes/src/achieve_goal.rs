//! The goal action `pqm/achieve_goal` (`pqm_msgs/action/AchieveGoal`): "go
//! there and tell me when you are done". Its name, type and endpoints,
//! shared by fetch_sim's server ([`crate::fetch_sim::goal_server`]) and its
//! clients (`pqm goal --action`, the serving benchmark, the tests).

use crate::runtime::actions::{client_qos, Wire};
use crate::runtime::node::RosNode;
use anyhow::{anyhow, Result};
use pqm_msgs::action::achieve_goal::{Feedback, Goal as ActionGoal, Result as Outcome};
use ros2_client::ActionTypeName;
use std::time::Duration;

/// The action's name, relative (in the suite's namespace).
pub const NAME: &str = "pqm/achieve_goal";

/// The server's endpoints.
pub type Server = ros2_client::ActionServer<Wire<ActionGoal>, Wire<Outcome>, Wire<Feedback>>;
/// A client's endpoints.
pub type Client = ros2_client::ActionClient<Wire<ActionGoal>, Wire<Outcome>, Wire<Feedback>>;

/// `pqm_msgs/action/AchieveGoal`.
pub fn type_name() -> ActionTypeName {
    ActionTypeName::new("pqm_msgs", "AchieveGoal")
}

/// A client of the goal action on `node` (in its namespace and service
/// layout): what `pqm goal --action`, the serving benchmark and the tests
/// send goals with.
pub fn client(node: &mut RosNode) -> Result<Client> {
    let name = node.name_of(NAME)?;
    let mapping = node.service_mapping();
    node.ros2()
        .create_action_client(mapping, &name, &type_name(), client_qos())
        .map_err(|e| anyhow!("action client {NAME}: {e:?}"))
}

/// Waits (at most `limit`) until `client`'s goal and result services are
/// matched; whether they were.
pub fn wait_for_server(node: &mut RosNode, client: &Client, limit: Duration) -> bool {
    let ros2 = &*node.ros2();
    smol::block_on(smol::future::or(
        async {
            client.goal_client().wait_for_service(ros2).await;
            client.result_client().wait_for_service(ros2).await;
            true
        },
        async {
            smol::Timer::after(limit).await;
            false
        },
    ))
}

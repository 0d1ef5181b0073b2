//! ROS 2 actions as the suite speaks them: its own message types on the
//! wire, and rcl_action's default QoS for servers and clients.

use crate::topics::{latched, reliable};
use ros2_client::action::{ActionClientQosPolicies, ActionServerQosPolicies};
use serde::{Deserialize, Serialize};

/// A `pqm_msgs` type as ros2-client sends it (the same CDR bytes).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Wire<T>(pub T);
impl<T: pqm_msgs::Message> ros2_client::Message for Wire<T> {}

/// ROS 2's action QoS (rcl_action's defaults): services and feedback
/// reliable and volatile, the status topic transient-local keeping the last
/// array, so a late client sees every goal's state.
pub fn server_qos() -> ActionServerQosPolicies {
    ActionServerQosPolicies {
        goal_service: reliable(10),
        result_service: reliable(10),
        cancel_service: reliable(10),
        feedback_publisher: reliable(10),
        status_publisher: latched(1),
    }
}

/// The client side of [`server_qos`].
pub fn client_qos() -> ActionClientQosPolicies {
    ActionClientQosPolicies {
        goal_service: reliable(10),
        result_service: reliable(10),
        cancel_service: reliable(10),
        feedback_subscription: reliable(10),
        status_subscription: latched(1),
    }
}

//! fetch_sim's `~/reset` service (`std_srvs/srv/Trigger`): a new scene (the
//! arm back at its start, a new object on the table), as a robot driver's
//! reset would do, e.g. `ros2 service call /fetch_sim/reset std_srvs/srv/Trigger`.

use crate::runtime::node::RosNode;
use anyhow::{anyhow, Result};
use ros2_client::{Name, Server, ServiceTypeName};
use serde::{Deserialize, Serialize};

/// `std_srvs/srv/Trigger_Request`: no fields (ROS sends one placeholder byte).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}

/// `std_srvs/srv/Trigger_Response`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct TriggerResponse {
    pub success: bool,
    pub message: String,
}
impl ros2_client::Message for TriggerResponse {}

/// The `~/reset` server.
pub struct ResetService {
    server: Server<TriggerRequest, TriggerResponse>,
}

impl ResetService {
    /// Offers `<node>/reset` in the node's service layout (as its parameter
    /// services: `RMW_IMPLEMENTATION`'s).
    pub fn start(node: &mut RosNode) -> Result<Self> {
        let fqn = node.fqn();
        let name = Name::new(&fqn, "reset").map_err(|e| anyhow!("service {fqn}/reset: {e:?}"))?;
        let qos = crate::topics::reliable(8);
        let mapping = node.service_mapping();
        let server = node
            .ros2()
            .create_server(
                mapping,
                &name,
                &ServiceTypeName::new("std_srvs", "Trigger"),
                qos.clone(),
                qos,
            )
            .map_err(|e| anyhow!("service {fqn}/reset: {e:?}"))?;
        Ok(Self { server })
    }

    /// Answers a pending request, if any, with what `reset` does (its text,
    /// or its error as `success: false`); true when one was answered.
    pub fn serve(&self, reset: impl FnOnce() -> Result<String>) -> bool {
        let Ok(Some((id, _))) = self.server.receive_request() else {
            return false;
        };
        let response = match reset() {
            Ok(message) => TriggerResponse {
                success: true,
                message,
            },
            Err(e) => TriggerResponse {
                success: false,
                message: format!("{e:#}"),
            },
        };
        if let Err(e) = self.server.send_response(id, response) {
            tracing::warn!(target: "pqm", "cannot answer ~/reset: {e:?}");
        }
        true
    }
}

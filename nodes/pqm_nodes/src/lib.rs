//! The pqm ROS 2 node suite on ros2-client (pure-Rust DDS, no ROS install):
//! a shared node runner ([`node`]: `--ros-args`, parameters, logging,
//! diagnostics, shutdown), the topic table ([`topics`]), and the nodes'
//! logic, each a thin adapter between topics and `pqm_core` / `pqm_envs`.

pub mod aimer_node;
pub mod camera;
pub mod counters;
pub mod goal_action;
pub mod goal_policy;
pub mod gripper_out;
pub mod health;
pub mod hold;
pub mod lifecycle;
mod logging;
pub mod model;
pub mod node;
pub mod params;
pub mod policy_node;
pub mod reset_service;
pub mod ros_args;
pub mod scene;
pub mod scheduling;
pub mod security;
pub mod sim_node;
pub mod topics;
pub mod trainer_node;
pub mod transitions;
pub mod twist_out;

/// The endpoint types [`node::RosNode`] hands out, for adapters that keep them.
pub use ros2_client::{Publisher, Subscription};

//! The pqm ROS 2 node suite on ros2-client (pure-Rust DDS, no ROS install).
//! One folder per node executable, named as it is ([`fetch_sim`],
//! [`pqm_node`], [`aimer_node`], [`trainer_node`]), each a thin adapter
//! between topics and `pqm_core` / `pqm_envs`; what the nodes share apart:
//! the ROS runtime ([`runtime`]: node runner, `--ros-args`, parameters,
//! logging, diagnostics, lifecycle, security, shutdown), the serving nodes'
//! model, goal check and scene ([`serving`]), the topic table ([`topics`]),
//! the `/diagnostics` counters ([`counters`]) and the goal action's
//! interface ([`achieve_goal`]). No node imports another.

// No function over 80 lines (clippy.toml); clippy -D warnings makes it an error.
#![warn(clippy::too_many_lines)]

pub mod achieve_goal;
pub mod aimer_node;
pub mod counters;
pub mod fetch_sim;
pub mod pqm_node;
pub mod runtime;
pub mod serving;
pub mod topics;
pub mod trainer_node;

/// The endpoint types [`runtime::node::RosNode`] hands out, for adapters that keep them.
pub use ros2_client::{Publisher, Subscription};

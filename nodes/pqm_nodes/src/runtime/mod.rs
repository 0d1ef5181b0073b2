//! The ROS 2 runtime every node runs on, knowing nothing of any node: the
//! node runner ([`node`]: `--ros-args`, `ROS_DOMAIN_ID`, declared
//! parameters served to `ros2 param`, clean shutdown), parameters
//! ([`params`]), `tracing` to stderr and `/rosout`, health on
//! `/diagnostics` ([`health`]), lifecycle management ([`lifecycle`]), DDS
//! Security ([`security`]), CPU placement ([`scheduling`]), waiting takes
//! ([`take`]) and actions' wire types and QoS ([`actions`]).

pub mod actions;
pub mod health;
pub mod lifecycle;
mod logging;
pub mod node;
pub mod params;
pub mod ros_args;
pub mod scheduling;
pub mod security;
pub mod take;

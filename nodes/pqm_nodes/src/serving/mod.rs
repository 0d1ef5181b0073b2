//! What the serving nodes (fetch_sim, pqm_node, the aimers) and the trainer
//! share: the networks and their weights on the wire ([`model`]), the one
//! goal check of `pqm/goal` and the goal action ([`goal_policy`]), the
//! task file's goal spaces ([`task_file`]), the states a node acts on
//! ([`inputs`]) and the scene's markers ([`scene`]).

pub mod goal_policy;
pub mod inputs;
pub mod model;
pub mod scene;
pub mod task_file;

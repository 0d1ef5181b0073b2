//! The task file (`task_file`, as params/tasks.yaml): the goal spaces a
//! node serves or trains, read in this one place for every node.

use crate::runtime::node::BadParameter;
use anyhow::Result;
use pqm_envs::goal_space::GoalSpace;

/// The goal spaces `names` name: those of the task file (`task_file`, may
/// be empty), else the built-in ones; an unknown name, or a bad file, stops
/// start-up naming the parameter.
pub fn resolve_spaces(
    names: &[String],
    task_file: &str,
    has_object: bool,
) -> Result<Vec<GoalSpace>> {
    let defined = if task_file.is_empty() {
        Vec::new()
    } else {
        let text = std::fs::read_to_string(task_file).map_err(|e| {
            BadParameter(format!(
                "parameter `task_file` = {task_file}: cannot read it: {e}"
            ))
        })?;
        pqm_envs::goal_space::parse_goal_spaces(&text, has_object)
            .map_err(|e| BadParameter(format!("parameter `task_file` = {task_file}: {e}")))?
    };
    pqm_envs::goal_space::resolve(names, &defined).map_err(|e| {
        BadParameter(format!(
            "parameter `tasks`: {e} (others are defined in task_file)"
        ))
        .into()
    })
}

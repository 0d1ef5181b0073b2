//! The checks every goal on `pqm/goal` passes, the same in the aimers and
//! the simulator (so both accept, clamp or refuse the same goals): task,
//! size, finiteness and the reachable workspace.

use crate::node::Health;
use crate::params::{ParamSpec, Params, Range};
use pqm_msgs::msg::Goal;
use ros2_client::ParameterValue as V;

/// The tasks goals may name (the Fetch tasks, as `task_of_env` names them).
pub const TASKS: [&str; 4] = ["reach", "push", "slide", "pick_and_place"];

/// The parameters of [`GoalPolicy`], declared by every node that takes goals.
pub fn goal_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::new(
            "workspace_min",
            V::DoubleArray(vec![1.0, 0.3, 0.35]),
            Range::Len(3),
            "lowest reachable goal (x, y, z in metres)",
        ),
        ParamSpec::new(
            "workspace_max",
            V::DoubleArray(vec![1.7, 1.2, 1.0]),
            Range::Len(3),
            "highest reachable goal (x, y, z in metres)",
        ),
        ParamSpec::new(
            "out_of_workspace",
            V::String("reject".into()),
            Range::OneOf(&["reject", "clamp"]),
            "a goal outside the workspace is rejected, or clamped into it with a warning",
        ),
        ParamSpec::new(
            "max_goal_values",
            V::Integer(64),
            Range::Int(1, 1_000_000),
            "goals with more values are refused before any other check",
        ),
    ]
}

/// Goal checks of an aimer or a serving simulator.
#[derive(Debug, Clone)]
pub struct GoalPolicy {
    pub task: String,
    pub dim: usize,
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub clamp: bool,
    pub max_values: usize,
}

/// What to do with a goal.
#[derive(Debug, PartialEq)]
pub enum GoalVerdict {
    /// Another task's goal: not ours to answer.
    OtherTask,
    /// A task no aimer can serve (the reason names it).
    UnknownTask(String),
    Accept(Vec<f32>),
    /// Accepted after clamping into the workspace (the warning says how).
    Clamped(Vec<f32>, String),
    Reject(String),
}

impl GoalPolicy {
    /// Checks a goal: task, size, finiteness, workspace.
    pub fn judge(&self, g: &Goal) -> GoalVerdict {
        if g.task != self.task {
            if TASKS.contains(&g.task.as_str()) {
                return GoalVerdict::OtherTask;
            }
            return GoalVerdict::UnknownTask(format!(
                "goal rejected: unknown task `{}` (tasks: {})",
                g.task.escape_debug(),
                TASKS.join(", ")
            ));
        }
        let n = g.values.len();
        if n > self.max_values || n != self.dim {
            return GoalVerdict::Reject(format!(
                "goal for `{}` has {n} values, expected {}",
                self.task, self.dim
            ));
        }
        if let Some(i) = g.values.iter().position(|v| !v.is_finite()) {
            return GoalVerdict::Reject(format!(
                "goal for `{}`: value {i} is {}",
                self.task, g.values[i]
            ));
        }
        let outside: Vec<usize> = (0..n)
            .filter(|&i| g.values[i] < self.min[i] || g.values[i] > self.max[i])
            .collect();
        if outside.is_empty() {
            return GoalVerdict::Accept(g.values.iter().map(|&v| v as f32).collect());
        }
        let why = format!(
            "goal {:?} for `{}` is outside the workspace {:?}..{:?} (coordinates {outside:?})",
            g.values, self.task, self.min, self.max
        );
        if self.clamp {
            let v = (0..n)
                .map(|i| g.values[i].clamp(self.min[i], self.max[i]) as f32)
                .collect();
            GoalVerdict::Clamped(v, why)
        } else {
            GoalVerdict::Reject(why)
        }
    }
}

impl GoalPolicy {
    /// The policy a node's [`goal_params`] describe, for goals of `task`
    /// with `dim` values.
    pub fn from_params(p: &Params, task: &str, dim: usize) -> Self {
        Self {
            task: task.to_string(),
            dim,
            min: p.f64s("workspace_min").to_vec(),
            max: p.f64s("workspace_max").to_vec(),
            clamp: p.str("out_of_workspace") == "clamp",
            max_values: p.i64("max_goal_values") as usize,
        }
    }
}

/// Judges one goal, counting and logging what happened; the goal to use.
pub fn judge_one(g: &Goal, policy: &GoalPolicy, health: &Health) -> Option<Vec<f32>> {
    match policy.judge(g) {
        GoalVerdict::OtherTask => {
            health.count("goals_other_task", 1);
            None
        }
        GoalVerdict::UnknownTask(why) => {
            health.warn("goals_unknown_task", why);
            None
        }
        GoalVerdict::Accept(v) => {
            health.count("goals_accepted", 1);
            Some(v)
        }
        GoalVerdict::Clamped(v, why) => {
            health.warn("goals_clamped", format_args!("{why}: clamped to {v:?}"));
            Some(v)
        }
        GoalVerdict::Reject(why) => {
            health.warn("goals_rejected", format_args!("goal rejected: {why}"));
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pqm_msgs::builtin_interfaces::Time;

    fn policy(clamp: bool) -> GoalPolicy {
        GoalPolicy {
            task: "push".into(),
            dim: 3,
            min: vec![1.0, 0.3, 0.35],
            max: vec![1.7, 1.2, 1.0],
            clamp,
            max_values: 64,
        }
    }

    fn goal(task: &str, values: Vec<f64>) -> Goal {
        Goal {
            stamp: Time::default(),
            task: task.into(),
            values,
        }
    }

    #[test]
    fn goals_are_judged_by_task_size_finiteness_and_workspace() {
        let p = policy(false);
        assert_eq!(
            p.judge(&goal("reach", vec![1.3, 0.7, 0.5])),
            GoalVerdict::OtherTask
        );
        match p.judge(&goal("teleport", vec![1.3, 0.7, 0.5])) {
            GoalVerdict::UnknownTask(why) => assert!(why.contains("`teleport`"), "{why}"),
            other => panic!("expected an unknown task, got {other:?}"),
        }
        assert_eq!(
            p.judge(&goal("push", vec![1.3, 0.75, 0.42])),
            GoalVerdict::Accept(vec![1.3, 0.75, 0.42])
        );
        for (values, needle) in [
            (vec![1.3, 0.75], "2 values"),
            (vec![1.3, f64::NAN, 0.4], "NaN"),
            (vec![1.3, f64::INFINITY, 0.4], "inf"),
            (vec![], "0 values"),
            (vec![0.0; 1_000_000], "1000000 values"),
            (vec![5.0, 0.75, 0.42], "outside the workspace"),
        ] {
            match p.judge(&goal("push", values)) {
                GoalVerdict::Reject(why) => assert!(why.contains(needle), "{why}"),
                other => panic!("expected a rejection with {needle}, got {other:?}"),
            }
        }
        match policy(true).judge(&goal("push", vec![5.0, 0.75, 0.42])) {
            GoalVerdict::Clamped(v, _) => assert_eq!(v, vec![1.7, 0.75, 0.42]),
            other => panic!("expected clamping, got {other:?}"),
        }
    }
}

//! The checks every goal on `pqm/goal` passes, the same in the aimers and
//! the simulator (so both accept, clamp or refuse the same goals): task,
//! size, finiteness and the reachable workspace.

use crate::counters::Counter;
use crate::runtime::node::Health;
use crate::runtime::params::{ParamSpec, Params, Range};
use pqm_envs::GoalSpace;
use pqm_msgs::msg::Goal;

crate::param_enum! {
    /// What becomes of a goal outside the workspace.
    pub enum OutOfWorkspace {
        /// Refused and counted.
        Reject = "reject",
        /// Clamped into the workspace, with a warning.
        Clamp = "clamp",
    }
}

crate::declare_params! {
    /// The parameters of [`GoalPolicy`], declared by every node that takes goals.
    pub struct GoalParams {
        /// lowest reachable goal (x, y, z in metres)
        workspace_min: Vec<f64> = vec![1.0, 0.3, 0.35], Range::Len(3);
        /// highest reachable goal (x, y, z in metres)
        workspace_max: Vec<f64> = vec![1.7, 1.2, 1.0], Range::Len(3);
        /// a goal outside the workspace is rejected, or clamped into it with
        /// a warning
        out_of_workspace: OutOfWorkspace = OutOfWorkspace::Reject, Range::OneOf(OutOfWorkspace::NAMES);
        /// goals with more values are refused before any other check
        max_goal_values: usize = 64usize, Range::Int(1, 1_000_000);
    }
}

/// The declarations of [`GoalParams`].
pub fn goal_params() -> Vec<ParamSpec> {
    GoalParams::specs()
}

/// A task whose goals a node takes: its name and, per goal value, the
/// axis (0 x, 1 y, 2 z) of the workspace bound that applies.
#[derive(Debug, Clone, PartialEq)]
pub struct ServedTask {
    pub name: String,
    pub axes: Vec<usize>,
}

impl ServedTask {
    /// The task of a goal space.
    pub fn of(space: &GoalSpace) -> Self {
        Self {
            name: space.name.clone(),
            axes: space.coordinates.iter().map(|c| c.axis()).collect(),
        }
    }
}

/// Goal checks of an aimer or a serving simulator.
#[derive(Debug, Clone)]
pub struct GoalPolicy {
    /// The tasks whose goals this node takes (an aimer: its own; a
    /// simulator: those its arm serves).
    pub tasks: Vec<ServedTask>,
    /// Tasks of other nodes: their goals are ignored (and counted), where
    /// a goal of any other task is refused as unknown.
    pub others: Vec<String>,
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
    /// A task no node here serves (the reason names it).
    UnknownTask(String),
    /// A goal of served task `task` (an index into [`GoalPolicy::tasks`]).
    Accept {
        task: usize,
        values: Vec<f32>,
    },
    /// Accepted after clamping into the workspace (the warning says how).
    Clamped {
        task: usize,
        values: Vec<f32>,
        why: String,
    },
    Reject(String),
}

impl GoalPolicy {
    /// Checks a goal: task, size, finiteness, workspace.
    pub fn judge(&self, g: &Goal) -> GoalVerdict {
        let Some(k) = self.tasks.iter().position(|t| t.name == g.task) else {
            if self.others.contains(&g.task) {
                return GoalVerdict::OtherTask;
            }
            let known: Vec<&str> = self
                .tasks
                .iter()
                .map(|t| t.name.as_str())
                .chain(self.others.iter().map(String::as_str))
                .collect();
            return GoalVerdict::UnknownTask(format!(
                "goal rejected: unknown task `{}` (tasks: {})",
                g.task.escape_debug(),
                known.join(", ")
            ));
        };
        let task = &self.tasks[k];
        let n = g.values.len();
        if n > self.max_values || n != task.axes.len() {
            return GoalVerdict::Reject(format!(
                "goal for `{}` has {n} values, expected {}",
                task.name,
                task.axes.len()
            ));
        }
        if let Some(i) = g.values.iter().position(|v| !v.is_finite()) {
            return GoalVerdict::Reject(format!(
                "goal for `{}`: value {i} is {}",
                task.name, g.values[i]
            ));
        }
        let (lo, hi): (Vec<f64>, Vec<f64>) = task
            .axes
            .iter()
            .map(|&a| (self.min[a], self.max[a]))
            .unzip();
        let outside: Vec<usize> = (0..n)
            .filter(|&i| g.values[i] < lo[i] || g.values[i] > hi[i])
            .collect();
        if outside.is_empty() {
            let values = g.values.iter().map(|&v| v as f32).collect();
            return GoalVerdict::Accept { task: k, values };
        }
        let why = format!(
            "goal {:?} for `{}` is outside the workspace {lo:?}..{hi:?} (values {outside:?})",
            g.values, task.name
        );
        if self.clamp {
            let values = (0..n)
                .map(|i| g.values[i].clamp(lo[i], hi[i]) as f32)
                .collect();
            GoalVerdict::Clamped {
                task: k,
                values,
                why,
            }
        } else {
            GoalVerdict::Reject(why)
        }
    }
}

impl GoalPolicy {
    /// The policy a node's [`goal_params`] describe, for goals of `tasks`
    /// (other tasks' goals being those of `others`).
    pub fn from_params(p: &Params, tasks: Vec<ServedTask>, others: Vec<String>) -> Self {
        let g = GoalParams::read(p);
        Self {
            tasks,
            others,
            min: g.workspace_min,
            max: g.workspace_max,
            clamp: g.out_of_workspace == OutOfWorkspace::Clamp,
            max_values: g.max_goal_values,
        }
    }

    /// The built-in tasks this policy does not serve (what a node serving
    /// `tasks` ignores as another node's).
    pub fn builtin_others(tasks: &[ServedTask]) -> Vec<String> {
        GoalSpace::BUILTIN
            .iter()
            .filter(|t| !tasks.iter().any(|s| s.name == **t))
            .map(|t| t.to_string())
            .collect()
    }
}

/// Why a goal was not taken.
#[derive(Debug, Clone, PartialEq)]
pub enum Refusal {
    /// Another node's task: not ours to answer (only `pqm/goal` has those).
    OtherTask(String),
    /// A task no node here serves.
    UnknownTask(String),
    /// Malformed or outside the workspace: the reason.
    BadGoal(String),
    /// A managed node not active: no goals taken.
    NotActive(String),
}

impl Refusal {
    /// What to tell the sender.
    pub fn reason(&self) -> &str {
        match self {
            Self::OtherTask(why)
            | Self::UnknownTask(why)
            | Self::BadGoal(why)
            | Self::NotActive(why) => why,
        }
    }
}

/// Judges one goal, counting and logging what happened: the served task's
/// index and the goal to use, or why not. Every path that takes goals
/// (`pqm/goal`, the goal action, the standard goal inputs) goes through it.
pub fn judge_counted(
    g: &Goal,
    policy: &GoalPolicy,
    health: &Health,
) -> Result<(usize, Vec<f32>), Refusal> {
    match policy.judge(g) {
        GoalVerdict::OtherTask => {
            health.count(Counter::GoalsOtherTask, 1);
            Err(Refusal::OtherTask(format!(
                "goal rejected: task `{}` is served by another arm",
                g.task.escape_debug()
            )))
        }
        GoalVerdict::UnknownTask(why) => {
            health.warn(Counter::GoalsUnknownTask, &why);
            Err(Refusal::UnknownTask(why))
        }
        GoalVerdict::Accept { task, values } => {
            health.count(Counter::GoalsAccepted, 1);
            Ok((task, values))
        }
        GoalVerdict::Clamped { task, values, why } => {
            health.warn(
                Counter::GoalsClamped,
                format_args!("{why}: clamped to {values:?}"),
            );
            Ok((task, values))
        }
        GoalVerdict::Reject(why) => {
            let why = format!("goal rejected: {why}");
            health.warn(Counter::GoalsRejected, &why);
            Err(Refusal::BadGoal(why))
        }
    }
}

/// [`judge_counted`] for a path that drops what it does not take.
pub fn judge_one(g: &Goal, policy: &GoalPolicy, health: &Health) -> Option<(usize, Vec<f32>)> {
    judge_counted(g, policy, health).ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pqm_msgs::builtin_interfaces::Time;

    fn served(names: &[&str]) -> Vec<ServedTask> {
        names
            .iter()
            .map(|n| ServedTask::of(&GoalSpace::builtin(n).unwrap()))
            .collect()
    }

    fn policy_for(tasks: Vec<ServedTask>, others: Vec<String>, clamp: bool) -> GoalPolicy {
        GoalPolicy {
            tasks,
            others,
            min: vec![1.0, 0.3, 0.35],
            max: vec![1.7, 1.2, 1.0],
            clamp,
            max_values: 64,
        }
    }

    fn policy(clamp: bool) -> GoalPolicy {
        let tasks = served(&["push"]);
        let others = GoalPolicy::builtin_others(&tasks);
        policy_for(tasks, others, clamp)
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
            GoalVerdict::Accept {
                task: 0,
                values: vec![1.3, 0.75, 0.42]
            }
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
            GoalVerdict::Clamped { values, .. } => assert_eq!(values, vec![1.7, 0.75, 0.42]),
            other => panic!("expected clamping, got {other:?}"),
        }
    }

    #[test]
    fn an_arm_serving_several_tasks_routes_each_goal_to_its_task_and_refuses_the_rest() {
        let mut tasks = served(&["reach", "pick_and_place"]);
        // A task of the object's height alone: one value, bounded as z.
        tasks.push(ServedTask {
            name: "lift".into(),
            axes: vec![2],
        });
        let arm = policy_for(tasks, Vec::new(), false);
        assert!(matches!(
            arm.judge(&goal("pick_and_place", vec![1.3, 0.75, 0.6])),
            GoalVerdict::Accept { task: 1, .. }
        ));
        assert!(matches!(
            arm.judge(&goal("reach", vec![1.3, 0.75, 0.6])),
            GoalVerdict::Accept { task: 0, .. }
        ));
        assert_eq!(
            arm.judge(&goal("lift", vec![0.6])),
            GoalVerdict::Accept {
                task: 2,
                values: vec![0.6]
            }
        );
        // 0.2 m is below the workspace's lowest z (0.35), though above its lowest y.
        assert!(matches!(
            arm.judge(&goal("lift", vec![0.2])),
            GoalVerdict::Reject(_)
        ));
        // The arm is the only one: a task it does not serve is refused.
        match arm.judge(&goal("push", vec![1.3, 0.75, 0.42])) {
            GoalVerdict::UnknownTask(why) => {
                assert!(why.contains("`push`") && why.contains("lift"), "{why}")
            }
            other => panic!("expected an unserved task, got {other:?}"),
        }
    }
}

//! `aimer_node`: one process per task. Takes goals on `pqm/goal` whose
//! `task` is its own (others are ignored), keeps the latest valid one, and
//! answers every state on `pqm/state` with the target state `h(s, g)` and
//! the estimated steps `f(s, h, a(s, h))` on `pqm/target`.

use crate::model::{model_params, Assembler, Model};
use crate::node::{take_either, Either, Health, NodeSpec, RosNode};
use crate::params::{ParamSpec, Range};
use crate::policy_node::{apply_weights, check_state};
use crate::topics;
use anyhow::Result;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Goal, State, Target, WeightsChunk};
use pqm_msgs::std_msgs::Header;
use ros2_client::ParameterValue as V;
use std::time::Duration;

/// The tasks goals may name (the Fetch tasks, as `task_of_env` names them).
pub const TASKS: [&str; 4] = ["reach", "push", "slide", "pick_and_place"];

/// The node's declaration.
pub fn spec() -> NodeSpec {
    let mut params = model_params();
    params.extend([
        ParamSpec::new(
            "task",
            V::String("reach".into()),
            Range::OneOf(&TASKS),
            "the task whose goals this aimer answers",
        ),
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
    ]);
    NodeSpec {
        name: "aimer_node",
        about: "aimer of one task: goal + state -> target state h(s, g)",
        params,
        topics: vec![
            &topics::GOAL,
            &topics::STATE,
            &topics::TARGET,
            &topics::WEIGHTS,
            &topics::DIAGNOSTICS,
        ],
    }
}

/// Goal checks of an aimer.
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

fn take_goals(
    sub: &ros2_client::Subscription<Goal>,
    policy: &GoalPolicy,
    health: &Health,
) -> Option<Vec<f32>> {
    let mut latest = None;
    loop {
        let g = match sub.take() {
            Ok(Some((g, _))) => g,
            Ok(None) => return latest,
            Err(e) => {
                health.warn("goals_undecodable", format_args!("undecodable goal: {e:?}"));
                continue;
            }
        };
        if let Some(v) = judge_one(&g, policy, health) {
            latest = Some(v);
        }
    }
}

/// Judges one goal, counting and logging what happened; the goal to use.
fn judge_one(g: &Goal, policy: &GoalPolicy, health: &Health) -> Option<Vec<f32>> {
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

/// Runs the node until SIGINT/SIGTERM.
pub fn run(mut node: RosNode) -> Result<()> {
    let p = node.params.clone();
    let mut model = Model::from_params(&p, Some(p.str("task")))?;
    let (d, _, dg) = model.agent.dims();
    let policy = GoalPolicy {
        task: p.str("task").to_string(),
        dim: dg,
        min: p.f64s("workspace_min").to_vec(),
        max: p.f64s("workspace_max").to_vec(),
        clamp: p.str("out_of_workspace") == "clamp",
        max_values: p.i64("max_goal_values") as usize,
    };
    let goal_sub = node.subscription::<Goal>(&topics::GOAL)?;
    let state_sub = node.subscription::<State>(&topics::STATE)?;
    let weights_sub = node.subscription::<WeightsChunk>(&topics::WEIGHTS)?;
    let target_pub = node.publisher::<Target>(&topics::TARGET)?;
    let health = node.health.clone();
    let mut asm = Assembler::default();
    let mut goal: Option<Vec<f32>> = None;
    let mut state: Option<State> = None;
    tracing::info!(target: "pqm", task = %policy.task, weights_version = model.version, "aiming");
    while node.running() {
        apply_weights(&weights_sub, &mut asm, &mut model, &health);
        let mut fresh = false;
        if let Some(g) = take_goals(&goal_sub, &policy, &health) {
            if goal.as_ref() != Some(&g) {
                tracing::info!(target: "pqm", goal = ?g, "new goal");
                fresh = true;
            }
            goal = Some(g);
        }
        // Wake for whichever comes first: a goal or a state.
        let wait = Duration::from_millis(if fresh { 0 } else { 50 });
        let first_state = match take_either(&state_sub, &goal_sub, wait) {
            Some(Either::First(s)) => Some(s),
            Some(Either::Second(Ok(g))) => {
                if let Some(v) = judge_one(&g, &policy, &health) {
                    fresh |= goal.as_ref() != Some(&v);
                    goal = Some(v);
                }
                None
            }
            Some(Either::Second(Err(e))) => {
                health.warn("goals_undecodable", format_args!("undecodable goal: {e:?}"));
                None
            }
            None => None,
        };
        match first_state {
            Some(Ok(s)) => {
                let mut newest = s;
                while let Ok(Some((s, _))) = state_sub.take() {
                    newest = s;
                }
                match check_state(&newest, d) {
                    Ok(()) => {
                        state = Some(newest);
                        fresh = true;
                    }
                    Err(e) => {
                        health.warn("states_rejected", format_args!("{e}"));
                    }
                }
            }
            Some(Err(e)) => {
                health.warn(
                    "states_undecodable",
                    format_args!("undecodable state: {e:?}"),
                );
            }
            None => {}
        }
        // Goals may have arrived while waiting for the state.
        if let Some(g) = take_goals(&goal_sub, &policy, &health) {
            fresh |= goal.as_ref() != Some(&g);
            goal = Some(g);
        }
        let (Some(g), Some(s), true) = (&goal, &state, fresh) else {
            continue;
        };
        let h = model.fast().aim(&s.observation, g);
        let steps = model.fast().estimate(&s.observation, &h)[0];
        let _ = target_pub.publish(Target {
            header: Header::new(Time::now(), "world"),
            task: policy.task.clone(),
            goal: g.clone(),
            episode: s.episode,
            step: s.step,
            target_state: h,
            steps_to_go: steps,
        });
        health.count("targets", 1);
    }
    tracing::info!(target: "pqm", "stopping");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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

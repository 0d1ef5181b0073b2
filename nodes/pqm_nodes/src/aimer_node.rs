//! `aimer_node`: one process per task. Takes goals on `pqm/goal` whose
//! `task` is its own (others are ignored), keeps the latest valid one, and
//! answers every state on `pqm/state` with the target state `h(s, g)` and
//! the estimated steps `f(s, h, a(s, h))` on `pqm/target`.

use crate::goal_policy::{goal_params, judge_one, GoalPolicy, TASKS};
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

/// The node's declaration.
pub fn spec() -> NodeSpec {
    let mut params = model_params();
    params.push(ParamSpec::new(
        "task",
        V::String("reach".into()),
        Range::OneOf(&TASKS),
        "the task whose goals this aimer answers",
    ));
    params.extend(goal_params());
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

/// Runs the node until SIGINT/SIGTERM.
pub fn run(mut node: RosNode) -> Result<()> {
    let p = node.params.clone();
    let mut model = Model::from_params(&p, Some(p.str("task")))?;
    let (d, _, dg) = model.agent().dims();
    let policy = GoalPolicy::from_params(&p, p.str("task"), dg);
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

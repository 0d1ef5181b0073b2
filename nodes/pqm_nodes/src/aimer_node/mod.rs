//! `aimer_node`: one process per task. Takes goals on `pqm/goal` whose
//! `task` is its own (others are ignored) and answers states on
//! `pqm/state` with the target state `h(s, g)` and the estimated steps
//! `f(s, h, a(s, h))` on `pqm/target`: the newest state of each episode,
//! aimed at that episode's goal (`desired_goal`, when it is one of this
//! task's goals) or, for a state that names none, at the newest goal; a
//! new goal is answered at once for the newest state that names none.

use crate::counters::Counter;
use crate::runtime::node::{Health, NodeSpec, RosNode};
use crate::runtime::params::Range;
use crate::runtime::take::{take_either, Either};
use crate::serving::goal_policy::{goal_params, judge_one, GoalPolicy, ServedTask};
use crate::serving::inputs::{apply_weights, check_state};
use crate::serving::model::{model_params, Assembler, Model};
use crate::serving::scene::{target_markers, MarkerPace};
use crate::topics;
use anyhow::Result;
use pqm_msgs::msg::{Goal, State, Target, WeightsChunk};
use pqm_msgs::std_msgs::Header;
use pqm_msgs::visualization_msgs::MarkerArray;
use ros2_client::{Publisher, Subscription};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

crate::declare_params! {
    /// aimer_node's own parameters (beside the networks' and the goal checks').
    pub struct AimerParams {
        /// the task whose goals this aimer answers: built-in (reach, push,
        /// slide, pick_and_place) or defined in task_file; of a one-arm run
        /// (`pqm train --tasks`) without an aimer for it, the run's metric
        /// and a fresh aimer, awaiting a trainer_node new_task's weights
        task: String = "reach", Range::Any;
        /// YAML task definitions (params/tasks.yaml) that `task` may name
        task_file: String = "", Range::Any;
    }
}

/// The node's declaration.
pub fn spec() -> NodeSpec {
    let params = [model_params(), AimerParams::specs(), goal_params()].concat();
    NodeSpec {
        name: "aimer_node",
        about: "aimer of one task: goal + state -> target state h(s, g)",
        params,
        topics: vec![
            &topics::GOAL,
            &topics::STATE,
            &topics::TARGET,
            &topics::MARKERS,
            &topics::WEIGHTS,
            &topics::DIAGNOSTICS,
        ],
    }
}

/// The goals this aimer has accepted: the newest, and the recent ones that
/// episodes may still pursue (a simulator running several lanes has a goal
/// per episode in flight).
#[derive(Default)]
struct Goals {
    latest: Option<Vec<f32>>,
    recent: VecDeque<Vec<f32>>,
}

/// Recent goals remembered for the states that carry them.
const RECENT_GOALS: usize = 256;
/// How long a state whose goal has not arrived yet waits for it (the goal
/// and the first state of an episode travel on different topics).
const GOAL_GRACE: Duration = Duration::from_secs(1);

impl Goals {
    /// Takes a valid goal; true when it differs from the newest.
    fn accept(&mut self, g: Vec<f32>) -> bool {
        let fresh = self.latest.as_ref() != Some(&g);
        if !self.recent.contains(&g) {
            if self.recent.len() == RECENT_GOALS {
                self.recent.pop_front();
            }
            self.recent.push_back(g.clone());
        }
        if fresh {
            tracing::info!(target: "pqm", goal = ?g, "new goal");
        }
        self.latest = Some(g);
        fresh
    }

    /// Drains `sub`; true when the newest goal changed.
    fn take(
        &mut self,
        sub: &ros2_client::Subscription<Goal>,
        policy: &GoalPolicy,
        health: &Health,
    ) -> bool {
        let mut fresh = false;
        loop {
            match sub.take() {
                Ok(Some((g, _))) => fresh |= self.judge(Ok(g), policy, health),
                Ok(None) => return fresh,
                Err(e) => {
                    self.judge(Err(e), policy, health);
                }
            }
        }
    }

    fn judge(
        &mut self,
        g: ros2_client::ReadResult<Goal>,
        policy: &GoalPolicy,
        health: &Health,
    ) -> bool {
        match g {
            Ok(g) => judge_one(&g, policy, health).is_some_and(|(_, v)| self.accept(v)),
            Err(e) => {
                health.warn(
                    Counter::GoalsUndecodable,
                    format_args!("undecodable goal: {e:?}"),
                );
                false
            }
        }
    }

    /// The goal to aim `s` at: the episode's own (`desired_goal`) when it
    /// is one of this task's goals, the newest goal when the state names
    /// none; `None` while the episode's goal is not (yet) one of ours.
    fn for_state(&self, s: &State) -> Option<&Vec<f32>> {
        if s.desired_goal.is_empty() {
            self.latest.as_ref()
        } else {
            self.recent.iter().find(|g| **g == s.desired_goal)
        }
    }
}

/// The goal checks of this aimer: its own task's goals; the other
/// built-in tasks, and those of `task_file`, are other aimers'.
fn goal_policy(
    p: &crate::runtime::params::Params,
    task_file: &str,
    model: &Model,
) -> Result<GoalPolicy> {
    let own = vec![ServedTask::of(model.goal_space())];
    let mut others = GoalPolicy::builtin_others(&own);
    if !task_file.is_empty() {
        // The file's tasks are other aimers' too (read at start-up above).
        let text = std::fs::read_to_string(task_file)?;
        let defined = pqm_envs::goal_space::parse_goal_spaces(&text, true)?;
        others.extend(
            defined
                .into_iter()
                .map(|s| s.name)
                .filter(|n| *n != own[0].name),
        );
    }
    Ok(GoalPolicy::from_params(p, own, others))
}

/// Publishes targets (and, at most 10 Hz, their markers).
struct Aimer {
    task_name: String,
    target_pub: Publisher<Target>,
    markers_pub: Publisher<MarkerArray>,
    marker_pace: MarkerPace,
    health: Arc<Health>,
}

impl Aimer {
    /// The target `h(s, g)` for state `s` and goal `g`, with its estimate.
    fn aim(&mut self, s: &State, g: &[f32], model: &Model) {
        let h = model.fast().aim(&s.observation, g);
        let steps = model.fast().estimate(&s.observation, &h)[0];
        let markers = if self.marker_pace.due() {
            target_markers(&self.task_name, &h, &s.header.stamp)
        } else {
            None
        };
        // The state's stamp: message_filters pair a target with its state.
        let _ = self.target_pub.publish(Target {
            header: Header::new(s.header.stamp.clone(), "world"),
            task: self.task_name.clone(),
            goal: g.to_vec(),
            episode: s.episode,
            step: s.step,
            target_state: h,
            steps_to_go: steps,
        });
        self.health.count(Counter::Targets, 1);
        if let Some(m) = markers {
            let _ = self.markers_pub.publish(m);
        }
    }
}

/// The newest valid state of each episode among `states` (several lanes
/// interleave theirs); idle and malformed states counted and left out,
/// and the episodes' older states no longer waiting.
fn newest_states(
    states: Vec<State>,
    d: usize,
    waiting: &mut Vec<(State, Instant)>,
    health: &Health,
) -> Vec<State> {
    let mut latest: Vec<State> = Vec::new();
    for s in states {
        // Episode 0: an idle robot (no goal), nothing to aim for.
        if s.episode == 0 {
            health.count(Counter::IdleStates, 1);
            continue;
        }
        if let Err(e) = check_state(&s, d) {
            health.warn(Counter::StatesRejected, format_args!("{e}"));
            continue;
        }
        latest.retain(|o| o.episode != s.episode);
        waiting.retain(|(o, _)| o.episode != s.episode);
        latest.push(s);
    }
    latest
}

/// The states that arrived (all of them once one did) and whether a new
/// goal came, waiting briefly for whichever comes first (2 ms while a goal
/// is fresh or states wait for theirs, else 50 ms).
fn gather(
    state_sub: &Subscription<State>,
    goal_sub: &Subscription<Goal>,
    goals: &mut Goals,
    policy: &GoalPolicy,
    health: &Health,
    states_waiting: bool,
) -> (Vec<State>, bool) {
    let mut fresh = goals.take(goal_sub, policy, health);
    let wait = Duration::from_millis(if fresh || states_waiting { 2 } else { 50 });
    let mut states: Vec<State> = Vec::new();
    match take_either(state_sub, goal_sub, wait) {
        Some(Either::First(Ok(s))) => states.push(s),
        Some(Either::First(Err(e))) => health.warn(
            Counter::StatesUndecodable,
            format_args!("undecodable state: {e:?}"),
        ),
        Some(Either::Second(g)) => fresh |= goals.judge(g, policy, health),
        None => {}
    }
    if !states.is_empty() {
        while let Ok(Some((s, _))) = state_sub.take() {
            states.push(s);
        }
    }
    // Goals may have arrived while waiting for the states.
    fresh |= goals.take(goal_sub, policy, health);
    (states, fresh)
}

/// Runs the node until SIGINT/SIGTERM.
pub fn run(node: &mut RosNode) -> Result<()> {
    let p = node.params.clone();
    let own = AimerParams::read(&p);
    let mut model = Model::from_params(&p, Some((&own.task, &own.task_file)))?;
    let (d, _, _) = model.agent().dims();
    let policy = goal_policy(&p, &own.task_file, &model)?;
    let goal_sub = node.subscription::<Goal>(&topics::GOAL)?;
    let state_sub = node.subscription::<State>(&topics::STATE)?;
    let weights_sub = node.subscription::<WeightsChunk>(&topics::WEIGHTS)?;
    let mut aimer = Aimer {
        task_name: model.goal_space().name.clone(),
        target_pub: node.publisher::<Target>(&topics::TARGET)?,
        markers_pub: node.publisher::<MarkerArray>(&topics::MARKERS)?,
        marker_pace: MarkerPace::default(),
        health: node.health.clone(),
    };
    let health = node.health.clone();
    let mut asm = Assembler::default();
    let mut goals = Goals::default();
    // The newest valid state (a new goal is answered for it at once).
    let mut newest: Option<State> = None;
    // States whose episode's goal has not arrived, newest per episode.
    let mut waiting: Vec<(State, Instant)> = Vec::new();
    tracing::info!(target: "pqm", task = %aimer.task_name, weights_version = model.version, "aiming");
    while node.gate(|| {}) {
        apply_weights(&weights_sub, &mut asm, &mut model, &health);
        let (states, fresh) = gather(
            &state_sub,
            &goal_sub,
            &mut goals,
            &policy,
            &health,
            !waiting.is_empty(),
        );
        // Whether the newest state was answered in this round.
        let mut answered_newest = false;
        for s in newest_states(states, d, &mut waiting, &health) {
            answered_newest = match goals.for_state(&s) {
                Some(g) => {
                    aimer.aim(&s, g, &model);
                    true
                }
                None => {
                    if !s.desired_goal.is_empty() {
                        waiting.push((s.clone(), Instant::now()));
                    }
                    false
                }
            };
            newest = Some(s);
        }
        // States whose goal came late; those of other tasks' goals expire.
        waiting.retain(|(s, since)| match goals.for_state(s) {
            Some(g) => {
                aimer.aim(s, g, &model);
                false
            }
            None if since.elapsed() >= GOAL_GRACE => {
                health.count(Counter::StatesOfOtherGoals, 1);
                false
            }
            None => true,
        });
        // A new goal is answered at once for the newest state, when that
        // state names no goal of its own (one that does is answered with it).
        if let (true, false, Some(s), Some(g)) = (fresh, answered_newest, &newest, &goals.latest) {
            if s.desired_goal.is_empty() {
                aimer.aim(s, g, &model);
            }
        }
    }
    tracing::info!(target: "pqm", "stopping");
    Ok(())
}

//! One episode at a time (the simulator without lanes): where an episode
//! starts (a training reset, or a goal the serving robot waited for) and
//! its steps, each taking its action from the [`ActionSource`].

use super::actions::{ActionSource, Pacer};
use super::sim::{finish, Episode, Sim, Stepped};
use super::{Mode, Settings};
use crate::counters::Counter;
use crate::goal_policy::judge_one;
use crate::node::{take_timeout, RosNode};
use crate::reset_service::ResetService;
use anyhow::Result;
use pqm_envs::fetch::FetchEnv;
use pqm_envs::GoalEnv;
use pqm_msgs::msg::{Action, Goal};
use rand_chacha::ChaCha8Rng;
use ros2_client::Subscription;
use std::time::{Duration, Instant};

/// A goal of one of the served tasks: the task's index and its values.
type TaskGoal = (usize, Vec<f32>);

/// How an episode ended.
enum Ended {
    /// It ran to its last step.
    Ran,
    /// Cut short (dropped as unstable, a new goal, `~/reset`): no end record.
    Cut,
    /// The node is stopping.
    Stop,
}

/// The simulator's episode loop and what it keeps between episodes.
pub(super) struct Driver<'a> {
    pub(super) node: &'a RosNode,
    pub(super) settings: &'a Settings,
    pub(super) sim: &'a mut Sim,
    pub(super) env: FetchEnv,
    pub(super) rng: ChaCha8Rng,
    pub(super) action_sub: &'a Subscription<Action>,
    pub(super) goal_sub: &'a Subscription<Goal>,
    /// `~/reset` (serving only).
    pub(super) reset_service: Option<ResetService>,
    /// Serving: the goal being pursued.
    pub(super) user_goal: Option<TaskGoal>,
    /// Serving: a goal that replaced the one being pursued, pursued next.
    pub(super) next_goal: Option<TaskGoal>,
}

impl Driver<'_> {
    /// Episodes until the node stops or `max_episodes` have started.
    pub(super) fn run(&mut self) -> Result<()> {
        let max = self.settings.params.max_episodes;
        while self.node.running() && (max == 0 || self.sim.count < max) {
            let Some((state, goal)) = self.start()? else {
                break;
            };
            let mut ep = self.sim.begin(state, goal);
            match self.steps(&mut ep)? {
                Ended::Ran => self.sim.end(&self.env, &mut ep, true)?,
                Ended::Cut => {}
                Ended::Stop => break,
            }
        }
        Ok(())
    }

    /// The start state and goal of the next episode: a training reset, or
    /// the serving robot's next goal from where the arm is (`None`: the
    /// node stopped while idle).
    fn start(&mut self) -> Result<Option<(Vec<f32>, Vec<f32>)>> {
        if self.settings.params.mode == Mode::Training {
            return Ok(Some(self.sim.reset(&mut self.env, &mut self.rng)));
        }
        let goal = match self.next_goal.take() {
            Some(g) => g,
            None => match self.idle_until_goal()? {
                Some(g) => g,
                None => return Ok(None),
            },
        };
        self.pursue(goal).map(Some)
    }

    /// Idle: holds the arm still at `rate_hz` (serving `~/reset`) until a
    /// goal of a served task comes; `None` when the node stops first.
    fn idle_until_goal(&mut self) -> Result<Option<TaskGoal>> {
        let health = self.node.health.clone();
        let mut next_tick = Instant::now();
        loop {
            if !self.node.running() {
                return Ok(None);
            }
            self.serve_reset();
            let left = next_tick.saturating_duration_since(Instant::now());
            match take_timeout(self.goal_sub, left.min(Duration::from_millis(100))) {
                Some(Ok((g, _))) => {
                    if let Some(v) = judge_one(&g, &self.settings.goals, &health) {
                        return Ok(Some(v));
                    }
                }
                Some(Err(e)) => health.warn(
                    Counter::GoalsUndecodable,
                    format_args!("undecodable goal: {e:?}"),
                ),
                None => {}
            }
            if Instant::now() >= next_tick {
                self.sim.idle_step(&mut self.env, &mut self.rng)?;
                next_tick += self.settings.period;
            }
        }
    }

    /// Sets the arm's goal to `goal` (its task's goal space; a fresh scene
    /// first with `reset_on_goal`) and returns the start state and goal.
    fn pursue(&mut self, (k, g): TaskGoal) -> Result<(Vec<f32>, Vec<f32>)> {
        let space = &self.settings.spaces[k];
        if self.env.goal_space().name != space.name {
            self.env.set_goal_space(space.clone())?;
            self.sim.indices = space.obs_indices();
            self.sim.task_name = space.name.clone();
        }
        if self.settings.params.reset_on_goal {
            self.env.reset(&mut self.rng);
        }
        let mut s = self.env.state();
        let values: Vec<f64> = g.iter().map(|&x| f64::from(x)).collect();
        s.goal = space.point_of(&values, self.env.goal()).to_vec();
        let now = self.env.set_state(&s)?;
        self.user_goal = Some((k, g.clone()));
        Ok((now.observation.iter().map(|&x| x as f32).collect(), g))
    }

    /// Answers a pending `~/reset` with a new scene; whether there was one.
    fn serve_reset(&mut self) -> bool {
        let Some(service) = &self.reset_service else {
            return false;
        };
        let (env, rng) = (&mut self.env, &mut self.rng);
        service.serve(|| {
            let (state, _) = env.reset(rng);
            let (_, object) =
                pqm_envs::fetch::frames::gripper_and_object(&state).unwrap_or_default();
            tracing::info!(target: "pqm", ?object, "~/reset: new scene");
            Ok(match object {
                Some(o) => format!(
                    "new scene: object at ({:.3}, {:.3}, {:.3})",
                    o[0], o[1], o[2]
                ),
                None => "new scene".to_string(),
            })
        })
    }

    /// Serving: a new goal of a served task replaces the one pursued.
    fn goal_replaced(&mut self, ep: &Episode) -> bool {
        if self.settings.params.mode == Mode::Training {
            return false;
        }
        while let Ok(Some((g, _))) = self.goal_sub.take() {
            match judge_one(&g, &self.settings.goals, &self.node.health) {
                Some(v) if Some(&v) != self.user_goal.as_ref() => {
                    self.next_goal = Some(v);
                    tracing::info!(target: "pqm", "new goal: ending episode {}", ep.id);
                    return true;
                }
                _ => {}
            }
        }
        false
    }

    /// The episode's steps: each takes its action from the action source
    /// and, in real time, keeps the period.
    fn steps(&mut self, ep: &mut Episode) -> Result<Ended> {
        let s = self.settings;
        let mut actions = ActionSource::new(s.params.policy, s.params.clock_mode, s.action_timeout);
        let mut pacer = Pacer::start(s.params.clock_mode, s.period);
        let shutdown = self.node.shutdown_flag();
        let mut published_at = Instant::now();
        loop {
            if !self.node.running() {
                return Ok(Ended::Stop);
            }
            // `~/reset` during an episode ends it: a new scene, then idle.
            if self.serve_reset() || self.goal_replaced(ep) {
                finish(
                    ep,
                    &self.sim.indices,
                    &mut self.sim.stats,
                    &self.node.health,
                )?;
                return Ok(Ended::Cut);
            }
            let action = actions.next(
                self.sim,
                ep,
                self.action_sub,
                published_at,
                &mut self.rng,
                &shutdown,
            );
            let stepped = self.sim.step(&mut self.env, ep, action, true)?;
            published_at = Instant::now();
            match stepped {
                Stepped::Unstable => return Ok(Ended::Cut),
                Stepped::Done => return Ok(Ended::Ran),
                Stepped::Running => {}
            }
            pacer.wait(&self.node.health);
        }
    }
}

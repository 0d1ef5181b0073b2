//! One episode at a time (the simulator without lanes): where an episode
//! starts (a training reset, or a goal the serving robot waited for) and
//! its steps, each taking its action from the [`ActionSource`]. Serving,
//! a goal comes from `pqm/goal` or the goal action; an action goal ends
//! when reached (SUCCEEDED), when its time is up (TIMEOUT), preempted by
//! any new goal or `~/reset`, or canceled, each with its result; the arm
//! then holds still until the next goal.

use super::actions::{ActionSource, Pacer};
use super::sim::{finish, Episode, Sim, Stepped};
use super::{Mode, Settings};
use crate::counters::Counter;
use crate::fetch_sim::goal_server::{GoalServer, Request};
use crate::fetch_sim::reset_service::ResetService;
use crate::runtime::node::RosNode;
use crate::runtime::take::take_timeout;
use crate::serving::goal_policy::{judge_counted, judge_one, Refusal};
use anyhow::Result;
use pqm_envs::fetch::FetchEnv;
use pqm_envs::GoalEnv;
use pqm_msgs::action::achieve_goal::{error_code, Feedback, Result as Outcome};
use pqm_msgs::msg::{Action, Goal};
use rand_chacha::ChaCha8Rng;
use ros2_client::Subscription;
use std::time::{Duration, Instant};

/// A goal of one of the served tasks: the task's index and its values.
type TaskGoal = (usize, Vec<f32>);

/// An action goal's own limits, as the simulator applies them.
#[derive(Debug, Clone, Copy)]
pub(super) struct ActionLimits {
    /// Success distance (0: the task's own, as the environment judges it).
    tolerance: f64,
    /// Steps before it ends TIMEOUT.
    max_steps: u32,
}

/// Where a goal came from.
#[derive(Debug, Clone, Copy)]
pub(super) enum Origin {
    /// `pqm/goal`: the aimers heard it too.
    Topic,
    /// `/clicked_point` or `/goal_pose`: announced on `pqm/goal` for the aimers.
    Standard,
    /// The goal action, with its limits: announced on `pqm/goal`.
    Action(ActionLimits),
}

/// A goal to pursue, and where it came from.
type NextGoal = (TaskGoal, Origin);

/// What cuts an episode short.
enum Interrupt {
    /// `~/reset`: a new scene.
    Reset,
    /// A new goal (from `pqm/goal` or the action) replaces the one pursued.
    Goal(NextGoal),
    /// The action goal being pursued was canceled.
    Cancel,
    /// A managed fetch_sim was deactivated (or is shutting down).
    Deactivated,
}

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
    pub(super) next_goal: Option<NextGoal>,
    /// Serving: the goal action `pqm/achieve_goal`.
    pub(super) action: Option<GoalServer>,
    /// The limits of the action goal being pursued (none: a `pqm/goal` goal).
    pub(super) action_goal: Option<ActionLimits>,
    /// Serving: `/clicked_point` and `/goal_pose`, when configured.
    pub(super) standard: Option<super::standard_goals::StandardGoals>,
    /// Whether the goal pursued is announced on `pqm/goal` (it did not come from there).
    pub(super) announce: bool,
    /// Serving: teleop commands on `cmd_twist`, taken while idle.
    pub(super) teleop: Option<super::teleop::Teleop>,
}

impl Driver<'_> {
    /// Episodes until the node stops or `max_episodes` have started.
    pub(super) fn run(&mut self) -> Result<()> {
        let max = self.settings.params.max_episodes;
        while self.gate() && (max == 0 || self.sim.count < max) {
            let Some((state, goal)) = self.start()? else {
                break;
            };
            let mut ep = self.sim.begin(state, goal, self.announce);
            match self.steps(&mut ep)? {
                Ended::Ran => self.sim.end(&self.env, &mut ep, true)?,
                Ended::Cut => {}
                Ended::Stop => {
                    self.end_action(&ep, error_code::NOT_ACTIVE, "fetch_sim is stopping");
                    break;
                }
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
        let (goal, origin) = match self.next_goal.take() {
            Some(g) => g,
            None => match self.idle_until_goal()? {
                Some(g) => g,
                None => return Ok(None),
            },
        };
        self.announce = !matches!(origin, Origin::Topic);
        self.action_goal = match origin {
            Origin::Action(limits) => Some(limits),
            Origin::Topic | Origin::Standard => None,
        };
        if let (Some(_), Some(action)) = (self.action_goal, self.action.as_mut()) {
            action.begin();
        }
        self.pursue(goal).map(Some)
    }

    /// Idle: holds the arm still at `rate_hz` (serving `~/reset`) until a
    /// goal of a served task comes; `None` when the node stops first.
    fn idle_until_goal(&mut self) -> Result<Option<NextGoal>> {
        let health = self.node.health.clone();
        let mut next_tick = Instant::now();
        // Goals through the action are looked for this often.
        let slice = Duration::from_millis(if self.action.is_some() { 5 } else { 100 });
        loop {
            if !self.gate() {
                return Ok(None);
            }
            self.serve_reset();
            if let Some(Request::Goal {
                goal,
                tolerance,
                timeout_s,
            }) = self.poll_action()
            {
                let limits = self.limits(tolerance, timeout_s);
                return Ok(Some((goal, Origin::Action(limits))));
            }
            if let Some(goal) = self.take_standard() {
                return Ok(Some((goal, Origin::Standard)));
            }
            let left = next_tick.saturating_duration_since(Instant::now());
            match take_timeout(self.goal_sub, left.min(slice)) {
                Some(Ok((g, _))) => {
                    if let Some(v) = judge_one(&g, &self.settings.goals, &health) {
                        return Ok(Some((v, Origin::Topic)));
                    }
                }
                Some(Err(e)) => health.warn(
                    Counter::GoalsUndecodable,
                    format_args!("undecodable goal: {e:?}"),
                ),
                None => {}
            }
            if Instant::now() >= next_tick {
                let velocity = self.teleop.as_mut().and_then(|t| t.velocity(&health));
                self.sim.idle_step(&mut self.env, &mut self.rng, velocity)?;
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

    /// [`RosNode::gate`]: whether to go on; while a managed fetch_sim is
    /// inactive the arm is held (no steps, nothing published) and goals
    /// are refused: the action's with NOT_ACTIVE, `pqm/goal`'s counted.
    fn gate(&mut self) -> bool {
        let (action, goal_sub, health) = (&mut self.action, self.goal_sub, &self.node.health);
        let stamp = self.sim.stamp();
        self.node.gate(|| {
            if let Some(action) = action.as_mut() {
                let why = "goal rejected: fetch_sim is not active (lifecycle)";
                let refused = action.poll(&stamp, health, |_| Err(Refusal::NotActive(why.into())));
                debug_assert!(refused.is_none());
            }
            while let Ok(Some(_)) = goal_sub.take() {
                health.warn(
                    Counter::GoalsRejected,
                    "goal rejected: fetch_sim is not active",
                );
            }
        })
    }

    /// The goal action's next request, goals checked as `pqm/goal`'s are.
    fn poll_action(&mut self) -> Option<Request> {
        let action = self.action.as_mut()?;
        let (goals, health) = (&self.settings.goals, &self.node.health);
        action.poll(&self.sim.stamp(), health, |g| {
            judge_counted(g, goals, health)
        })
    }

    /// The next goal of `/clicked_point` or `/goal_pose` that passes the
    /// goal check.
    fn take_standard(&self) -> Option<TaskGoal> {
        let standard = self.standard.as_ref()?;
        let health = &self.node.health;
        while let Some(g) = standard.take(health, &self.sim.stamp()) {
            tracing::info!(target: "pqm", task = %g.task, values = ?g.values, "goal from a standard input");
            if let Some(v) = judge_one(&g, &self.settings.goals, health) {
                return Some(v);
            }
        }
        None
    }

    /// An action goal's limits: `timeout_s` of simulated time in steps
    /// (0: the episode's length).
    fn limits(&self, tolerance: f64, timeout_s: f64) -> ActionLimits {
        let max_steps = if timeout_s > 0.0 {
            ((timeout_s / self.env.dt()).ceil() as u32).max(1)
        } else {
            self.settings.params.episode_len
        };
        ActionLimits {
            tolerance,
            max_steps,
        }
    }

    /// Serving: what cuts the episode short, if anything: `~/reset`, a new
    /// goal of a served task (a `pqm/goal` goal equal to the one pursued,
    /// as `pqm goal` repeats it, is not new), a cancel of the action goal.
    fn interrupt(&mut self) -> Option<Interrupt> {
        if self.settings.params.mode == Mode::Training {
            return None;
        }
        if self.serve_reset() {
            return Some(Interrupt::Reset);
        }
        match self.poll_action() {
            Some(Request::Goal {
                goal,
                tolerance,
                timeout_s,
            }) => {
                let limits = self.limits(tolerance, timeout_s);
                return Some(Interrupt::Goal((goal, Origin::Action(limits))));
            }
            Some(Request::Cancel) => return Some(Interrupt::Cancel),
            None => {}
        }
        if let Some(goal) = self.take_standard() {
            return Some(Interrupt::Goal((goal, Origin::Standard)));
        }
        while let Ok(Some((g, _))) = self.goal_sub.take() {
            if self.pursuing(&g) {
                continue;
            }
            match judge_one(&g, &self.settings.goals, &self.node.health) {
                Some(v) if Some(&v) != self.user_goal.as_ref() => {
                    return Some(Interrupt::Goal((v, Origin::Topic)));
                }
                _ => {}
            }
        }
        None
    }

    /// Whether `g` is the goal pursued as it was taken (this simulator's
    /// own announcement of an action goal, or `pqm goal` repeating it):
    /// not judged, nor counted, again.
    fn pursuing(&self, g: &Goal) -> bool {
        let Some((k, values)) = &self.user_goal else {
            return false;
        };
        self.settings.spaces[*k].name == g.task
            && values.len() == g.values.len()
            && values.iter().zip(&g.values).all(|(a, b)| *a == *b as f32)
    }

    /// Ends the action goal being pursued (if any) with `code`, from `ep`'s
    /// state.
    fn end_action(&mut self, ep: &Episode, code: u8, message: &str) {
        let (Some(_), Some(action)) = (self.action_goal.take(), self.action.as_mut()) else {
            return;
        };
        let (_, distance) = ep.achieved(&self.sim.indices);
        action.finish(Outcome {
            success: code == error_code::NONE,
            error_code: code,
            distance: f64::from(distance),
            steps: ep.step,
            message: message.to_string(),
        });
    }

    /// After a step of an action goal: its feedback, and whether it ended
    /// (reached, or out of time).
    fn action_step(&mut self, ep: &Episode) -> bool {
        let (Some(limits), Some(action)) = (self.action_goal, self.action.as_ref()) else {
            return false;
        };
        let (achieved, distance) = ep.achieved(&self.sim.indices);
        action.feedback(Feedback {
            distance: f64::from(distance),
            steps_to_go: ep.steps_to_go.get(),
            step: ep.step,
            achieved: achieved.iter().map(|&x| f64::from(x)).collect(),
        });
        let reached = if limits.tolerance > 0.0 {
            f64::from(distance) <= limits.tolerance
        } else {
            ep.reached
        };
        if reached {
            let message = format!("reached in {} steps ({distance:.3} m)", ep.step);
            self.end_action(ep, error_code::NONE, &message);
        } else if ep.step >= limits.max_steps {
            let message = format!(
                "not reached in {} steps: {distance:.3} m from the goal",
                ep.step
            );
            self.end_action(ep, error_code::TIMEOUT, &message);
        } else {
            return false;
        }
        true
    }

    /// Cuts the episode short for `why`: its record, the action goal's
    /// result, and the goal pursued next.
    fn cut(&mut self, ep: &mut Episode, why: Interrupt) -> Result<()> {
        finish(
            ep,
            &self.sim.indices,
            &mut self.sim.stats,
            &self.node.health,
        )?;
        match why {
            Interrupt::Reset => self.end_action(
                ep,
                error_code::PREEMPTED,
                "preempted by ~/reset (a new scene)",
            ),
            Interrupt::Cancel => {
                self.end_action(ep, error_code::CANCELED, "canceled: the arm holds still")
            }
            Interrupt::Deactivated => {
                self.end_action(ep, error_code::NOT_ACTIVE, "fetch_sim was deactivated")
            }
            Interrupt::Goal(next) => {
                tracing::info!(target: "pqm", "new goal: ending episode {}", ep.id);
                self.end_action(ep, error_code::PREEMPTED, "preempted by a new goal");
                self.next_goal = Some(next);
            }
        }
        Ok(())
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
            // A deactivated (or shutting down) managed node stops the
            // episode; the arm then waits in the gate, held.
            if self.node.inactive() {
                self.cut(ep, Interrupt::Deactivated)?;
                return Ok(Ended::Cut);
            }
            if let Some(why) = self.interrupt() {
                self.cut(ep, why)?;
                return Ok(Ended::Cut);
            }
            if let Some(teleop) = &mut self.teleop {
                teleop.refuse_pending(&self.node.health);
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
                Stepped::Unstable => {
                    let why = "preempted: the simulation became unstable (episode dropped)";
                    self.end_action(ep, error_code::PREEMPTED, why);
                    return Ok(Ended::Cut);
                }
                // An action goal runs to its own limits.
                _ if self.action_goal.is_some() => {
                    if self.action_step(ep) {
                        return Ok(Ended::Ran);
                    }
                }
                Stepped::Done => return Ok(Ended::Ran),
                Stepped::Running => {}
            }
            let tick = pacer.next_tick();
            actions.until_tick(self.sim, ep, self.action_sub, published_at, tick);
            pacer.wait(&self.node.health);
        }
    }
}

//! Local environments as an [`EpisodeSource`]: per task, a set of
//! environments run side by side in one process, with the one rollout
//! loop of every learner; or, for training, episodes recorded elsewhere
//! (a bag of a suite's transitions), the environments then running the
//! greedy tests only.

use super::{Collected, EpisodeSource, Exploration, Score};
use crate::agent::{Agent, PolicyAction};
use crate::curve::median_time_to_goal;
use crate::replay::Episode;
use crate::Result;
use pqm_envs::GoalEnv;
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// When a test episode counts as a success.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SuccessAt {
    /// The goal was reached at some step (bit-flip: the episode could
    /// stop there); test episodes end once all have reached their goals.
    AnyStep,
    /// The goal holds at the episode's last step (the HER baselines' Fetch
    /// measure).
    LastStep,
}

/// One task's environments (as many as the episodes run side by side),
/// with the task's name (`None`: the environment's own single task).
pub type Lane = (Option<String>, Vec<Box<dyn GoalEnv>>);

/// Environments of every task of a run.
pub struct LocalEnvs {
    lanes: Vec<Lane>,
    success: SuccessAt,
    /// Per task, recorded episodes that training takes (in order) in place
    /// of rollouts; `None`: training runs the environments.
    recorded: Option<Vec<VecDeque<Episode>>>,
}

/// One episode of a rollout: the first step at which it reached its goal,
/// whether it holds the goal at its last step so far, and the episode
/// (`None` once dropped: the simulation became unstable).
struct Running {
    reached: Option<usize>,
    at_end: bool,
    episode: Option<Episode>,
}

impl LocalEnvs {
    /// Environments `lanes` (per task, its name and environments, all of
    /// one state layout and episode length), measuring success as `success`.
    pub fn new(lanes: Vec<Lane>, success: SuccessAt) -> Self {
        Self {
            lanes,
            success,
            recorded: None,
        }
    }

    /// Training takes `per_task[k]`'s episodes in order for task `k`, in
    /// place of rollouts (an episode's environment steps counted as if it
    /// had been run), until none are left; the environments run the tests.
    pub fn set_recorded(&mut self, per_task: Vec<VecDeque<Episode>>) {
        debug_assert_eq!(per_task.len(), self.lanes.len());
        self.recorded = Some(per_task);
    }

    /// The next `n` recorded episodes of `task` (fewer once they run out).
    fn take_recorded(&mut self, task: usize, n: usize) -> Option<Collected> {
        let queue = &mut self.recorded.as_mut()?[task];
        let episodes: Vec<Episode> = queue.drain(..n.min(queue.len())).collect();
        let t_len = self.lanes[task].1[0].episode_len();
        Some(Collected {
            env_steps: (episodes.len() * t_len) as u64,
            episodes,
            dropped: 0,
        })
    }

    /// Task `task`'s first environment (layout, episode length, goal coordinates).
    pub fn probe(&self, task: usize) -> &dyn GoalEnv {
        self.lanes[task].1[0].as_ref()
    }

    /// Runs `n` episodes of `task` side by side: exploring with
    /// `exploration`, or greedy test episodes (`None`: no exploration,
    /// reset without training aids, stopped early where
    /// [`SuccessAt::AnyStep`] allows). Returns the environment steps taken.
    fn rollouts<A: Agent>(
        &mut self,
        agent: &A,
        task: usize,
        n: usize,
        exploration: Option<&Exploration<A>>,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<Running>, u64)> {
        let test = exploration.is_none();
        let envs = &mut self.lanes[task].1[..n];
        let t_len = envs[0].episode_len();
        let d = envs[0].state_dim();
        let mut states = Vec::with_capacity(n * d);
        let mut goals = Vec::new();
        let mut out = Vec::with_capacity(n);
        for env in envs.iter_mut() {
            let (s, g) = if test {
                env.reset(rng)
            } else {
                env.reset_for_training(rng)
            };
            let reached = env.is_success(&s, &g).then_some(0);
            states.extend_from_slice(&s);
            goals.extend_from_slice(&g);
            let mut ep_states = Vec::with_capacity((t_len + 1) * d);
            ep_states.extend_from_slice(&s);
            out.push(Running {
                reached,
                at_end: false,
                episode: Some(Episode {
                    states: ep_states,
                    actions: Vec::new(),
                    goal: g,
                }),
            });
        }
        let stop_early = test && self.success == SuccessAt::AnyStep;
        let mut env_steps = 0;
        for t in 0..t_len {
            if stop_early && out.iter().all(|r| r.reached.is_some()) {
                break;
            }
            let actions = agent.act(task, &states, &goals)?;
            for ((i, env), mut a) in envs.iter_mut().enumerate().zip(actions) {
                if let Some(how) = exploration {
                    a.explore(how, rng);
                }
                let run = &mut out[i];
                let Some(episode) = run.episode.as_mut() else {
                    continue;
                };
                let step = env.step(&a.to_env())?;
                if let Some(reason) = step.unstable {
                    tracing::warn!(task, step = t, %reason, "episode dropped");
                    run.episode = None;
                    continue;
                }
                if step.success && run.reached.is_none() {
                    run.reached = Some(t + 1);
                }
                run.at_end = step.success;
                states[i * d..(i + 1) * d].copy_from_slice(&step.state);
                episode.states.extend_from_slice(&step.state);
                a.store(&mut episode.actions);
            }
            if !test {
                env_steps += n as u64;
            }
        }
        Ok((out, env_steps))
    }
}

impl<A: Agent> EpisodeSource<A> for LocalEnvs {
    fn tasks(&self) -> Vec<Option<String>> {
        self.lanes.iter().map(|(name, _)| name.clone()).collect()
    }

    fn collect(
        &mut self,
        agent: &A,
        task: usize,
        n: usize,
        exploration: &Exploration<A>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Collected> {
        if let Some(recorded) = self.take_recorded(task, n) {
            return Ok(recorded);
        }
        let (runs, env_steps) = self.rollouts(agent, task, n, Some(exploration), rng)?;
        let mut got = Collected {
            env_steps,
            ..Collected::default()
        };
        for run in runs {
            match run.episode {
                Some(ep) => got.episodes.push(ep),
                None => got.dropped += 1,
            }
        }
        Ok(got)
    }

    fn test(&mut self, agent: &A, task: usize, n: usize, rng: &mut ChaCha8Rng) -> Result<Score> {
        let t_len = self.probe(task).episode_len();
        let (runs, _) = self.rollouts(agent, task, n, None, rng)?;
        let successes = match self.success {
            SuccessAt::AnyStep => runs.iter().filter(|r| r.reached.is_some()).count(),
            SuccessAt::LastStep => runs.iter().filter(|r| r.at_end).count(),
        };
        Ok(Score {
            success_rate: successes as f64 / n as f64,
            median_time_to_goal: median_time_to_goal(runs.iter().map(|r| r.reached), t_len),
        })
    }
}

//! Episode replay buffer with HER "future" relabelling.
//!
//! Episodes have a fixed length `T`; each stores `T + 1` states, `T` actions
//! and the goal it was collected for. A sampled transition `t` (uniform over
//! stored transitions) is relabelled with probability
//! `future_p = 1 - 1 / (1 + replay_k)` (0.8 for `replay_k = 4`) by a future
//! index `t' ~ U{t + 1, ..., T}`:
//! - metric targets `s'` are `s_{t'}`; otherwise a state drawn uniformly
//!   from the whole buffer (ALGORITHM.md: the best of the variants tried);
//! - aimer/DQN goals `g` are the task coordinates of `s_{t'}`; otherwise
//!   the episode's own goal.
//!
//! Optionally ([`ReplayBuffer::with_moved_priority`]) a share of the
//! sampled transitions comes from episodes whose goal coordinates moved
//! (on Fetch Push: the puck was pushed), a simple form of energy-based
//! trajectory prioritisation (Zhao & Tresp 2018) for when such episodes are
//! rare in what the learner's own exploration collects.

use crate::checkpoint::{vector, LoadError};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// One finished episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// `T + 1` states, flat (`(T + 1) * state_dim`).
    pub states: Vec<f32>,
    /// `T` actions, flat (`T * action_dim`; a discrete action is stored as
    /// its index).
    pub actions: Vec<f32>,
    /// The goal the episode was collected for (`goal_dim`).
    pub goal: Vec<f32>,
}

/// Shapes of what the buffer stores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplayShape {
    pub state_dim: usize,
    pub action_dim: usize,
    pub goal_dim: usize,
    /// Steps per episode (`T`).
    pub episode_len: usize,
}

/// A batch of transitions for the metric: `(s_t, a_t, s_{t+1}, s')`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MetricBatch {
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub next_states: Vec<f32>,
    pub targets: Vec<f32>,
    /// `1.0` where the target is exactly `s_{t+1}` (the remaining distance
    /// after the step is then 0), else `0.0`.
    pub target_is_next: Vec<f32>,
}

/// Where the metric's targets that are not a later state of the same
/// episode come from (the `1 / (1 + replay_k)` share the paper leaves open).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OtherTargets {
    /// A random stored state of any episode (best on bit-flip).
    #[default]
    Random,
    /// A later state of the same episode too: every target is reachable
    /// along the data (on Fetch a random state has another object position).
    Future,
}

/// A batch for goal-conditioned learners (aimer, DQN): `(s_t, a_t, s_{t+1}, g)`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GoalBatch {
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub next_states: Vec<f32>,
    pub goals: Vec<f32>,
    /// Per sample, the later state of the episode its goal was taken from
    /// (a real state in that goal), or the episode's last state when the
    /// goal is the episode's own.
    pub goal_states: Vec<f32>,
    /// `1.0` where the goal was taken from `goal_states`, else `0.0`.
    pub goal_from_state: Vec<f32>,
}

/// Fixed-capacity ring buffer of episodes.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    shape: ReplayShape,
    max_episodes: usize,
    states: Vec<f32>,
    actions: Vec<f32>,
    goals: Vec<f32>,
    len: usize,
    next: usize,
    future_p: f64,
    goal_indices: Vec<usize>,
    /// Per stored episode, how far its goal coordinates got from where they
    /// started (largest Euclidean distance from state 0).
    motion: Vec<f32>,
    /// Stored episodes whose `motion` exceeds the priority's threshold.
    moved: Vec<usize>,
    priority: Option<MovedPriority>,
}

/// Draw `share` of the sampled transitions from episodes whose goal
/// coordinates moved more than `min_motion` (when there are any).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MovedPriority {
    pub share: f64,
    pub min_motion: f32,
}

impl ReplayBuffer {
    /// A buffer holding at least one and at most `capacity_transitions / T`
    /// episodes; `goal_indices` are the state coordinates a goal constrains.
    pub fn new(
        shape: ReplayShape,
        capacity_transitions: usize,
        replay_k: f64,
        goal_indices: Vec<usize>,
    ) -> Self {
        assert_eq!(
            goal_indices.len(),
            shape.goal_dim,
            "goal indices vs goal_dim"
        );
        let max_episodes = (capacity_transitions / shape.episode_len.max(1)).max(1);
        Self {
            shape,
            max_episodes,
            states: Vec::new(),
            actions: Vec::new(),
            goals: Vec::new(),
            len: 0,
            next: 0,
            future_p: 1.0 - 1.0 / (1.0 + replay_k),
            goal_indices,
            motion: Vec::new(),
            moved: Vec::new(),
            priority: None,
        }
    }

    /// This buffer, drawing `priority.share` of its samples from episodes
    /// whose goal coordinates moved (a share of 0 keeps uniform sampling
    /// and the exact random stream of a buffer without priority).
    pub fn with_moved_priority(mut self, priority: MovedPriority) -> Self {
        self.priority = (priority.share > 0.0).then_some(priority);
        self.recount_moved();
        self
    }

    /// Stored episodes whose goal coordinates got farther than
    /// `min_motion` from where they started (on Push: pushes).
    pub fn count_moved(&self, min_motion: f32) -> usize {
        self.motion.iter().filter(|&&m| m > min_motion).count()
    }

    fn episode_motion(&self, e: usize) -> f32 {
        let start = self.state(e, 0);
        (1..=self.shape.episode_len)
            .map(|t| {
                let s = self.state(e, t);
                self.goal_indices
                    .iter()
                    .map(|&i| (s[i] - start[i]).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .fold(0.0, f32::max)
    }

    fn recount_moved(&mut self) {
        self.motion = (0..self.len).map(|e| self.episode_motion(e)).collect();
        self.moved = match self.priority {
            Some(p) => (0..self.len)
                .filter(|&e| self.motion[e] > p.min_motion)
                .collect(),
            None => Vec::new(),
        };
    }

    /// The stored shapes.
    pub fn shape(&self) -> ReplayShape {
        self.shape
    }

    /// Probability that a sample is relabelled with a future state.
    pub fn future_p(&self) -> f64 {
        self.future_p
    }

    /// Number of stored episodes.
    pub fn episodes(&self) -> usize {
        self.len
    }

    /// The stored episodes' slots from the oldest to the newest (after the
    /// buffer has wrapped, slot order is not the order of arrival).
    pub fn oldest_first(&self) -> impl Iterator<Item = usize> + '_ {
        let start = if self.len < self.max_episodes {
            0
        } else {
            self.next
        };
        (0..self.len).map(move |k| (start + k) % self.max_episodes.max(1))
    }

    /// Most episodes kept before the oldest is overwritten.
    pub fn max_episodes(&self) -> usize {
        self.max_episodes
    }

    /// Number of stored transitions.
    pub fn transitions(&self) -> usize {
        self.len * self.shape.episode_len
    }

    /// Stores an episode, overwriting the oldest when full.
    pub fn push(&mut self, ep: &Episode) {
        let ReplayShape {
            state_dim,
            action_dim,
            goal_dim,
            episode_len: t,
        } = self.shape;
        assert_eq!(ep.states.len(), (t + 1) * state_dim, "episode states");
        assert_eq!(ep.actions.len(), t * action_dim, "episode actions");
        assert_eq!(ep.goal.len(), goal_dim, "episode goal");
        let i = if self.len < self.max_episodes {
            self.states.extend_from_slice(&ep.states);
            self.actions.extend_from_slice(&ep.actions);
            self.goals.extend_from_slice(&ep.goal);
            self.motion.push(0.0);
            self.len += 1;
            self.len - 1
        } else {
            let i = self.next;
            self.states[i * (t + 1) * state_dim..(i + 1) * (t + 1) * state_dim]
                .copy_from_slice(&ep.states);
            self.actions[i * t * action_dim..(i + 1) * t * action_dim].copy_from_slice(&ep.actions);
            self.goals[i * goal_dim..(i + 1) * goal_dim].copy_from_slice(&ep.goal);
            i
        };
        self.motion[i] = self.episode_motion(i);
        if let Some(p) = self.priority {
            self.moved.retain(|&e| e != i);
            if self.motion[i] > p.min_motion {
                self.moved.push(i);
            }
        }
        self.next = (self.next + 1) % self.max_episodes;
    }

    /// State `t` (0..=T) of episode `e`.
    pub fn state(&self, e: usize, t: usize) -> &[f32] {
        let d = self.shape.state_dim;
        let start = (e * (self.shape.episode_len + 1) + t) * d;
        &self.states[start..start + d]
    }

    /// Action `t` (0..T) of episode `e`.
    pub fn action(&self, e: usize, t: usize) -> &[f32] {
        let d = self.shape.action_dim;
        let start = (e * self.shape.episode_len + t) * d;
        &self.actions[start..start + d]
    }

    /// Goal of episode `e`.
    pub fn goal(&self, e: usize) -> &[f32] {
        let d = self.shape.goal_dim;
        &self.goals[e * d..(e + 1) * d]
    }

    /// Draws a transition `(episode, t)` (uniform, or from a moved episode
    /// with the priority's share) and, with probability `future_p`, a
    /// future index in `t + 1..=T`.
    fn draw(&self, rng: &mut ChaCha8Rng) -> (usize, usize, Option<usize>) {
        assert!(self.len > 0, "sampling from an empty replay buffer");
        let t_len = self.shape.episode_len;
        let e = match self.priority {
            Some(p) if !self.moved.is_empty() && rng.random_bool(p.share) => {
                self.moved[rng.random_range(0..self.moved.len())]
            }
            _ => rng.random_range(0..self.len),
        };
        let t = rng.random_range(0..t_len);
        let future = if rng.random_bool(self.future_p) {
            Some(rng.random_range(t + 1..=t_len))
        } else {
            None
        };
        (e, t, future)
    }

    /// The stored episodes and the ring cursor as named tensors
    /// (`PREFIX.states`, `PREFIX.actions`, `PREFIX.goals`, `PREFIX.cursor`;
    /// the prefix is `replay`, or one per task's buffer), for exact resume.
    pub fn named_tensors(
        &self,
        prefix: &str,
    ) -> candle_core::Result<Vec<(String, candle_core::Tensor)>> {
        use candle_core::{Device, Tensor};
        let cpu = &Device::Cpu;
        Ok(vec![
            (
                format!("{prefix}.states"),
                Tensor::new(self.states.as_slice(), cpu)?,
            ),
            (
                format!("{prefix}.actions"),
                Tensor::new(self.actions.as_slice(), cpu)?,
            ),
            (
                format!("{prefix}.goals"),
                Tensor::new(self.goals.as_slice(), cpu)?,
            ),
            (
                format!("{prefix}.cursor"),
                Tensor::new(&[self.len as f64, self.next as f64], cpu)?,
            ),
        ])
    }

    /// Restores what [`ReplayBuffer::named_tensors`] saved under `prefix`;
    /// checks every length against this buffer's shapes and changes nothing
    /// on error.
    pub fn load_named(
        &mut self,
        map: &crate::checkpoint::TensorMap,
        prefix: &str,
    ) -> Result<(), LoadError> {
        let get = |name: &str| vector::<f32>(map, &format!("{prefix}.{name}"));
        let cursor_name = format!("{prefix}.cursor");
        let cursor = vector::<f64>(map, &cursor_name)?;
        let [len, next] = cursor[..] else {
            return Err(LoadError::Unfit(format!(
                "tensor `{cursor_name}` must hold [len, next]"
            )));
        };
        let (len, next) = (len as usize, next as usize);
        let (states, actions, goals) = (get("states")?, get("actions")?, get("goals")?);
        let ReplayShape {
            state_dim,
            action_dim,
            goal_dim,
            episode_len: t,
        } = self.shape;
        if len > self.max_episodes
            || next >= self.max_episodes
            || states.len() != len * (t + 1) * state_dim
            || actions.len() != len * t * action_dim
            || goals.len() != len * goal_dim
        {
            return Err(LoadError::Unfit(format!(
                "replay holds {} states, {} actions, {} goals for {len} episodes (cursor {next}), which does not fit episodes of {t} steps, state {state_dim}, action {action_dim}, goal {goal_dim} and at most {} episodes",
                states.len(),
                actions.len(),
                goals.len(),
                self.max_episodes
            )));
        }
        (self.states, self.actions, self.goals, self.len, self.next) =
            (states, actions, goals, len, next);
        self.recount_moved();
        Ok(())
    }

    /// Samples `n` metric transitions: with HER's future probability the
    /// target is a later state of the same episode, else as `other` says.
    pub fn sample_metric(
        &self,
        n: usize,
        other: OtherTargets,
        rng: &mut ChaCha8Rng,
        out: &mut MetricBatch,
    ) {
        let ds = self.shape.state_dim;
        out.states.clear();
        out.actions.clear();
        out.next_states.clear();
        out.targets.clear();
        out.target_is_next.clear();
        for _ in 0..n {
            let (e, t, future) = self.draw(rng);
            let target = match future {
                Some(tf) => self.state(e, tf),
                None => match other {
                    OtherTargets::Random => {
                        let e2 = rng.random_range(0..self.len);
                        self.state(e2, rng.random_range(0..=self.shape.episode_len))
                    }
                    OtherTargets::Future => {
                        self.state(e, rng.random_range(t + 1..=self.shape.episode_len))
                    }
                },
            };
            let next = self.state(e, t + 1);
            out.states.extend_from_slice(self.state(e, t));
            out.actions.extend_from_slice(self.action(e, t));
            out.next_states.extend_from_slice(next);
            out.targets.extend_from_slice(target);
            out.target_is_next.push(f32::from(u8::from(next == target)));
        }
        debug_assert_eq!(out.states.len(), n * ds);
    }

    /// Samples `n` goal-conditioned transitions.
    pub fn sample_goal(&self, n: usize, rng: &mut ChaCha8Rng, out: &mut GoalBatch) {
        out.states.clear();
        out.actions.clear();
        out.next_states.clear();
        out.goals.clear();
        out.goal_states.clear();
        out.goal_from_state.clear();
        for _ in 0..n {
            let (e, t, future) = self.draw(rng);
            out.states.extend_from_slice(self.state(e, t));
            out.actions.extend_from_slice(self.action(e, t));
            out.next_states.extend_from_slice(self.state(e, t + 1));
            match future {
                Some(tf) => {
                    let s = self.state(e, tf);
                    out.goals.extend(self.goal_indices.iter().map(|&i| s[i]));
                    out.goal_states.extend_from_slice(s);
                    out.goal_from_state.push(1.0);
                }
                None => {
                    out.goals.extend_from_slice(self.goal(e));
                    out.goal_states
                        .extend_from_slice(self.state(e, self.shape.episode_len));
                    out.goal_from_state.push(0.0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests;

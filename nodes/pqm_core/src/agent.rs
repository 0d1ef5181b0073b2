//! What the training loop needs from a learner ([`Agent`]) and from its
//! actions ([`PolicyAction`], with the exploration of each action space),
//! and the goal test shared by learners that compute rewards (DQN, DDPG)
//! and by evaluation.

use crate::checkpoint::{LoadError, TensorMap};
use crate::replay::{Episode, ReplayBuffer};
use crate::Result;
use candle_core::Tensor;
use pqm_envs::Action;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The learners of discrete actions (bit-flip): a bit-flip run can name
/// no other, checked where its configuration is parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DiscreteAlgo {
    /// Planning quasi-metric + aimer (the paper's method).
    Pqm,
    /// DQN + HER (the bit-flip baseline).
    Dqn,
}

/// The learners of continuous actions (Fetch): a Fetch run can name no
/// other, checked where its configuration is parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContinuousAlgo {
    /// Planning quasi-metric + aimer (the paper's method).
    Pqm,
    /// DDPG + HER (the Fetch baseline).
    Ddpg,
}

impl DiscreteAlgo {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            DiscreteAlgo::Pqm => "pqm",
            DiscreteAlgo::Dqn => "dqn",
        }
    }
}

impl ContinuousAlgo {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            ContinuousAlgo::Pqm => "pqm",
            ContinuousAlgo::Ddpg => "ddpg",
        }
    }
}

/// When a state reaches a goal: every goal coordinate within `tolerance`
/// (`max` norm, bit-flip) or the Euclidean distance below it (Fetch).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalTest {
    /// The state coordinates a goal constrains.
    pub indices: Vec<usize>,
    /// Distance below which the goal is reached.
    pub tolerance: f32,
    /// `true`: Euclidean distance; `false`: largest coordinate difference.
    pub euclidean: bool,
}

impl GoalTest {
    /// Whether `state` reaches `goal`.
    pub fn reached(&self, state: &[f32], goal: &[f32]) -> bool {
        let diffs = self.indices.iter().zip(goal).map(|(&i, &g)| state[i] - g);
        if self.euclidean {
            diffs.map(|d| d * d).sum::<f32>().sqrt() < self.tolerance
        } else {
            diffs.map(f32::abs).fold(0.0, f32::max) < self.tolerance
        }
    }
}

/// Losses of one optimisation step (0 where a learner has no such term).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepLosses {
    /// Metric (PQM), Q (DQN) or critic (DDPG) loss.
    pub value: f32,
    /// Aimer loss (PQM only).
    pub aimer: f32,
    /// Actor loss (continuous PQM and DDPG).
    #[serde(default)]
    pub actor: f32,
}

/// What the one training loop ([`crate::train::Trainer`]) needs from a
/// learner: its policy, normaliser updates, optimisation steps and the
/// state a checkpoint holds. A learner of several tasks (one aimer each on
/// one metric) takes the task's index `task`; a single-task learner knows
/// task 0 alone and refuses any other.
pub trait Agent: Send {
    /// The policy's output for one state: a discrete action's index
    /// (`usize`) or a continuous action (`Vec<f32>` in `[-1, 1]^n`).
    type Action: PolicyAction;
    /// The deterministic policy of task `task` for rows of states
    /// (`n * state_dim`) and goals (`n * goal_dim`): one action per row.
    fn act(&self, task: usize, states: &[f32], goals: &[f32]) -> Result<Vec<Self::Action>>;
    /// Updates the input normalisers with a finished episode of `task`.
    fn observe(&mut self, task: usize, episode: &Episode) -> Result<()>;
    /// One optimisation step on `task`'s replay, returning every loss.
    fn train_step(
        &mut self,
        task: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses>;
    /// The end of a cycle of optimisation steps: the target networks'
    /// Polyak update of the learners that make it per cycle (DDPG,
    /// continuous PQM); nothing for those that make it every step.
    fn end_cycle(&mut self) -> Result<()>;
    /// Every network and normaliser, as named tensors.
    fn weights(&self) -> Result<Vec<(String, Tensor)>>;
    /// Optimiser state, as named tensors.
    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>>;
    /// Restores what [`Agent::weights`] saved; nothing changes on error.
    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError>;
    /// Restores what [`Agent::optimizer_state`] saved.
    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError>;
}

impl<T: Agent + ?Sized> Agent for Box<T> {
    type Action = T::Action;
    fn act(&self, task: usize, states: &[f32], goals: &[f32]) -> Result<Vec<Self::Action>> {
        (**self).act(task, states, goals)
    }
    fn observe(&mut self, task: usize, episode: &Episode) -> Result<()> {
        (**self).observe(task, episode)
    }
    fn train_step(
        &mut self,
        task: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        (**self).train_step(task, buffer, rng)
    }
    fn end_cycle(&mut self) -> Result<()> {
        (**self).end_cycle()
    }
    fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        (**self).weights()
    }
    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        (**self).optimizer_state()
    }
    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        (**self).load_weights(map)
    }
    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        (**self).load_optimizer_state(map)
    }
}

/// The error of a single-task learner asked for another task.
pub(crate) fn no_task(k: usize) -> crate::CoreError {
    crate::CoreError::Config(format!("no task {k}: this learner serves one task"))
}

/// An action as the training loop handles it: explored, sent to the
/// environment, stored in an episode.
pub trait PolicyAction: Clone + Send {
    /// How training episodes explore around the policy (a value the loop
    /// applies; test episodes do not explore).
    type Exploration: Clone + Send + Sync;
    /// Replaces or perturbs the policy's action, drawing from `rng`.
    fn explore(&mut self, how: &Self::Exploration, rng: &mut ChaCha8Rng);
    /// The action in the environment's terms.
    fn to_env(&self) -> Action;
    /// Appends the action to an episode's flat action list.
    fn store(&self, actions: &mut Vec<f32>);
}

/// Discrete exploration: with probability `epsilon`, a uniformly random
/// one of `n_actions` actions instead of the policy's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpsilonGreedy {
    pub epsilon: f64,
    pub n_actions: usize,
}

impl PolicyAction for usize {
    type Exploration = EpsilonGreedy;

    fn explore(&mut self, how: &EpsilonGreedy, rng: &mut ChaCha8Rng) {
        if how.epsilon > 0.0 && rng.random_bool(how.epsilon) {
            *self = rng.random_range(0..how.n_actions);
        }
    }

    fn to_env(&self) -> Action {
        Action::Discrete(*self)
    }

    fn store(&self, actions: &mut Vec<f32>) {
        actions.push(*self as f32);
    }
}

/// The HER baselines' continuous exploration: with probability
/// `random_eps` a uniformly random action, else the policy's plus gaussian
/// noise of std `noise_eps`, clipped to `[-1, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomOrGaussian {
    pub random_eps: f64,
    pub noise_eps: f64,
}

impl PolicyAction for Vec<f32> {
    type Exploration = RandomOrGaussian;

    fn explore(&mut self, how: &RandomOrGaussian, rng: &mut ChaCha8Rng) {
        if how.random_eps > 0.0 && rng.random_bool(how.random_eps) {
            self.iter_mut()
                .for_each(|x| *x = rng.random_range(-1.0..1.0));
        } else if how.noise_eps > 0.0 {
            let noise = rand_distr::Normal::new(0.0f32, how.noise_eps as f32).expect("std > 0");
            self.iter_mut()
                .for_each(|x| *x = (*x + rng.sample(noise)).clamp(-1.0, 1.0));
        }
    }

    fn to_env(&self) -> Action {
        Action::Continuous(self.clone())
    }

    fn store(&self, actions: &mut Vec<f32>) {
        actions.extend_from_slice(self);
    }
}

//! What the training loop needs from a learner, and the goal test shared by
//! learners that compute rewards (DQN) and by evaluation.

use crate::checkpoint::TensorMap;
use crate::replay::{Episode, ReplayBuffer};
use crate::Result;
use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which learner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Planning quasi-metric + aimer (the paper's method).
    Pqm,
    /// DQN + HER (the bit-flip baseline).
    Dqn,
    /// DDPG + HER (the Fetch baseline).
    Ddpg,
}

impl Algo {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Pqm => "pqm",
            Algo::Dqn => "dqn",
            Algo::Ddpg => "ddpg",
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
    /// Metric (PQM) or Q (DQN) loss.
    pub value: f32,
    /// Aimer loss (PQM only).
    pub aimer: f32,
}

/// A goal-conditioned learner over discrete actions.
pub trait DiscreteAgent: Send {
    /// Which algorithm this is.
    fn algo(&self) -> Algo;
    /// Greedy actions for rows of states (`n * state_dim`) and goals
    /// (`n * goal_dim`).
    fn greedy(&self, states: &[f32], goals: &[f32]) -> Result<Vec<usize>>;
    /// Updates the input normalisers with a finished episode.
    fn observe(&mut self, episode: &Episode);
    /// One optimisation step (including the target-network update).
    fn train_step(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<StepLosses>;
    /// Every network and normaliser, as named tensors.
    fn weights(&self) -> Result<Vec<(String, Tensor)>>;
    /// Optimiser state, as named tensors.
    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>>;
    /// Restores what [`DiscreteAgent::weights`] saved; nothing changes on error.
    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), String>;
    /// Restores what [`DiscreteAgent::optimizer_state`] saved.
    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), String>;
    /// Takes the task-agnostic parts (metric, its target, the state
    /// normaliser) from another run's weights; the aimer stays fresh.
    fn load_transfer(&mut self, map: &TensorMap) -> std::result::Result<(), String>;
}

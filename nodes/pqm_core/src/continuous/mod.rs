//! Learners over continuous actions (the Fetch arm): the continuous PQM
//! ([`pqm::ContinuousPqm`]) and DDPG + HER ([`ddpg::Ddpg`]), and the
//! cycle-based training loop of the HER baselines ([`trainer`]).

pub mod ddpg;
pub mod inference;
pub mod pqm;
pub mod trainer;

pub use ddpg::{Ddpg, DdpgConfig};
pub use pqm::{ContinuousPqm, ContinuousPqmConfig};
pub use trainer::{ContinuousTrainConfig, ContinuousTrainer, LrStep, ResumeOverrides};

use crate::agent::StepLosses;
use crate::checkpoint::TensorMap;
use crate::replay::{Episode, ReplayBuffer};
use crate::Result;
use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;

/// Layer-size helper.
pub(crate) struct Mlps;

impl Mlps {
    /// `[input, hidden..., output]`.
    pub(crate) fn sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
        let mut s = vec![input];
        s.extend_from_slice(hidden);
        s.push(output);
        s
    }
}

fn no_task(k: usize) -> crate::CoreError {
    crate::CoreError::Config(format!("no task {k}: this learner serves one task"))
}

/// A goal-conditioned learner over continuous actions in `[-1, 1]^n`.
pub trait ContinuousAgent: Send {
    /// Deterministic actions for rows of states and goals, flat (`n * action_dim`).
    fn act(&self, states: &[f32], goals: &[f32]) -> Result<Vec<f32>>;
    /// The aimer's target states `h(s, g)` (raw units, flat), for learners
    /// that have an aimer.
    fn aim(&self, _states: &[f32], _goals: &[f32]) -> Result<Option<Vec<f32>>> {
        Ok(None)
    }
    /// The estimated steps from each state to its target, for learners
    /// with a quasi-metric.
    fn estimate(&self, _states: &[f32], _targets: &[f32]) -> Result<Option<Vec<f32>>> {
        Ok(None)
    }
    /// Updates the input normalisers with a finished episode.
    fn observe(&mut self, episode: &Episode);
    /// One optimisation step (no target-network update).
    fn train_step(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<StepLosses>;
    /// Task `k`'s policy, for learners with one aimer per task (task 0 is
    /// [`Self::act`]; a single-task learner has no other).
    fn act_task(&self, k: usize, states: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        match k {
            0 => self.act(states, goals),
            _ => Err(no_task(k)),
        }
    }
    /// [`Self::observe`] for an episode of task `k`.
    fn observe_task(&mut self, k: usize, episode: &Episode) -> Result<()> {
        match k {
            0 => {
                self.observe(episode);
                Ok(())
            }
            _ => Err(no_task(k)),
        }
    }
    /// [`Self::train_step`] on task `k`'s replay.
    fn train_task_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        match k {
            0 => self.train_step(buffer, rng),
            _ => Err(no_task(k)),
        }
    }
    /// Task `k`'s aimer alone, one optimisation step on a frozen metric
    /// and actor (a new task on a trained metric), for learners with aimers.
    fn train_task_aimer_step(
        &mut self,
        k: usize,
        _buffer: &ReplayBuffer,
        _rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        Err(no_task(k))
    }
    /// Task `k`'s goal normaliser alone (the state normaliser, an input of
    /// the frozen metric, stays), for learners with aimers.
    fn observe_task_goals(&mut self, k: usize, _episode: &Episode) -> Result<()> {
        Err(no_task(k))
    }
    /// Polyak update of the target networks (after every cycle).
    fn update_targets(&mut self) -> Result<()>;
    /// Every network and normaliser, as named tensors.
    fn weights(&self) -> Result<Vec<(String, Tensor)>>;
    /// Restores what [`ContinuousAgent::weights`] saved; nothing changes on error.
    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), String>;
    /// Transfer: takes the task-agnostic part of another run's weights
    /// (PQM: metric, actor, their targets and the input normalisers),
    /// keeping this learner's aimers; nothing changes on error.
    fn load_metric(&mut self, _map: &TensorMap) -> std::result::Result<(), String> {
        Err("only a PQM learner has a metric and actor to transfer".into())
    }
    /// [`Self::load_metric`] without any goal normaliser (the critic, the
    /// actor, their targets, the state normaliser): for a run of several
    /// tasks, whose goals are not the source's.
    fn load_shared(&mut self, _map: &TensorMap) -> std::result::Result<(), String> {
        Err("only a PQM learner has a metric and actor to transfer".into())
    }
    /// Starts task `k`'s aimer and goal normaliser from single-aimer
    /// weights (`aimer.*`, `goal_norm.*`), for learners with aimers.
    fn load_task_aimer(&mut self, _k: usize, _map: &TensorMap) -> std::result::Result<(), String> {
        Err("only a PQM learner has aimers".into())
    }
    /// Starts task `k`'s goal normaliser afresh (after a transfer whose
    /// statistics are another task's), for learners with aimers.
    fn reset_task_goal_norm(&mut self, k: usize) -> Result<()> {
        Err(no_task(k))
    }
    /// Every optimiser's moments and step count, as named tensors (resume).
    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>>;
    /// Restores what [`ContinuousAgent::optimizer_state`] saved.
    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), String>;
}

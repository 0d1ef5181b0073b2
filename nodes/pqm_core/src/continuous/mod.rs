//! Learners over continuous actions (the Fetch arm): the continuous PQM
//! ([`pqm::ContinuousPqm`]) and DDPG + HER ([`ddpg::Ddpg`]), their run
//! configuration ([`config`]) and runs on the one training loop
//! ([`trainer`]).

pub mod assembly;
pub mod config;
pub mod ddpg;
pub mod inference;
pub mod knobs;
pub mod pqm;
pub mod resume;
pub mod trainer;

pub use assembly::{assemble, assemble_pqm, EnvFacts};
pub use config::{ContinuousTrainConfig, LrStep, ResumeOverrides, FETCH_EPOCHS};
pub use ddpg::{Ddpg, DdpgConfig};
pub use pqm::{ContinuousPqm, ContinuousPqmConfig};
pub use trainer::ContinuousTrainer;

use crate::agent::{no_task, Agent};
use crate::checkpoint::{LoadError, TensorMap};
use crate::Result;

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

/// Rows of a flat `n * action_dim` action list, one action each.
pub(crate) fn action_rows(flat: &[f32], action_dim: usize) -> Vec<Vec<f32>> {
    flat.chunks(action_dim).map(<[f32]>::to_vec).collect()
}

/// What serving, evaluation and transfer need of a continuous-control
/// learner beside the training loop's [`Agent`]: the aimer and the
/// quasi-metric of learners that have them, and taking parts of another
/// run's weights.
pub trait ContinuousAgent: Agent<Action = Vec<f32>> {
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
    /// Transfer: takes the task-agnostic part of another run's weights
    /// (PQM: metric, actor, their targets and the input normalisers),
    /// keeping this learner's aimers; nothing changes on error.
    fn load_metric(&mut self, _map: &TensorMap) -> std::result::Result<(), LoadError> {
        Err(LoadError::Refused(
            "only a PQM learner has a metric and actor to transfer".into(),
        ))
    }
    /// [`Self::load_metric`] without any goal normaliser (the critic, the
    /// actor, their targets, the state normaliser): for a run of several
    /// tasks, whose goals are not the source's.
    fn load_shared(&mut self, _map: &TensorMap) -> std::result::Result<(), LoadError> {
        Err(LoadError::Refused(
            "only a PQM learner has a metric and actor to transfer".into(),
        ))
    }
    /// Starts task `k`'s aimer and goal normaliser from single-aimer
    /// weights (`aimer.*`, `goal_norm.*`), for learners with aimers.
    fn load_task_aimer(
        &mut self,
        _k: usize,
        _map: &TensorMap,
    ) -> std::result::Result<(), LoadError> {
        Err(LoadError::Refused("only a PQM learner has aimers".into()))
    }
    /// Starts task `k`'s goal normaliser afresh (after a transfer whose
    /// statistics are another task's), for learners with aimers.
    fn reset_task_goal_norm(&mut self, k: usize) -> Result<()> {
        Err(no_task(k))
    }
    /// From now on, trains the aimers alone: observing an episode updates
    /// its task's goal normaliser only, a step moves its aimer only, and
    /// the critic, actor, their targets and the state normaliser stay (a
    /// new task on a trained metric), for learners with aimers.
    fn freeze_metric(&mut self) -> Result<()> {
        Err(crate::CoreError::Config(
            "only a PQM learner has aimers to train on a frozen metric".into(),
        ))
    }
}

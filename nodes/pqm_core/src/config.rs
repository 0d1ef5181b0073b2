//! One typed configuration per run, written as YAML beside the checkpoint.

use crate::agent::{DiscreteAlgo, GoalTest};
use crate::discrete::{DqnConfig, PqmConfig};
use crate::{CoreError, Result};
use pqm_envs::{BitFlip, GoalEnv};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Default epsilon of the bit-flip epsilon-greedy exploration: the fastest
/// of 0.1, 0.2, 0.3 and 0.5 for both PQM and DQN+HER over three seeds
/// (docs/RESULTS.md, "Exploration").
pub const BITFLIP_EPSILON: f64 = 0.5;

/// Bits of the bit-flip environment (the paper's 30).
pub const BITFLIP_BITS: usize = 30;

/// Epochs of a bit-flip run (the paper's 500).
pub const BITFLIP_EPOCHS: usize = 500;

/// Which environment and task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSpec {
    /// Environment name (`bitflip`).
    pub name: String,
    /// Number of bits (bit-flip).
    pub bits: usize,
    /// Task: `first`, `last`, or explicit coordinate indices `0,1,2`.
    pub task: String,
}

impl EnvSpec {
    /// Valid environment names.
    pub const VALID: &'static [&'static str] = &["bitflip"];

    /// Builds one environment instance.
    pub fn make(&self) -> Result<BitFlip> {
        match self.name.as_str() {
            "bitflip" => Ok(BitFlip::from_spec(self.bits, &self.task)?),
            other => Err(pqm_envs::EnvError::UnknownEnv {
                name: other.into(),
                valid: Self::VALID.join(", "),
            }
            .into()),
        }
    }

    /// The success test of this environment's task.
    pub fn goal_test(&self) -> Result<GoalTest> {
        let env = self.make()?;
        Ok(GoalTest {
            indices: env.task().indices.clone(),
            tolerance: 0.5,
            euclidean: false,
        })
    }
}

/// Everything that defines a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub env: EnvSpec,
    pub algo: DiscreteAlgo,
    pub seed: u64,
    pub epochs: usize,
    /// Training episodes per epoch (paper: 16), run side by side.
    pub episodes_per_epoch: usize,
    /// Optimisation steps per epoch (paper: 40).
    pub opt_steps_per_epoch: usize,
    /// Greedy test episodes after each epoch.
    pub test_episodes: usize,
    /// Epsilon of the epsilon-greedy exploration.
    pub epsilon: f64,
    /// Replay capacity in transitions (paper: 1e6).
    pub buffer_size: usize,
    /// HER relabelling ratio (future_p = 1 - 1/(1 + k)).
    pub replay_k: f64,
    /// PQM hyper-parameters (used when `algo = pqm`).
    #[serde(default)]
    pub pqm: PqmConfig,
    /// DQN hyper-parameters (used when `algo = dqn`).
    #[serde(default)]
    pub dqn: DqnConfig,
    /// Run folder whose metric initialises this run's (PQM transfer).
    #[serde(default)]
    pub transfer_from: Option<PathBuf>,
}

impl TrainConfig {
    /// The paper's bit-flip set-up for one task, algorithm and seed.
    pub fn bitflip(bits: usize, task: &str, algo: DiscreteAlgo, seed: u64, epochs: usize) -> Self {
        Self {
            env: EnvSpec {
                name: "bitflip".into(),
                bits,
                task: task.into(),
            },
            algo,
            seed,
            epochs,
            episodes_per_epoch: 16,
            opt_steps_per_epoch: 40,
            test_episodes: 50,
            epsilon: BITFLIP_EPSILON,
            buffer_size: 1_000_000,
            replay_k: 4.0,
            pqm: PqmConfig::default(),
            dqn: DqnConfig::default(),
            transfer_from: None,
        }
    }

    /// Checks ranges; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: String, allowed: &str| {
            Err(CoreError::Config(format!(
                "`{field}` = {value} is out of range: allowed {allowed}"
            )))
        };
        if !(0.0..=1.0).contains(&self.epsilon) {
            return bad("epsilon", self.epsilon.to_string(), "0.0..=1.0");
        }
        if self.episodes_per_epoch == 0 {
            return bad("episodes_per_epoch", "0".into(), ">= 1");
        }
        if self.test_episodes == 0 {
            return bad("test_episodes", "0".into(), ">= 1");
        }
        if self.replay_k.is_nan() || self.replay_k < 0.0 {
            return bad("replay_k", self.replay_k.to_string(), ">= 0");
        }
        let batch = match self.algo {
            DiscreteAlgo::Pqm => self.pqm.batch_size,
            DiscreteAlgo::Dqn => self.dqn.batch_size,
        };
        if batch == 0 {
            return bad("batch_size", "0".into(), ">= 1");
        }
        if self.buffer_size < self.env.make()?.episode_len() {
            return bad(
                "buffer_size",
                self.buffer_size.to_string(),
                ">= one episode",
            );
        }
        if self.transfer_from.is_some() && self.algo != DiscreteAlgo::Pqm {
            return Err(CoreError::Config(
                "`transfer_from` needs `algo` = pqm: DQN's Q(s, g) is specific to one task".into(),
            ));
        }
        Ok(())
    }
}

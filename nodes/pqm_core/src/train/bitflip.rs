//! Bit-flip runs (ALGORITHM.md, bit-flip) on the one training loop: an
//! epoch is one cycle of `episodes_per_epoch` epsilon-greedy episodes side
//! by side and `opt_steps_per_epoch` optimisation steps, then greedy test
//! episodes (success: the goal reached at any step). The run folder
//! ([`RunFolder`]) holds the weights, the optimiser state and the manifest.

use super::local::{LocalEnvs, SuccessAt};
use super::{Plan, Progress, Schedule, Score, Trainer};
use crate::agent::{no_task, Agent, DiscreteAlgo, EpsilonGreedy, StepLosses};
use crate::checkpoint::{save_tensors, CheckpointError, LoadError, TensorMap};
use crate::config::TrainConfig;
use crate::curve::EpochRecord;
use crate::discrete::{DiscretePqm, Dqn};
use crate::replay::{Episode, ReplayBuffer, ReplayShape};
use crate::run_folder::{Manifest, RunConfig, RunFolder, Written};
use crate::{CoreError, Result};
use candle_core::{Device, Tensor};
use pqm_envs::{ActionSpace, GoalEnv};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// A discrete learner of either kind (boxed: the agents are large).
pub enum AnyAgent {
    Pqm(Box<DiscretePqm>),
    Dqn(Box<Dqn>),
}

impl AnyAgent {
    /// A fresh agent for `config`.
    pub fn new(config: &TrainConfig, rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        let env = config.env.make()?;
        let n_actions = discrete_actions(&env)?;
        let goal_test = config.env.goal_test()?;
        Ok(match config.algo {
            DiscreteAlgo::Pqm => AnyAgent::Pqm(Box::new(DiscretePqm::new(
                env.state_dim(),
                n_actions,
                goal_test.indices,
                config.pqm.clone(),
                rng,
                device,
            )?)),
            DiscreteAlgo::Dqn => AnyAgent::Dqn(Box::new(Dqn::new(
                env.state_dim(),
                n_actions,
                goal_test,
                config.dqn.clone(),
                rng,
                device,
            )?)),
        })
    }

    /// Which algorithm this is.
    pub fn algo(&self) -> DiscreteAlgo {
        match self {
            AnyAgent::Pqm(_) => DiscreteAlgo::Pqm,
            AnyAgent::Dqn(_) => DiscreteAlgo::Dqn,
        }
    }

    /// Greedy actions for rows of states and goals.
    pub fn greedy(&self, states: &[f32], goals: &[f32]) -> Result<Vec<usize>> {
        match self {
            AnyAgent::Pqm(a) => a.greedy(states, goals),
            AnyAgent::Dqn(a) => a.greedy(states, goals),
        }
    }

    /// Takes the task-agnostic parts (metric, its target, the state
    /// normaliser) from another run's weights; refused by DQN, which has none.
    pub fn load_transfer(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        match self {
            AnyAgent::Pqm(a) => a.load_transfer(map),
            AnyAgent::Dqn(a) => a.load_transfer(map),
        }
    }
}

/// The number of actions of a discrete environment.
fn discrete_actions(env: &dyn GoalEnv) -> Result<usize> {
    match env.action_space() {
        ActionSpace::Discrete(n) => Ok(n),
        ActionSpace::Continuous(_) => Err(CoreError::Config(
            "the discrete learners need a discrete action space".into(),
        )),
    }
}

impl Agent for AnyAgent {
    type Action = usize;

    fn act(&self, task: usize, states: &[f32], goals: &[f32]) -> Result<Vec<usize>> {
        match task {
            0 => self.greedy(states, goals),
            _ => Err(no_task(task)),
        }
    }

    fn observe(&mut self, task: usize, episode: &Episode) -> Result<()> {
        if task != 0 {
            return Err(no_task(task));
        }
        match self {
            AnyAgent::Pqm(a) => a.observe_episode(episode),
            AnyAgent::Dqn(a) => a.observe_episode(episode),
        }
        Ok(())
    }

    fn train_step(
        &mut self,
        task: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        match (task, self) {
            (0, AnyAgent::Pqm(a)) => a.optimise(buffer, rng),
            (0, AnyAgent::Dqn(a)) => a.optimise(buffer, rng),
            _ => Err(no_task(task)),
        }
    }

    /// The target networks follow every optimisation step.
    fn end_cycle(&mut self) -> Result<()> {
        Ok(())
    }

    fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        match self {
            AnyAgent::Pqm(a) => a.weights(),
            AnyAgent::Dqn(a) => a.weights(),
        }
    }

    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        match self {
            AnyAgent::Pqm(a) => a.optimizer_state(),
            AnyAgent::Dqn(a) => a.optimizer_state(),
        }
    }

    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        match self {
            AnyAgent::Pqm(a) => a.load_weights(map),
            AnyAgent::Dqn(a) => a.load_weights(map),
        }
    }

    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        match self {
            AnyAgent::Pqm(a) => a.load_optimizer_state(map),
            AnyAgent::Dqn(a) => a.load_optimizer_state(map),
        }
    }
}

/// Loads a trained agent from a bit-flip run folder, with its configuration.
pub fn load_agent(run: &Path, device: &Device) -> Result<(TrainConfig, AnyAgent)> {
    let folder = RunFolder::new(run);
    let (_, config) = folder.read_bitflip()?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = AnyAgent::new(&config, &mut rng, device)?;
    let map = folder.read_weights(device)?;
    agent
        .load_weights(&map)
        .map_err(|reason| CheckpointError::mismatch(&folder.weights_path(), reason))?;
    Ok((config, agent))
}

/// One bit-flip run in progress: its configuration and the one loop.
pub struct BitFlipTrainer {
    config: TrainConfig,
    core: Trainer<AnyAgent, LocalEnvs>,
}

impl BitFlipTrainer {
    /// A fresh run (with the transferred metric when `transfer_from` is set).
    pub fn new(config: TrainConfig, device: &Device) -> Result<Self> {
        config.validate()?;
        let mut progress = Progress::new(config.seed);
        let mut agent = AnyAgent::new(&config, &mut progress.rng, device)?;
        if let Some(source) = &config.transfer_from {
            transfer(&config, source, &mut agent, device)?;
        }
        let envs = (0..config.episodes_per_epoch.max(config.test_episodes))
            .map(|_| config.env.make().map(|e| Box::new(e) as Box<dyn GoalEnv>))
            .collect::<Result<Vec<_>>>()?;
        let probe = &envs[0];
        let shape = ReplayShape {
            state_dim: probe.state_dim(),
            action_dim: 1,
            goal_dim: probe.task().len(),
            episode_len: probe.episode_len(),
        };
        let buffer = ReplayBuffer::new(
            shape,
            config.buffer_size,
            config.replay_k,
            probe.task().indices.clone(),
        );
        let plan = Plan {
            schedule: Schedule {
                cycles_per_epoch: 1,
                episodes_per_cycle: config.episodes_per_epoch,
                opt_steps_per_cycle: config.opt_steps_per_epoch,
            },
            exploration: EpsilonGreedy {
                epsilon: config.epsilon,
                n_actions: discrete_actions(probe.as_ref())?,
            },
            test_episodes: config.test_episodes,
            turn_order: vec![0],
        };
        let source = LocalEnvs::new(vec![(None, envs)], SuccessAt::AnyStep);
        let core = Trainer::new(agent, source, vec![buffer], plan, progress);
        Ok(Self { config, core })
    }

    /// The run's configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The learner.
    pub fn agent(&self) -> &AnyAgent {
        self.core.agent()
    }

    /// Epochs completed.
    pub fn epoch(&self) -> usize {
        self.core.epoch()
    }

    /// The curve so far, one record per epoch.
    pub fn records(&self) -> &[EpochRecord] {
        self.core.records()
    }

    /// The run's closing line ([`super::Learner::closing_line`]).
    pub fn closing_line(&self, last: &EpochRecord) -> String {
        self.core.closing_line(last)
    }

    /// One epoch: rollouts, storage, optimisation, evaluation.
    pub fn run_epoch(&mut self) -> Result<EpochRecord> {
        self.core.run_epoch()
    }

    /// Greedy success rate and median time to goal over `test_episodes`.
    pub fn evaluate(&mut self) -> Result<Score> {
        self.core.evaluate()
    }

    /// One optimisation step on the current buffer (for benchmarks).
    pub fn train_step(&mut self) -> Result<()> {
        self.core.train_step()
    }

    /// Fills the buffer with `episodes` uniformly random episodes, without
    /// training (for benchmarks).
    pub fn collect(&mut self, episodes: usize) -> Result<()> {
        let random = EpsilonGreedy {
            epsilon: 1.0,
            ..*self.core.exploration()
        };
        let mut left = episodes;
        while left > 0 {
            let n = left.min(self.config.episodes_per_epoch);
            self.core.collect(n, &random)?;
            left -= n;
        }
        Ok(())
    }

    /// Writes the run folder `run`: weights and optimiser state
    /// (safetensors) and the manifest (this run's configuration and
    /// progress).
    pub fn save(&self, run: &Path) -> Result<()> {
        let folder = RunFolder::new(run);
        let agent = self.core.agent();
        folder.write_weights(&agent.weights()?)?;
        save_tensors(&folder.optimizer_path(), &agent.optimizer_state()?)?;
        let (env_steps, opt_steps) = self.core.steps();
        let written = Written::Train {
            epoch: self.core.epoch(),
            env_steps,
            opt_steps,
            dropped_episodes: 0,
        };
        folder.write_manifest(
            &Manifest::new(RunConfig::Bitflip(self.config.clone()), written),
            "pqm run checkpoint: weights.safetensors (networks, normalisers), optimizer.safetensors (Adam moments)",
        )
    }
}

/// Starts `agent` from the metric of the run folder `source` (trained on
/// the same environment and bits).
fn transfer(
    config: &TrainConfig,
    source: &Path,
    agent: &mut AnyAgent,
    device: &Device,
) -> Result<()> {
    let folder = RunFolder::new(source);
    let (_, source_config) = folder.read_bitflip()?;
    if source_config.env.name != config.env.name || source_config.env.bits != config.env.bits {
        return Err(CoreError::Config(format!(
            "cannot transfer from {}: it was trained on {} with {} bits, this run is {} with {} bits",
            source.display(),
            source_config.env.name,
            source_config.env.bits,
            config.env.name,
            config.env.bits
        )));
    }
    let map = folder.read_weights(device)?;
    agent
        .load_transfer(&map)
        .map_err(|reason| CheckpointError::mismatch(&folder.weights_path(), reason))?;
    Ok(())
}

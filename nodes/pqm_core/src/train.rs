//! The training loop (ALGORITHM.md, bit-flip): an epoch runs
//! `episodes_per_epoch` episodes side by side with epsilon-greedy
//! exploration, stores them (HER replay, normaliser update), takes
//! `opt_steps_per_epoch` optimisation steps, then measures success and time
//! to goal on greedy test episodes.

use crate::agent::{Algo, DiscreteAgent};
use crate::checkpoint::{load_tensors, save_tensors, write_atomic, CheckpointError};
use crate::config::TrainConfig;
use crate::curve::{median_time_to_goal, EpochRecord};
use crate::discrete::{DiscretePqm, Dqn};
use crate::replay::{Episode, ReplayBuffer, ReplayShape};
use crate::{CoreError, Result};
use candle_core::Device;
use pqm_envs::{Action, ActionSpace, GoalEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A discrete learner of either kind (boxed: the agents are large).
pub enum AnyAgent {
    Pqm(Box<DiscretePqm>),
    Dqn(Box<Dqn>),
}

impl AnyAgent {
    /// A fresh agent for `config`.
    pub fn new(config: &TrainConfig, rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        let env = config.env.make()?;
        let ActionSpace::Discrete(n_actions) = env.action_space() else {
            return Err(CoreError::Config(
                "the discrete learners need a discrete action space".into(),
            ));
        };
        let goal_test = config.env.goal_test()?;
        Ok(match config.algo {
            Algo::Pqm => AnyAgent::Pqm(Box::new(DiscretePqm::new(
                env.state_dim(),
                n_actions,
                goal_test.indices,
                config.pqm.clone(),
                rng,
                device,
            )?)),
            Algo::Ddpg => {
                return Err(CoreError::Config(
                    "DDPG needs continuous actions (Fetch)".into(),
                ))
            }
            Algo::Dqn => AnyAgent::Dqn(Box::new(Dqn::new(
                env.state_dim(),
                n_actions,
                goal_test,
                config.dqn.clone(),
                rng,
                device,
            )?)),
        })
    }

    /// The agent behind the common interface.
    pub fn as_dyn(&self) -> &dyn DiscreteAgent {
        match self {
            AnyAgent::Pqm(a) => a.as_ref(),
            AnyAgent::Dqn(a) => a.as_ref(),
        }
    }

    /// The agent behind the common interface, mutably.
    pub fn as_dyn_mut(&mut self) -> &mut dyn DiscreteAgent {
        match self {
            AnyAgent::Pqm(a) => a.as_mut(),
            AnyAgent::Dqn(a) => a.as_mut(),
        }
    }
}

/// What `model/config.yaml` holds: the run's configuration and how far it got.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunManifest {
    /// Checkpoint format version.
    pub format: u32,
    pub config: TrainConfig,
    pub epoch: usize,
    pub env_steps: u64,
    pub opt_steps: u64,
}

/// Files of a run folder's checkpoint.
pub fn model_dir(run: &Path) -> PathBuf {
    run.join("model")
}

/// Reads a run's manifest.
pub fn read_manifest(run: &Path) -> Result<RunManifest> {
    let path = model_dir(run).join("config.yaml");
    let text = std::fs::read_to_string(&path)
        .map_err(|_| CheckpointError::Missing { path: path.clone() })?;
    serde_norway::from_str(&text).map_err(|e| {
        CheckpointError::Corrupt {
            path,
            reason: e.to_string(),
        }
        .into()
    })
}

/// Loads a trained agent from a run folder.
pub fn load_agent(run: &Path, device: &Device) -> Result<(RunManifest, AnyAgent)> {
    let manifest = read_manifest(run)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = AnyAgent::new(&manifest.config, &mut rng, device)?;
    let path = model_dir(run).join("weights.safetensors");
    let map = load_tensors(&path, device)?;
    agent
        .as_dyn_mut()
        .load_weights(&map)
        .map_err(|reason| CheckpointError::Mismatch { path, reason })?;
    Ok((manifest, agent))
}

/// One training run in progress.
pub struct Trainer {
    config: TrainConfig,
    envs: Vec<Box<dyn GoalEnv>>,
    agent: AnyAgent,
    buffer: ReplayBuffer,
    rng: ChaCha8Rng,
    test_rng: ChaCha8Rng,
    epoch: usize,
    env_steps: u64,
    opt_steps: u64,
    started: Instant,
}

impl Trainer {
    /// A fresh run (with the transferred metric when `transfer_from` is set).
    pub fn new(config: TrainConfig, device: &Device) -> Result<Self> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let test_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x7e57_7e57_7e57_7e57);
        let mut agent = AnyAgent::new(&config, &mut rng, device)?;
        if let Some(source) = &config.transfer_from {
            let source_manifest = read_manifest(source)?;
            if source_manifest.config.env.name != config.env.name
                || source_manifest.config.env.bits != config.env.bits
            {
                return Err(CoreError::Config(format!(
                    "cannot transfer from {}: it was trained on {} with {} bits, this run is {} with {} bits",
                    source.display(),
                    source_manifest.config.env.name,
                    source_manifest.config.env.bits,
                    config.env.name,
                    config.env.bits
                )));
            }
            let path = model_dir(source).join("weights.safetensors");
            let map = load_tensors(&path, device)?;
            agent
                .as_dyn_mut()
                .load_transfer(&map)
                .map_err(|reason| CheckpointError::Mismatch { path, reason })?;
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
        Ok(Self {
            config,
            envs,
            agent,
            buffer,
            rng,
            test_rng,
            epoch: 0,
            env_steps: 0,
            opt_steps: 0,
            started: Instant::now(),
        })
    }

    /// The run's configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// The learner.
    pub fn agent(&self) -> &AnyAgent {
        &self.agent
    }

    /// Epochs completed.
    pub fn epoch(&self) -> usize {
        self.epoch
    }

    /// Runs `n` episodes side by side; `epsilon` is the exploration rate
    /// (0 for greedy). Returns, per episode, the first step at which the
    /// goal was reached, and the episodes themselves.
    fn rollouts(
        &mut self,
        n: usize,
        epsilon: f64,
        test: bool,
    ) -> Result<(Vec<Option<usize>>, Vec<Episode>)> {
        let t_len = self.envs[0].episode_len();
        let d = self.envs[0].state_dim();
        let ActionSpace::Discrete(n_actions) = self.envs[0].action_space() else {
            unreachable!("checked in AnyAgent::new")
        };
        let rng = if test {
            &mut self.test_rng
        } else {
            &mut self.rng
        };
        let mut states = Vec::with_capacity(n * d);
        let mut goals = Vec::new();
        let mut episodes = Vec::with_capacity(n);
        let mut reached = vec![None; n];
        for (i, env) in self.envs[..n].iter_mut().enumerate() {
            let (s, g) = env.reset(rng);
            if env.is_success(&s, &g) {
                reached[i] = Some(0);
            }
            states.extend_from_slice(&s);
            goals.extend_from_slice(&g);
            let mut states_ep = Vec::with_capacity((t_len + 1) * d);
            states_ep.extend_from_slice(&s);
            episodes.push(Episode {
                states: states_ep,
                actions: Vec::with_capacity(t_len),
                goal: g,
            });
        }
        for t in 0..t_len {
            if test && reached.iter().all(Option::is_some) {
                break;
            }
            let greedy = self.agent.as_dyn().greedy(&states, &goals)?;
            let rng = if test {
                &mut self.test_rng
            } else {
                &mut self.rng
            };
            for (i, env) in self.envs[..n].iter_mut().enumerate() {
                let a = if epsilon > 0.0 && rng.random_bool(epsilon) {
                    rng.random_range(0..n_actions)
                } else {
                    greedy[i]
                };
                let step = env.step(&Action::Discrete(a))?;
                if step.success && reached[i].is_none() {
                    reached[i] = Some(t + 1);
                }
                states[i * d..(i + 1) * d].copy_from_slice(&step.state);
                episodes[i].states.extend_from_slice(&step.state);
                episodes[i].actions.push(a as f32);
            }
            if !test {
                self.env_steps += n as u64;
            }
        }
        Ok((reached, episodes))
    }

    /// Greedy success rate and median time to goal over `test_episodes`.
    pub fn evaluate(&mut self) -> Result<(f64, f64)> {
        let n = self.config.test_episodes;
        let t_len = self.envs[0].episode_len();
        let (reached, _) = self.rollouts(n, 0.0, true)?;
        let success = reached.iter().filter(|r| r.is_some()).count() as f64 / n as f64;
        let median = median_time_to_goal(reached.iter().copied(), t_len);
        Ok((success, median))
    }

    /// One epoch: rollouts, storage, optimisation, evaluation.
    pub fn run_epoch(&mut self) -> Result<EpochRecord> {
        let (_, episodes) =
            self.rollouts(self.config.episodes_per_epoch, self.config.epsilon, false)?;
        for ep in &episodes {
            self.buffer.push(ep);
            self.agent.as_dyn_mut().observe(ep);
        }
        let (mut value, mut aimer) = (0.0, 0.0);
        for _ in 0..self.config.opt_steps_per_epoch {
            let losses = self
                .agent
                .as_dyn_mut()
                .train_step(&self.buffer, &mut self.rng)?;
            value += f64::from(losses.value);
            aimer += f64::from(losses.aimer);
            self.opt_steps += 1;
        }
        let k = self.config.opt_steps_per_epoch.max(1) as f64;
        let (success_rate, median_time_to_goal) = self.evaluate()?;
        self.epoch += 1;
        Ok(EpochRecord {
            epoch: self.epoch,
            env_steps: self.env_steps,
            opt_steps: self.opt_steps,
            success_rate,
            median_time_to_goal,
            value_loss: value / k,
            aimer_loss: aimer / k,
            wall_s: self.started.elapsed().as_secs_f64(),
        })
    }

    /// One optimisation step on the current buffer (for benchmarks).
    pub fn train_step(&mut self) -> Result<()> {
        self.agent
            .as_dyn_mut()
            .train_step(&self.buffer, &mut self.rng)?;
        Ok(())
    }

    /// Fills the buffer with `episodes` exploratory episodes, without
    /// training (for benchmarks).
    pub fn collect(&mut self, episodes: usize) -> Result<()> {
        let mut left = episodes;
        while left > 0 {
            let n = left.min(self.config.episodes_per_epoch);
            let (_, eps) = self.rollouts(n, 1.0, false)?;
            for ep in &eps {
                self.buffer.push(ep);
                self.agent.as_dyn_mut().observe(ep);
            }
            left -= n;
        }
        Ok(())
    }

    /// Writes `run/model/`: weights and optimiser state (safetensors) and
    /// `config.yaml` (this run's configuration and progress).
    pub fn save(&self, run: &Path) -> Result<()> {
        let dir = model_dir(run);
        let agent = self.agent.as_dyn();
        save_tensors(&dir.join("weights.safetensors"), &agent.weights()?)?;
        save_tensors(
            &dir.join("optimizer.safetensors"),
            &agent.optimizer_state()?,
        )?;
        let manifest = RunManifest {
            format: 1,
            config: self.config.clone(),
            epoch: self.epoch,
            env_steps: self.env_steps,
            opt_steps: self.opt_steps,
        };
        let yaml =
            serde_norway::to_string(&manifest).map_err(|e| CoreError::Config(e.to_string()))?;
        let text = format!(
            "# pqm run checkpoint: weights.safetensors (networks, normalisers), optimizer.safetensors (Adam moments)\n{yaml}"
        );
        write_atomic(&dir.join("config.yaml"), text.as_bytes())?;
        Ok(())
    }
}

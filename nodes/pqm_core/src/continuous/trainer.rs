//! The HER baselines' training loop for continuous control (ALGORITHM.md,
//! Fetch): an epoch is `cycles_per_epoch` cycles; a cycle runs
//! `episodes_per_cycle` episodes side by side (exploration: a uniform random
//! action with probability `random_eps`, else the policy plus gaussian noise
//! of std `noise_eps`, clipped to [-1, 1]), stores them, takes
//! `opt_steps_per_cycle` optimisation steps, then updates the target
//! networks. After each epoch, greedy test episodes measure the success rate
//! (goal reached at the episode's last step, as the HER baselines) and the
//! median time to goal (first step at which it is reached; never = `T`).
//!
//! Episodes during which the simulation became unstable are dropped (and
//! counted), never stored: the learner never sees such states.

use super::{ContinuousAgent, ContinuousPqm, ContinuousPqmConfig, Ddpg, DdpgConfig};
use crate::agent::{Algo, GoalTest};
use crate::checkpoint::{save_tensors, write_atomic};
use crate::curve::{median_time_to_goal, EpochRecord};
use crate::replay::{Episode, ReplayBuffer, ReplayShape};
use crate::{CoreError, Result};
use candle_core::Device;
use pqm_envs::{Action, ActionSpace, GoalEnv};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Everything that defines a continuous-control run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContinuousTrainConfig {
    /// Environment name (`fetch-reach`, `fetch-push`, ...).
    pub env: String,
    pub algo: Algo,
    pub seed: u64,
    pub epochs: usize,
    /// Cycles per epoch (HER baselines: 50).
    pub cycles_per_epoch: usize,
    /// Episodes per cycle, run side by side (one HER-baselines worker: 2).
    pub episodes_per_cycle: usize,
    /// Optimisation steps per cycle (40).
    pub opt_steps_per_cycle: usize,
    /// Greedy test episodes after each epoch.
    pub test_episodes: usize,
    /// Probability of a uniform random action (0.3).
    pub random_eps: f64,
    /// Std of the gaussian action noise (0.2).
    pub noise_eps: f64,
    /// Replay capacity in transitions (1e6).
    pub buffer_size: usize,
    /// HER relabelling ratio (4).
    pub replay_k: f64,
    /// Goal tolerance (Fetch: 0.05 m, Euclidean).
    pub goal_tolerance: f32,
    #[serde(default)]
    pub pqm: ContinuousPqmConfig,
    #[serde(default)]
    pub ddpg: DdpgConfig,
}

impl ContinuousTrainConfig {
    /// The HER baselines' Fetch set-up for one worker.
    pub fn fetch(env: &str, algo: Algo, seed: u64, epochs: usize) -> Self {
        Self {
            env: env.into(),
            algo,
            seed,
            epochs,
            cycles_per_epoch: 50,
            episodes_per_cycle: 2,
            opt_steps_per_cycle: 40,
            test_episodes: 10,
            random_eps: 0.3,
            noise_eps: 0.2,
            buffer_size: 1_000_000,
            replay_k: 4.0,
            goal_tolerance: 0.05,
            pqm: ContinuousPqmConfig::default(),
            ddpg: DdpgConfig::default(),
        }
    }

    /// Checks ranges; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: String, allowed: &str| {
            Err(CoreError::Config(format!(
                "`{field}` = {value} is out of range: allowed {allowed}"
            )))
        };
        for (field, v) in [
            ("random_eps", self.random_eps),
            ("noise_eps", self.noise_eps),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, v.to_string(), "0.0..=1.0");
            }
        }
        for (field, v) in [
            ("cycles_per_epoch", self.cycles_per_epoch),
            ("episodes_per_cycle", self.episodes_per_cycle),
            ("test_episodes", self.test_episodes),
        ] {
            if v == 0 {
                return bad(field, "0".into(), ">= 1");
            }
        }
        if self.algo == Algo::Dqn {
            return Err(CoreError::Config(
                "`algo` = dqn needs discrete actions; Fetch takes pqm or ddpg".into(),
            ));
        }
        Ok(())
    }
}

/// Builds one environment instance.
pub type EnvFactory = Box<dyn Fn() -> Result<Box<dyn GoalEnv>> + Send + Sync>;

/// One continuous-control run in progress.
pub struct ContinuousTrainer {
    config: ContinuousTrainConfig,
    envs: Vec<Box<dyn GoalEnv>>,
    agent: Box<dyn ContinuousAgent>,
    buffer: ReplayBuffer,
    rng: ChaCha8Rng,
    test_rng: ChaCha8Rng,
    action_dim: usize,
    epoch: usize,
    env_steps: u64,
    opt_steps: u64,
    dropped_episodes: u64,
    started: Instant,
}

impl ContinuousTrainer {
    /// A fresh run; `make_env` builds the environments.
    pub fn new(
        config: ContinuousTrainConfig,
        make_env: &EnvFactory,
        device: &Device,
    ) -> Result<Self> {
        config.validate()?;
        let envs = (0..config.episodes_per_cycle.max(config.test_episodes))
            .map(|_| make_env())
            .collect::<Result<Vec<_>>>()?;
        let probe = &envs[0];
        let ActionSpace::Continuous(action_dim) = probe.action_space() else {
            return Err(CoreError::Config(format!(
                "`{}` has discrete actions: use the bit-flip learners",
                config.env
            )));
        };
        let (d, t_len) = (probe.state_dim(), probe.episode_len());
        let indices = probe.task().indices.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let test_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x7e57_7e57_7e57_7e57);
        let goal_test = GoalTest {
            indices: indices.clone(),
            tolerance: config.goal_tolerance,
            euclidean: true,
        };
        let agent: Box<dyn ContinuousAgent> = match config.algo {
            Algo::Pqm => Box::new(ContinuousPqm::new(
                d,
                action_dim,
                indices.clone(),
                config.pqm.clone(),
                &mut rng,
                device,
            )?),
            Algo::Ddpg => Box::new(Ddpg::new(
                d,
                action_dim,
                goal_test,
                t_len,
                config.ddpg.clone(),
                &mut rng,
                device,
            )?),
            Algo::Dqn => unreachable!("refused by validate"),
        };
        let shape = ReplayShape {
            state_dim: d,
            action_dim,
            goal_dim: indices.len(),
            episode_len: t_len,
        };
        let buffer = ReplayBuffer::new(shape, config.buffer_size, config.replay_k, indices);
        Ok(Self {
            config,
            envs,
            agent,
            buffer,
            rng,
            test_rng,
            action_dim,
            epoch: 0,
            env_steps: 0,
            opt_steps: 0,
            dropped_episodes: 0,
            started: Instant::now(),
        })
    }

    /// The run's configuration.
    pub fn config(&self) -> &ContinuousTrainConfig {
        &self.config
    }

    /// The learner.
    pub fn agent(&self) -> &dyn ContinuousAgent {
        self.agent.as_ref()
    }

    /// Episodes dropped because the simulation became unstable.
    pub fn dropped_episodes(&self) -> u64 {
        self.dropped_episodes
    }

    /// Runs `n` episodes side by side. Returns per episode the first step
    /// the goal was reached, whether it was reached at the last step, and
    /// the episode (`None` when the simulation became unstable).
    #[allow(clippy::type_complexity)]
    fn rollouts(
        &mut self,
        n: usize,
        test: bool,
    ) -> Result<Vec<(Option<usize>, bool, Option<Episode>)>> {
        let t_len = self.envs[0].episode_len();
        let d = self.envs[0].state_dim();
        let da = self.action_dim;
        let (random_eps, noise_eps) = if test {
            (0.0, 0.0)
        } else {
            (self.config.random_eps, self.config.noise_eps)
        };
        let noise =
            rand_distr::Normal::new(0.0f32, noise_eps.max(1e-12) as f32).expect("valid std");
        let mut states = Vec::with_capacity(n * d);
        let mut goals = Vec::new();
        let mut out = Vec::with_capacity(n);
        for env in self.envs[..n].iter_mut() {
            let rng = if test {
                &mut self.test_rng
            } else {
                &mut self.rng
            };
            let (s, g) = env.reset(rng);
            let reached = env.is_success(&s, &g).then_some(0);
            states.extend_from_slice(&s);
            goals.extend_from_slice(&g);
            let mut ep_states = Vec::with_capacity((t_len + 1) * d);
            ep_states.extend_from_slice(&s);
            out.push((
                reached,
                false,
                Some(Episode {
                    states: ep_states,
                    actions: Vec::with_capacity(t_len * da),
                    goal: g,
                }),
            ));
        }
        for t in 0..t_len {
            let policy = self.agent.act(&states, &goals)?;
            for (i, env) in self.envs[..n].iter_mut().enumerate() {
                let rng = if test {
                    &mut self.test_rng
                } else {
                    &mut self.rng
                };
                let mut a: Vec<f32> = policy[i * da..(i + 1) * da].to_vec();
                if random_eps > 0.0 && rng.random_bool(random_eps) {
                    a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
                } else if noise_eps > 0.0 {
                    a.iter_mut()
                        .for_each(|x| *x = (*x + rng.sample(noise)).clamp(-1.0, 1.0));
                }
                let (reached, at_end, episode) = &mut out[i];
                if episode.is_none() {
                    continue;
                }
                let step = env.step(&Action::Continuous(a.clone()))?;
                if let Some(reason) = step.unstable {
                    tracing::warn!(env = %self.config.env, step = t, %reason, "episode dropped");
                    *episode = None;
                    continue;
                }
                if step.success && reached.is_none() {
                    *reached = Some(t + 1);
                }
                *at_end = step.success;
                states[i * d..(i + 1) * d].copy_from_slice(&step.state);
                if let Some(ep) = episode.as_mut() {
                    ep.states.extend_from_slice(&step.state);
                    ep.actions.extend_from_slice(&a);
                }
            }
            if !test {
                self.env_steps += n as u64;
            }
        }
        Ok(out)
    }

    /// Greedy success rate (at the last step) and median time to goal.
    pub fn evaluate(&mut self) -> Result<(f64, f64)> {
        let n = self.config.test_episodes;
        let t_len = self.envs[0].episode_len();
        let results = self.rollouts(n, true)?;
        let success = results.iter().filter(|r| r.1).count() as f64 / n as f64;
        let median = median_time_to_goal(results.iter().map(|r| r.0), t_len);
        Ok((success, median))
    }

    /// One epoch.
    pub fn run_epoch(&mut self) -> Result<EpochRecord> {
        let (mut value, mut aimer, mut k) = (0.0, 0.0, 0usize);
        for _ in 0..self.config.cycles_per_epoch {
            for (_, _, ep) in self.rollouts(self.config.episodes_per_cycle, false)? {
                match ep {
                    Some(ep) => {
                        self.buffer.push(&ep);
                        self.agent.observe(&ep);
                    }
                    None => self.dropped_episodes += 1,
                }
            }
            if self.buffer.episodes() == 0 {
                continue;
            }
            for _ in 0..self.config.opt_steps_per_cycle {
                let l = self.agent.train_step(&self.buffer, &mut self.rng)?;
                value += f64::from(l.value);
                aimer += f64::from(l.aimer);
                k += 1;
                self.opt_steps += 1;
            }
            self.agent.update_targets()?;
        }
        let (success_rate, median_time_to_goal) = self.evaluate()?;
        self.epoch += 1;
        let k = k.max(1) as f64;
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

    /// Writes `run/model/weights.safetensors` and `run/model/config.yaml`.
    pub fn save(&self, run: &Path) -> Result<()> {
        let dir = run.join("model");
        save_tensors(&dir.join("weights.safetensors"), &self.agent.weights()?)?;
        let yaml =
            serde_norway::to_string(&self.config).map_err(|e| CoreError::Config(e.to_string()))?;
        let text = format!(
            "# pqm continuous-control run: epoch {}, env steps {}, optimisation steps {}, dropped episodes {}\n{yaml}",
            self.epoch, self.env_steps, self.opt_steps, self.dropped_episodes
        );
        write_atomic(&dir.join("config.yaml"), text.as_bytes())?;
        Ok(())
    }
}

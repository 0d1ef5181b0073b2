//! DDPG + HER with the HER baselines' settings (Plappert et al. 2018):
//! actor `pi(s, g)` (tanh) and critic `Q(s, g, a)`, 3 x 256 ReLU layers,
//! reward 0 when `s_{t+1}` reaches `g` else -1, target
//! `r + gamma Q~(s_{t+1}, g, pi~(s_{t+1}, g))` with `gamma = 1 - 1/T`,
//! clipped to `[-1/(1-gamma), 0]` and set to 0 once the goal is reached (the
//! PQM paper's extra term); actor loss `-Q(s, g, pi(s, g)) + action_l2 *
//! mean(pi^2)`; polyak 0.95 after every cycle.

use super::{action_rows, ContinuousAgent, Mlps};
use crate::agent::{no_task, Agent, GoalTest, StepLosses};
use crate::checkpoint::{input_normalizer_tensors, load_input_normalizers, LoadError, TensorMap};
use crate::discrete::{cat_rows, matrix};
use crate::mlp::{load_all, named_all, Mlp};
use crate::normalizer::{observe_episode, Normalizer};
use crate::optim::{Adam, AdamConfig};
use crate::replay::{Episode, GoalBatch, ReplayBuffer};
use crate::Result;
use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Hyper-parameters of DDPG + HER.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpgConfig {
    /// Hidden layers of actor and critic (HER baselines: 3 x 256).
    pub hidden: Vec<usize>,
    /// Weight of the action penalty in the actor loss (1.0).
    pub action_l2: f32,
    /// Polyak decay of the target networks (0.95).
    pub polyak: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Adam settings for both networks (lr 1e-3).
    pub adam: AdamConfig,
}

impl Default for DdpgConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256],
            action_l2: 1.0,
            polyak: 0.95,
            batch_size: 256,
            adam: AdamConfig::default(),
        }
    }
}

/// DDPG + HER agent.
pub struct Ddpg {
    state_dim: usize,
    action_dim: usize,
    goal_test: GoalTest,
    gamma: f32,
    device: Device,
    config: DdpgConfig,
    actor: Mlp,
    critic: Mlp,
    actor_target: Mlp,
    critic_target: Mlp,
    actor_opt: Adam,
    critic_opt: Adam,
    state_norm: Normalizer,
    goal_norm: Normalizer,
    batch: GoalBatch,
}

impl Ddpg {
    /// A fresh agent; `episode_len` sets `gamma = 1 - 1/T`.
    pub fn new(
        state_dim: usize,
        action_dim: usize,
        goal_test: GoalTest,
        episode_len: usize,
        config: DdpgConfig,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Self> {
        let dg = goal_test.indices.len();
        let actor = Mlp::new(
            &Mlps::sizes(state_dim + dg, &config.hidden, action_dim),
            rng,
            device,
        )?;
        let critic = Mlp::new(
            &Mlps::sizes(state_dim + dg + action_dim, &config.hidden, 1),
            rng,
            device,
        )?;
        Ok(Self {
            state_dim,
            action_dim,
            gamma: 1.0 - 1.0 / episode_len as f32,
            device: device.clone(),
            actor_target: actor.deep_copy()?,
            critic_target: critic.deep_copy()?,
            actor_opt: Adam::new(actor.vars(), config.adam)?,
            critic_opt: Adam::new(critic.vars(), config.adam)?,
            actor,
            critic,
            state_norm: Normalizer::new(state_dim),
            goal_norm: Normalizer::new(dg),
            goal_test,
            config,
            batch: GoalBatch::default(),
        })
    }

    fn inputs(&self, states: &[f32], goals: &[f32]) -> Result<Tensor> {
        let dg = self.goal_test.indices.len();
        let x = cat_rows(
            &self.state_norm.normalize(states),
            self.state_dim,
            &self.goal_norm.normalize(goals),
            dg,
        );
        Ok(matrix(&x, self.state_dim + dg, &self.device)?)
    }
}

impl Ddpg {
    /// Every network with its checkpoint prefix: what `weights` saves and
    /// `load_weights` restores.
    fn nets(&self) -> [(&Mlp, &'static str); 4] {
        [
            (&self.actor, "actor"),
            (&self.critic, "critic"),
            (&self.actor_target, "actor_target"),
            (&self.critic_target, "critic_target"),
        ]
    }
}

impl Ddpg {
    /// The deterministic policy for rows of states and goals, flat.
    pub fn policy(&self, states: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        let x = self.inputs(states, goals)?;
        Ok(self.actor.forward(&x)?.tanh()?.flatten_all()?.to_vec1()?)
    }

    /// One optimisation step of critic and actor (targets: [`Self::update_targets`]).
    pub fn optimise(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<StepLosses> {
        let b = self.config.batch_size;
        let (d, dg) = (self.state_dim, self.goal_test.indices.len());
        buffer.sample_goal(b, rng, &mut self.batch);
        let gb = &self.batch;
        let x = self.inputs(&gb.states, &gb.goals)?;
        let x_next = self.inputs(&gb.next_states, &gb.goals)?;
        // Target.
        let a_next = self.actor_target.forward_frozen(&x_next)?.tanh()?;
        let q_next: Vec<f32> = self
            .critic_target
            .forward_frozen(&Tensor::cat(&[&x_next, &a_next], 1)?)?
            .flatten_all()?
            .to_vec1()?;
        let clip = -1.0 / (1.0 - self.gamma);
        let y: Vec<f32> = (0..b)
            .map(|i| {
                let reached = self.goal_test.reached(
                    &gb.next_states[i * d..(i + 1) * d],
                    &gb.goals[i * dg..(i + 1) * dg],
                );
                if reached {
                    0.0
                } else {
                    (-1.0 + self.gamma * q_next[i]).clamp(clip, 0.0)
                }
            })
            .collect();
        let y = Tensor::from_vec(y, (b, 1), &self.device)?;
        let a = matrix(&gb.actions, self.action_dim, &self.device)?;
        let q = self.critic.forward(&Tensor::cat(&[&x, &a], 1)?)?;
        let critic_loss = (q - y)?.sqr()?.mean_all()?;
        self.critic_opt.backward_step(&critic_loss)?;
        // Actor through the frozen critic.
        let pi = self.actor.forward(&x)?.tanh()?;
        let q_pi = self.critic.forward_frozen(&Tensor::cat(&[&x, &pi], 1)?)?;
        let actor_loss = (q_pi.mean_all()?.neg()?
            + (pi.sqr()?.mean_all()? * f64::from(self.config.action_l2))?)?;
        self.actor_opt.backward_step(&actor_loss)?;
        Ok(StepLosses {
            value: critic_loss.to_scalar()?,
            aimer: 0.0,
            actor: actor_loss.to_scalar()?,
        })
    }

    /// Polyak update of both target networks.
    pub fn update_targets(&mut self) -> Result<()> {
        self.actor_target
            .polyak_from(&self.actor, self.config.polyak)?;
        self.critic_target
            .polyak_from(&self.critic, self.config.polyak)?;
        Ok(())
    }
}

impl Agent for Ddpg {
    type Action = Vec<f32>;

    fn act(&self, task: usize, states: &[f32], goals: &[f32]) -> Result<Vec<Vec<f32>>> {
        match task {
            0 => Ok(action_rows(&self.policy(states, goals)?, self.action_dim)),
            _ => Err(no_task(task)),
        }
    }

    fn observe(&mut self, task: usize, episode: &Episode) -> Result<()> {
        if task != 0 {
            return Err(no_task(task));
        }
        observe_episode(
            &mut self.state_norm,
            &mut self.goal_norm,
            episode,
            &self.goal_test.indices,
        );
        Ok(())
    }

    fn train_step(
        &mut self,
        task: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        match task {
            0 => self.optimise(buffer, rng),
            _ => Err(no_task(task)),
        }
    }

    /// Both targets follow once per cycle.
    fn end_cycle(&mut self) -> Result<()> {
        self.update_targets()
    }

    fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = named_all(&self.nets());
        out.extend(input_normalizer_tensors(&self.state_norm, &self.goal_norm)?);
        Ok(out)
    }

    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.critic_opt.named_tensors("critic_opt")?;
        out.extend(self.actor_opt.named_tensors("actor_opt")?);
        Ok(out)
    }

    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.critic_opt.load_named(map, "critic_opt")?;
        self.actor_opt.load_named(map, "actor_opt")
    }

    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let (mut state_norm, mut goal_norm) = (self.state_norm.clone(), self.goal_norm.clone());
        load_input_normalizers(map, &mut state_norm, &mut goal_norm)?;
        load_all(map, &self.nets())?;
        (self.state_norm, self.goal_norm) = (state_norm, goal_norm);
        Ok(())
    }
}

/// DDPG has neither aimer nor quasi-metric: the defaults say so.
impl ContinuousAgent for Ddpg {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::ReplayShape;
    use rand::SeedableRng;

    /// Critic with no hidden layer, weights 0 and bias -3: Q~ = -3 everywhere.
    #[test]
    fn critic_targets_are_clipped_and_zero_at_the_goal() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let test = GoalTest {
            indices: vec![0],
            tolerance: 0.05,
            euclidean: true,
        };
        let config = DdpgConfig {
            hidden: vec![],
            batch_size: 128,
            ..DdpgConfig::default()
        };
        // T = 2 -> gamma = 0.5, clip at -2.
        let mut agent = Ddpg::new(1, 1, test, 2, config, &mut rng, &Device::Cpu).unwrap();
        for net in [&agent.critic, &agent.critic_target] {
            let v = net.vars();
            v[0].set(&Tensor::zeros((3, 1), candle_core::DType::F32, &Device::Cpu).unwrap())
                .unwrap();
            v[1].set(&Tensor::new(&[-3.0f32], &Device::Cpu).unwrap())
                .unwrap();
        }
        let shape = ReplayShape {
            state_dim: 1,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 2,
        };
        let mut buffer = ReplayBuffer::new(shape, 100, 4.0, vec![0]);
        // states 0, 1, 2; goal 5 (never reached by the episode itself).
        buffer.push(&Episode {
            states: vec![0.0, 1.0, 2.0],
            actions: vec![0.5, -0.5],
            goal: vec![5.0],
        });
        let mut probe = rng.clone();
        let mut gb = GoalBatch::default();
        buffer.sample_goal(128, &mut probe, &mut gb);
        // Q = -3 for every sample. Reached (g == s_{t+1}): y = 0 -> error 9.
        // Otherwise y = clamp(-1 + 0.5 * -3, -2, 0) = -2 -> error 1.
        let expected: f32 = (0..128)
            .map(|i| {
                if (gb.next_states[i] - gb.goals[i]).abs() < 0.05 {
                    9.0
                } else {
                    1.0
                }
            })
            .sum::<f32>()
            / 128.0;
        let losses = agent.optimise(&buffer, &mut rng).unwrap();
        assert!(
            (losses.value - expected).abs() < 1e-5,
            "{} vs {expected}",
            losses.value
        );
    }

    #[test]
    fn targets_move_only_by_polyak_in_update_targets() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let test = GoalTest {
            indices: vec![0],
            tolerance: 0.05,
            euclidean: true,
        };
        let config = DdpgConfig {
            hidden: vec![8],
            batch_size: 16,
            ..DdpgConfig::default()
        };
        let mut agent = Ddpg::new(2, 1, test, 4, config, &mut rng, &Device::Cpu).unwrap();
        let shape = ReplayShape {
            state_dim: 2,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 4,
        };
        let mut buffer = ReplayBuffer::new(shape, 100, 4.0, vec![0]);
        buffer.push(&Episode {
            states: (0..10).map(|i| i as f32 * 0.1).collect(),
            actions: vec![0.1, 0.2, 0.3, 0.4],
            goal: vec![0.9],
        });
        let before = agent.critic_target.snapshot();
        let critic_before = agent.critic.snapshot();
        agent.optimise(&buffer, &mut rng).unwrap();
        assert_eq!(
            before,
            agent.critic_target.snapshot(),
            "targets move only in update_targets"
        );
        let online = agent.critic.snapshot();
        assert_ne!(critic_before, online, "the critic step moved the critic");
        agent.update_targets().unwrap();
        for ((b, a), o) in before
            .iter()
            .flatten()
            .zip(agent.critic_target.snapshot().iter().flatten())
            .zip(online.iter().flatten())
        {
            assert!((a - (0.95 * b + 0.05 * o)).abs() < 1e-6);
        }
    }
}

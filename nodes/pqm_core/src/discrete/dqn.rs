//! DQN + HER, the bit-flip baseline of the HER paper: `Q(s, g) in R^n`,
//! reward `0` when `s_{t+1}` reaches `g` and `-1` otherwise, target
//! `r + gamma * max_a Q~(s_{t+1}, g, a)` set to 0 once the goal is reached
//! (the paper's extra term) and clipped to `[-1 / (1 - gamma), 0]`.

use super::{action_index, arg_best, cat_rows, matrix};
use crate::agent::{GoalTest, StepLosses};
use crate::checkpoint::{input_normalizer_tensors, load_input_normalizers, LoadError, TensorMap};
use crate::mlp::{load_all, named_all, Mlp};
use crate::normalizer::{observe_episode, Normalizer};
use crate::optim::{Adam, AdamConfig};
use crate::replay::{Episode, GoalBatch, ReplayBuffer};
use crate::Result;
use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Hyper-parameters of DQN + HER.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    /// Hidden layer sizes of Q (HER paper: one layer of 256).
    pub hidden: Vec<usize>,
    /// Discount factor (HER baselines: 0.98).
    pub gamma: f64,
    /// Polyak decay of the target network (0.95).
    pub polyak: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Adam settings (lr 1e-3).
    pub adam: AdamConfig,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256],
            gamma: 0.98,
            polyak: 0.95,
            batch_size: 256,
            adam: AdamConfig::default(),
        }
    }
}

/// DQN + HER: Q network, its target, optimiser and normalisers.
pub struct Dqn {
    state_dim: usize,
    goal_test: GoalTest,
    device: Device,
    config: DqnConfig,
    q: Mlp,
    q_target: Mlp,
    opt: Adam,
    state_norm: Normalizer,
    goal_norm: Normalizer,
    batch: GoalBatch,
}

impl Dqn {
    /// A fresh agent; `goal_test` says when a state reaches a goal.
    pub fn new(
        state_dim: usize,
        n_actions: usize,
        goal_test: GoalTest,
        config: DqnConfig,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Self> {
        let goal_dim = goal_test.indices.len();
        let mut sizes = vec![state_dim + goal_dim];
        sizes.extend_from_slice(&config.hidden);
        sizes.push(n_actions);
        let q = Mlp::new(&sizes, rng, device)?;
        let q_target = q.deep_copy()?;
        let opt = Adam::new(q.vars(), config.adam)?;
        Ok(Self {
            state_dim,
            goal_test,
            device: device.clone(),
            config,
            q,
            q_target,
            opt,
            state_norm: Normalizer::new(state_dim),
            goal_norm: Normalizer::new(goal_dim),
            batch: GoalBatch::default(),
        })
    }

    fn rows(&self, states: &[f32], goals: &[f32]) -> Result<Tensor> {
        let dg = self.goal_test.indices.len();
        let x = cat_rows(
            &self.state_norm.normalize(states),
            self.state_dim,
            &self.goal_norm.normalize(goals),
            dg,
        );
        Ok(matrix(&x, self.state_dim + dg, &self.device)?)
    }

    /// `Q(s, g, .)` for rows of states and goals.
    pub fn q_values(&self, states: &[f32], goals: &[f32]) -> Result<Tensor> {
        Ok(self.q.forward(&self.rows(states, goals)?)?.detach())
    }
}

impl Dqn {
    /// Every network with its checkpoint prefix: what `weights` saves and
    /// `load_weights` restores.
    fn nets(&self) -> [(&Mlp, &'static str); 2] {
        [(&self.q, "q"), (&self.q_target, "q_target")]
    }
}

impl Dqn {
    /// Greedy actions for rows of states and goals.
    pub fn greedy(&self, states: &[f32], goals: &[f32]) -> Result<Vec<usize>> {
        Ok(arg_best(&self.q_values(states, goals)?, false)?)
    }

    /// Updates the input normalisers with a finished episode.
    pub fn observe_episode(&mut self, episode: &Episode) {
        observe_episode(
            &mut self.state_norm,
            &mut self.goal_norm,
            episode,
            &self.goal_test.indices,
        );
    }

    /// One optimisation step, the target network's Polyak update included.
    pub fn optimise(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<StepLosses> {
        let b = self.config.batch_size;
        let (d, dg) = (self.state_dim, self.goal_test.indices.len());
        buffer.sample_goal(b, rng, &mut self.batch);
        let gb = &self.batch;
        let next_q: Vec<f32> = self
            .q_target
            .forward_frozen(&self.rows(&gb.next_states, &gb.goals)?)?
            .max(1)?
            .to_vec1()?;
        let gamma = self.config.gamma as f32;
        let clip = -1.0 / (1.0 - gamma);
        let y: Vec<f32> = (0..b)
            .map(|i| {
                let reached = self.goal_test.reached(
                    &gb.next_states[i * d..(i + 1) * d],
                    &gb.goals[i * dg..(i + 1) * dg],
                );
                if reached {
                    0.0
                } else {
                    (-1.0 + gamma * next_q[i]).clamp(clip, 0.0)
                }
            })
            .collect();
        let y = Tensor::from_vec(y, (b, 1), &self.device)?;
        let a = action_index(&gb.actions, &self.device)?;
        let q = self
            .q
            .forward(&self.rows(&gb.states, &gb.goals)?)?
            .gather(&a, 1)?;
        let loss = (q - y)?.sqr()?.mean_all()?;
        self.opt.backward_step(&loss)?;
        self.q_target.polyak_from(&self.q, self.config.polyak)?;
        Ok(StepLosses {
            value: loss.to_scalar::<f32>()?,
            ..StepLosses::default()
        })
    }

    /// Transfer: refused, DQN has no task-agnostic part.
    pub fn load_transfer(&mut self, _map: &TensorMap) -> std::result::Result<(), LoadError> {
        Err(LoadError::Refused("DQN has no task-agnostic part to transfer: its Q(s, g) is specific to one task's goals; use --algo pqm".into()))
    }

    /// Every network and normaliser, as named tensors.
    pub fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = named_all(&self.nets());
        out.extend(input_normalizer_tensors(&self.state_norm, &self.goal_norm)?);
        Ok(out)
    }

    /// Optimiser state, as named tensors.
    pub fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        Ok(self.opt.named_tensors("q_opt")?)
    }

    /// Restores what [`Self::weights`] saved; nothing changes on error.
    pub fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let (mut state_norm, mut goal_norm) = (self.state_norm.clone(), self.goal_norm.clone());
        load_input_normalizers(map, &mut state_norm, &mut goal_norm)?;
        load_all(map, &self.nets())?;
        (self.state_norm, self.goal_norm) = (state_norm, goal_norm);
        Ok(())
    }

    /// Restores what [`Self::optimizer_state`] saved.
    pub fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.opt.load_named(map, "q_opt")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn targets_are_zero_at_the_goal_and_bootstrapped_elsewhere() {
        // Q with no hidden layer and all weights zero, bias (-2, -4): Q~ = max = -2.
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let test = GoalTest {
            indices: vec![0],
            tolerance: 0.5,
            euclidean: false,
        };
        let config = DqnConfig {
            hidden: vec![],
            batch_size: 64,
            gamma: 0.5,
            ..DqnConfig::default()
        };
        let mut dqn = Dqn::new(1, 2, test, config, &mut rng, &Device::Cpu).unwrap();
        for m in [&dqn.q, &dqn.q_target] {
            let v = m.vars();
            v[0].set(&Tensor::zeros((2, 2), candle_core::DType::F32, &Device::Cpu).unwrap())
                .unwrap();
            v[1].set(&Tensor::new(&[-2.0f32, -4.0], &Device::Cpu).unwrap())
                .unwrap();
        }
        let shape = crate::replay::ReplayShape {
            state_dim: 1,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 1,
        };
        let mut buffer = ReplayBuffer::new(shape, 10, 4.0, vec![0]);
        buffer.push(&Episode {
            states: vec![0.0, 1.0],
            actions: vec![0.0],
            goal: vec![0.0],
        });
        let mut probe = rng.clone();
        let mut gb = GoalBatch::default();
        buffer.sample_goal(64, &mut probe, &mut gb);
        // s1 = 1 reaches g = 1 (future) -> y = 0, Q(a=0) = -2 -> error 4;
        // g = 0 (episode goal) -> y = -1 + 0.5 * -2 = -2 -> error 0.
        let hits = gb.goals.iter().filter(|&&g| g == 1.0).count() as f32;
        let expected = 4.0 * hits / 64.0;
        let loss = dqn.optimise(&buffer, &mut rng).unwrap().value;
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
        assert!(hits > 0.0 && hits < 64.0);
    }

    #[test]
    fn greedy_is_argmax_and_transfer_is_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let test = GoalTest {
            indices: vec![0],
            tolerance: 0.5,
            euclidean: false,
        };
        let config = DqnConfig {
            hidden: vec![],
            ..DqnConfig::default()
        };
        let mut dqn = Dqn::new(1, 3, test, config, &mut rng, &Device::Cpu).unwrap();
        let v = dqn.q.vars();
        v[0].set(&Tensor::zeros((2, 3), candle_core::DType::F32, &Device::Cpu).unwrap())
            .unwrap();
        v[1].set(&Tensor::new(&[-2.0f32, -1.0, -3.0], &Device::Cpu).unwrap())
            .unwrap();
        assert_eq!(dqn.greedy(&[0.0, 1.0], &[1.0, 1.0]).unwrap(), vec![1, 1]);
        assert!(dqn
            .load_transfer(&TensorMap::new())
            .unwrap_err()
            .to_string()
            .contains("use --algo pqm"));
    }
}

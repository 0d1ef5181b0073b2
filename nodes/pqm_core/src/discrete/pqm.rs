//! The planning quasi-metric for discrete actions (paper section 3.1):
//! `f(s, s', .) = phi(s, s') in R^n`, the explicit argmin actor, and an
//! aimer `h(s, g) = sigmoid(MLP(s, g))`.
//!
//! - metric loss (equation 3): `(f(s_t, s_{t+1}, a_t) - 1)^2 +
//!   (f(s_t, s', a_t) - (1 + min_a f~(s_{t+1}, s', a)))^2`, where the
//!   remaining distance is 0 when `s_{t+1} = s'` exactly (ALGORITHM.md);
//! - aimer loss: `min_a f(s, h, a) + lambda1 * ||h_task - g||_2`, with the
//!   metric frozen (no gradient is computed for its weights);
//! - target network by polyak averaging after every optimisation step.

use super::{action_index, arg_best, cat_rows, matrix};
use crate::agent::StepLosses;
use crate::checkpoint::{
    input_normalizer_tensors, load_input_normalizers, load_normalizer, LoadError, TensorMap,
};
use crate::mlp::{load_all, named_all, Mlp};
use crate::normalizer::{observe_episode, Normalizer};
use crate::optim::{Adam, AdamConfig};
use crate::replay::{Episode, GoalBatch, MetricBatch, OtherTargets, ReplayBuffer};
use crate::Result;
use candle_core::{Device, Tensor};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Hyper-parameters of the discrete PQM.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PqmConfig {
    /// Hidden layer sizes of phi (paper: one layer of 256).
    pub metric_hidden: Vec<usize>,
    /// Hidden layer sizes of the aimer (paper: one layer of 256).
    pub aimer_hidden: Vec<usize>,
    /// Weight of the goal distance in the aimer loss (paper: 100).
    pub lambda1: f32,
    /// Polyak decay of the target metric (paper: 0.95).
    pub polyak: f64,
    /// Minibatch size (paper: 256).
    pub batch_size: usize,
    /// Adam settings (lr 1e-3).
    pub adam: AdamConfig,
}

impl Default for PqmConfig {
    fn default() -> Self {
        Self {
            metric_hidden: vec![256],
            aimer_hidden: vec![256],
            lambda1: 100.0,
            polyak: 0.95,
            batch_size: 256,
            adam: AdamConfig::default(),
        }
    }
}

/// Discrete PQM: metric, target metric, aimer, their optimisers and the
/// state/goal normalisers.
pub struct DiscretePqm {
    n_actions: usize,
    state_dim: usize,
    goal_indices: Vec<usize>,
    device: Device,
    config: PqmConfig,
    metric: Mlp,
    metric_target: Mlp,
    aimer: Mlp,
    metric_opt: Adam,
    aimer_opt: Adam,
    state_norm: Normalizer,
    goal_norm: Normalizer,
    metric_batch: MetricBatch,
    goal_batch: GoalBatch,
}

impl DiscretePqm {
    /// A fresh agent for states of `state_dim` coordinates, `n_actions`
    /// actions and goals on `goal_indices`.
    pub fn new(
        state_dim: usize,
        n_actions: usize,
        goal_indices: Vec<usize>,
        config: PqmConfig,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Self> {
        let goal_dim = goal_indices.len();
        let sizes = |input: usize, hidden: &[usize], output: usize| {
            let mut s = vec![input];
            s.extend_from_slice(hidden);
            s.push(output);
            s
        };
        let metric = Mlp::new(
            &sizes(2 * state_dim, &config.metric_hidden, n_actions),
            rng,
            device,
        )?;
        let metric_target = metric.deep_copy()?;
        let aimer = Mlp::new(
            &sizes(state_dim + goal_dim, &config.aimer_hidden, state_dim),
            rng,
            device,
        )?;
        let metric_opt = Adam::new(metric.vars(), config.adam)?;
        let aimer_opt = Adam::new(aimer.vars(), config.adam)?;
        Ok(Self {
            n_actions,
            state_dim,
            goal_indices,
            device: device.clone(),
            config,
            metric,
            metric_target,
            aimer,
            metric_opt,
            aimer_opt,
            state_norm: Normalizer::new(state_dim),
            goal_norm: Normalizer::new(goal_dim),
            metric_batch: MetricBatch::default(),
            goal_batch: GoalBatch::default(),
        })
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// Normalised `[s | s']` rows.
    fn pair_rows(&self, states: &[f32], targets: &[f32]) -> Vec<f32> {
        let d = self.state_dim;
        cat_rows(
            &self.state_norm.normalize(states),
            d,
            &self.state_norm.normalize(targets),
            d,
        )
    }

    /// Normalised `[s | g]` rows for the aimer.
    fn aimer_rows(&self, states: &[f32], goals: &[f32]) -> Vec<f32> {
        cat_rows(
            &self.state_norm.normalize(states),
            self.state_dim,
            &self.goal_norm.normalize(goals),
            self.goal_indices.len(),
        )
    }

    /// `phi(s, s')` for rows of state pairs: `(n, n_actions)` values.
    pub fn metric_values(&self, states: &[f32], targets: &[f32]) -> Result<Tensor> {
        let x = matrix(
            &self.pair_rows(states, targets),
            2 * self.state_dim,
            &self.device,
        )?;
        Ok(self.metric.forward(&x)?.detach())
    }

    /// `min_a f(s, s', a)`: the estimated number of steps from each `s` to
    /// its `s'`.
    pub fn estimate(&self, states: &[f32], targets: &[f32]) -> Result<Vec<f32>> {
        Ok(self.metric_values(states, targets)?.min(1)?.to_vec1()?)
    }

    /// The aimer's target states `h(s, g)`, flat (`n * state_dim`).
    pub fn aim(&self, states: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        let x = matrix(
            &self.aimer_rows(states, goals),
            self.state_dim + self.goal_indices.len(),
            &self.device,
        )?;
        Ok(sigmoid(&self.aimer.forward(&x)?)?
            .flatten_all()?
            .to_vec1()?)
    }

    /// Greedy actions towards explicit target states: `argmin_a f(s, s', a)`.
    pub fn act_towards(&self, states: &[f32], targets: &[f32]) -> Result<Vec<usize>> {
        Ok(arg_best(&self.metric_values(states, targets)?, true)?)
    }

    fn metric_step(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<f32> {
        let b = self.config.batch_size;
        let d = self.state_dim;
        buffer.sample_metric(b, OtherTargets::Random, rng, &mut self.metric_batch);
        let mb = &self.metric_batch;
        let s = self.state_norm.normalize(&mb.states);
        let next = self.state_norm.normalize(&mb.next_states);
        let target = self.state_norm.normalize(&mb.targets);
        // Rows 0..b: (s_t, s_{t+1}); rows b..2b: (s_t, s').
        let mut x = cat_rows(&s, d, &next, d);
        x.extend(cat_rows(&s, d, &target, d));
        let x = matrix(&x, 2 * d, &self.device)?;
        let x_next = matrix(&cat_rows(&next, d, &target, d), 2 * d, &self.device)?;
        let remaining: Vec<f32> = self
            .metric_target
            .forward_frozen(&x_next)?
            .min(1)?
            .to_vec1()?;
        let mut y = vec![1.0f32; 2 * b];
        for i in 0..b {
            y[b + i] = 1.0 + (1.0 - mb.target_is_next[i]) * remaining[i];
        }
        let y = Tensor::from_vec(y, (2 * b, 1), &self.device)?;
        let mut actions = mb.actions.clone();
        actions.extend_from_slice(&mb.actions);
        let a = action_index(&actions, &self.device)?;
        let f = self.metric.forward(&x)?.gather(&a, 1)?;
        // Sum of the two terms' batch means = 2 * mean over the 2b rows.
        let loss = ((f - y)?.sqr()?.mean_all()? * 2.0)?;
        self.metric_opt.backward_step(&loss)?;
        Ok(loss.to_scalar::<f32>()?)
    }

    fn aimer_step(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<f32> {
        let b = self.config.batch_size;
        let d = self.state_dim;
        let dg = self.goal_indices.len();
        buffer.sample_goal(b, rng, &mut self.goal_batch);
        let gb = &self.goal_batch;
        let xa = matrix(
            &self.aimer_rows(&gb.states, &gb.goals),
            d + dg,
            &self.device,
        )?;
        let h = sigmoid(&self.aimer.forward(&xa)?)?;
        let mean = Tensor::from_slice(self.state_norm.mean(), (1, d), &self.device)?;
        let std = Tensor::from_slice(self.state_norm.std(), (1, d), &self.device)?;
        let clip = self.state_norm.clip_range;
        let h_norm = h
            .broadcast_sub(&mean)?
            .broadcast_div(&std)?
            .clamp(-clip, clip)?;
        let s_norm = matrix(&self.state_norm.normalize(&gb.states), d, &self.device)?;
        let xm = Tensor::cat(&[&s_norm, &h_norm], 1)?;
        let f_min = self.metric.forward_frozen(&xm)?.min(1)?;
        let idx = Tensor::from_vec(
            self.goal_indices
                .iter()
                .map(|&i| i as u32)
                .collect::<Vec<_>>(),
            dg,
            &self.device,
        )?;
        let g = matrix(&gb.goals, dg, &self.device)?;
        let dist = ((h.index_select(&idx, 1)? - g)?.sqr()?.sum(1)? + 1e-8)?.sqrt()?;
        let loss = (f_min.mean_all()? + (dist.mean_all()? * f64::from(self.config.lambda1))?)?;
        self.aimer_opt.backward_step(&loss)?;
        Ok(loss.to_scalar::<f32>()?)
    }
}

/// `1 / (1 + exp(-x))`, differentiable.
pub(crate) fn sigmoid(x: &Tensor) -> candle_core::Result<Tensor> {
    (x.neg()?.exp()? + 1.0)?.recip()
}

impl DiscretePqm {
    /// Every network with its checkpoint prefix: what `weights` saves and
    /// `load_weights` restores.
    fn nets(&self) -> [(&Mlp, &'static str); 3] {
        [
            (&self.metric, "metric"),
            (&self.metric_target, "metric_target"),
            (&self.aimer, "aimer"),
        ]
    }
}

impl DiscretePqm {
    /// Greedy actions for rows of states and goals.
    pub fn greedy(&self, states: &[f32], goals: &[f32]) -> Result<Vec<usize>> {
        let targets = self.aim(states, goals)?;
        self.act_towards(states, &targets)
    }

    /// Updates the input normalisers with a finished episode.
    pub fn observe_episode(&mut self, episode: &Episode) {
        observe_episode(
            &mut self.state_norm,
            &mut self.goal_norm,
            episode,
            &self.goal_indices,
        );
    }

    /// One optimisation step, the target network's Polyak update included.
    pub fn optimise(&mut self, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<StepLosses> {
        let value = self.metric_step(buffer, rng)?;
        let aimer = self.aimer_step(buffer, rng)?;
        self.metric_target
            .polyak_from(&self.metric, self.config.polyak)?;
        Ok(StepLosses {
            value,
            aimer,
            actor: 0.0,
        })
    }

    /// Takes the task-agnostic parts (metric, its target, the state
    /// normaliser) from another run's weights; the aimer stays fresh.
    pub fn load_transfer(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let mut state_norm = self.state_norm.clone();
        load_normalizer(map, "state_norm", &mut state_norm)?;
        load_all(
            map,
            &[
                (&self.metric, "metric"),
                (&self.metric_target, "metric_target"),
            ],
        )?;
        self.state_norm = state_norm;
        Ok(())
    }

    /// Every network and normaliser, as named tensors.
    pub fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = named_all(&self.nets());
        out.extend(input_normalizer_tensors(&self.state_norm, &self.goal_norm)?);
        Ok(out)
    }

    /// Optimiser state, as named tensors.
    pub fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.metric_opt.named_tensors("metric_opt")?;
        out.extend(self.aimer_opt.named_tensors("aimer_opt")?);
        Ok(out)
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
        self.metric_opt.load_named(map, "metric_opt")?;
        self.aimer_opt.load_named(map, "aimer_opt")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn set_all(mlp: &Mlp, values: &[&[f32]]) {
        for (v, data) in mlp.vars().iter().zip(values) {
            v.set(&Tensor::from_slice(data, v.dims(), v.device()).unwrap())
                .unwrap();
        }
    }

    /// A 1-bit world: phi(s, s') = w . [s, s'] + b with hand-set weights.
    fn tiny(batch: usize) -> DiscretePqm {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let config = PqmConfig {
            metric_hidden: vec![],
            aimer_hidden: vec![],
            batch_size: batch,
            ..PqmConfig::default()
        };
        DiscretePqm::new(1, 2, vec![0], config, &mut rng, &Device::Cpu).unwrap()
    }

    #[test]
    fn argmin_actor_picks_the_smallest_estimate() {
        let agent = tiny(1);
        // Normaliser is the identity (mean 0, std 1) before any update.
        // phi(s, s') = [s + 2 s', 3 - s'] -> for (0, 1): [2, 2 ... ] use (1, 1): [3, 2] -> action 1.
        set_all(&agent.metric, &[&[1.0, -0.0, 2.0, -1.0], &[0.0, 3.0]]);
        assert_eq!(
            agent.act_towards(&[1.0, 0.0], &[1.0, 0.0]).unwrap(),
            vec![1, 0]
        );
        // (0, 0): [0, 3] -> action 0, estimate 0; (1, 1): [3, 2] -> estimate 2.
        assert_eq!(
            agent.estimate(&[1.0, 0.0], &[1.0, 0.0]).unwrap(),
            vec![2.0, 0.0]
        );
    }

    #[test]
    fn metric_loss_matches_equation_3_by_hand() {
        // One episode of one step: s0 = 0, a0 = 1, s1 = 1. Every sample is
        // (s_t=0, a=1, s_{t+1}=1); s' is s1 (future) or a random buffer state.
        let mut agent = tiny(4);
        set_all(&agent.metric, &[&[1.0, -0.0, 2.0, -1.0], &[0.0, 3.0]]);
        set_all(
            &agent.metric_target,
            &[&[1.0, -0.0, 2.0, -1.0], &[0.0, 3.0]],
        );
        let shape = crate::replay::ReplayShape {
            state_dim: 1,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 1,
        };
        let mut buffer = ReplayBuffer::new(shape, 10, 4.0, vec![0]);
        buffer.push(&Episode {
            states: vec![0.0, 1.0],
            actions: vec![1.0],
            goal: vec![1.0],
        });
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        // Expected loss from the samples the same RNG will draw.
        let mut probe_rng = rng.clone();
        let mut mb = MetricBatch::default();
        buffer.sample_metric(4, OtherTargets::Random, &mut probe_rng, &mut mb);
        let phi = |s: f32, t: f32| [s + 2.0 * t, 3.0 - t];
        let mut expected = 0.0;
        for i in 0..4 {
            let (s, a, n, t) = (
                mb.states[i],
                mb.actions[i] as usize,
                mb.next_states[i],
                mb.targets[i],
            );
            let first = phi(s, n)[a] - 1.0;
            let rest = if n == t {
                0.0
            } else {
                phi(n, t)[0].min(phi(n, t)[1])
            };
            let second = phi(s, t)[a] - (1.0 + rest);
            expected += (first * first + second * second) / 4.0;
        }
        let loss = agent.metric_step(&buffer, &mut rng).unwrap();
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }

    #[test]
    fn aimer_loss_matches_hand_computation_and_leaves_the_metric_alone() {
        let mut agent = tiny(3);
        set_all(&agent.metric, &[&[1.0, -0.0, 2.0, -1.0], &[0.0, 3.0]]);
        // aimer: h = sigmoid(0.5 s + 1.0 g - 0.25)
        set_all(&agent.aimer, &[&[0.5, 1.0], &[-0.25]]);
        let shape = crate::replay::ReplayShape {
            state_dim: 1,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 1,
        };
        let mut buffer = ReplayBuffer::new(shape, 10, 4.0, vec![0]);
        buffer.push(&Episode {
            states: vec![0.0, 1.0],
            actions: vec![1.0],
            goal: vec![0.0],
        });
        let metric_before = agent.metric.snapshot();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut probe = rng.clone();
        let mut gb = GoalBatch::default();
        buffer.sample_goal(3, &mut probe, &mut gb);
        let mut expected = 0.0f64;
        for i in 0..3 {
            let (s, g) = (gb.states[i] as f64, gb.goals[i] as f64);
            let h = 1.0 / (1.0 + (-(0.5 * s + g - 0.25)).exp());
            let f_min = (s + 2.0 * h).min(3.0 - h);
            let d = ((h - g).powi(2) + 1e-8).sqrt();
            expected += (f_min + 100.0 * d) / 3.0;
        }
        let loss = agent.aimer_step(&buffer, &mut rng).unwrap();
        assert!(
            (f64::from(loss) - expected).abs() < 1e-3,
            "{loss} vs {expected}"
        );
        assert_eq!(
            metric_before,
            agent.metric.snapshot(),
            "the aimer step must not move the metric"
        );
    }
}

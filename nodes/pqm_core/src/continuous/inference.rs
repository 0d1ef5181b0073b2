//! A served PQM's networks as plain arrays, for the control loop: the same
//! functions as [`super::ContinuousPqm`]'s `aim`, `act_toward`, `estimate` and
//! `estimate_action`, on a snapshot ([`super::ContinuousPqm::inference`]) computed
//! by [`DenseMlp`] without candle's per-operation cost. Take a new snapshot
//! whenever the weights or normalisers change.

use crate::dense::DenseMlp;
use crate::normalizer::Normalizer;

/// Snapshot of the first aimer, the actor, the critic and the normalisers.
#[derive(Debug, Clone, PartialEq)]
pub struct PqmInference {
    pub(crate) state_norm: Normalizer,
    pub(crate) goal_norm: Normalizer,
    pub(crate) aimer: DenseMlp,
    pub(crate) actor: DenseMlp,
    pub(crate) critic: DenseMlp,
}

/// `softplus(x) = relu(x) + ln(1 + exp(-|x|))`, as the critic's output.
fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

impl PqmInference {
    fn state_dim(&self) -> usize {
        self.state_norm.dim()
    }

    /// Rows `[a_i, b_i, ...]` of the given flat row sets (each `n x width`).
    fn join(parts: &[(&[f32], usize)]) -> Vec<f32> {
        let n = parts[0].0.len() / parts[0].1;
        let mut out = Vec::with_capacity(n * parts.iter().map(|p| p.1).sum::<usize>());
        for i in 0..n {
            for &(rows, w) in parts {
                out.extend_from_slice(&rows[i * w..(i + 1) * w]);
            }
        }
        out
    }

    /// The aimer's target states in raw units, flat.
    pub fn aim(&self, states: &[f32], goals: &[f32]) -> Vec<f32> {
        let d = self.state_dim();
        let x = Self::join(&[
            (&self.state_norm.normalize(states), d),
            (&self.goal_norm.normalize(goals), self.goal_norm.dim()),
        ]);
        let mut h = self.aimer.forward(&x);
        for row in h.chunks_exact_mut(d) {
            for ((v, &m), &s) in row
                .iter_mut()
                .zip(self.state_norm.mean())
                .zip(self.state_norm.std())
            {
                *v = *v * s + m;
            }
        }
        h
    }

    /// The actor's actions `a(s, s')` toward given target states (raw units).
    pub fn act_toward(&self, states: &[f32], targets: &[f32]) -> Vec<f32> {
        let d = self.state_dim();
        let x = Self::join(&[
            (&self.state_norm.normalize(states), d),
            (&self.state_norm.normalize(targets), d),
        ]);
        let mut a = self.actor.forward(&x);
        a.iter_mut().for_each(|v| *v = v.tanh());
        a
    }

    /// `f(s, s', a)` for given actions.
    pub fn estimate_action(&self, states: &[f32], targets: &[f32], actions: &[f32]) -> Vec<f32> {
        let d = self.state_dim();
        let x = Self::join(&[
            (&self.state_norm.normalize(states), d),
            (&self.state_norm.normalize(targets), d),
            (actions, self.actor.output_dim()),
        ]);
        self.critic.forward(&x).into_iter().map(softplus).collect()
    }

    /// `f(s, s', a(s, s'))`: the estimated steps from each `s` to its `s'`.
    pub fn estimate(&self, states: &[f32], targets: &[f32]) -> Vec<f32> {
        let a = self.act_toward(states, targets);
        self.estimate_action(states, targets, &a)
    }
}

#[cfg(test)]
mod tests {
    use crate::continuous::{ContinuousPqm, ContinuousPqmConfig};
    use crate::replay::Episode;
    use candle_core::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn close(a: &[f32], b: &[f32]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }

    #[test]
    fn the_snapshot_computes_what_the_agent_computes() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let config = ContinuousPqmConfig {
            hidden: vec![32, 32],
            aimer_hidden: vec![16, 16],
            ..ContinuousPqmConfig::default()
        };
        let (d, da) = (6, 2);
        let mut agent =
            ContinuousPqm::new(d, da, vec![1, 3], config, &mut rng, &Device::Cpu).unwrap();
        // Normalisers away from the identity.
        let t_len = 39;
        agent.observe_task(
            0,
            &Episode {
                states: (0..(t_len + 1) * d)
                    .map(|i| ((i * 7) % 13) as f32 * 0.3 - 1.0)
                    .collect(),
                actions: vec![0.0; t_len * da],
                goal: vec![0.4, 1.5],
            },
        );
        let fast = agent.inference();
        let s: Vec<f32> = (0..3 * d).map(|i| (i as f32 * 0.7).cos() * 3.0).collect();
        let t: Vec<f32> = (0..3 * d).map(|i| (i as f32 * 0.3).sin() * 40.0).collect();
        let g = [0.1, 0.9, -0.4, 0.2, 2.0, 1.0];
        close(&fast.aim(&s, &g), &agent.aim(&s, &g).unwrap());
        close(&fast.act_toward(&s, &t), &agent.act_toward(&s, &t).unwrap());
        close(&fast.estimate(&s, &t), &agent.estimate(&s, &t).unwrap());
        let a = [0.5, -0.5, 1.0, 0.0, -1.0, 0.25];
        close(
            &fast.estimate_action(&s, &t, &a),
            &agent.estimate_action(&s, &t, &a).unwrap(),
        );
    }
}

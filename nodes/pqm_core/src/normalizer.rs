//! Running mean/std input normaliser, as in the HER baselines: statistics
//! accumulate over everything stored in the replay buffer, the standard
//! deviation is floored at `eps`, inputs are clipped to `±clip_obs` before
//! and the normalised values to `±clip_range` after.

use serde::{Deserialize, Serialize};

/// Saved statistics that do not fit a normaliser.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("normaliser statistics have {sum} / {sum_sq} coordinates and count {count}, expected {dim} and a count >= 0")]
pub struct NormalizerError {
    pub sum: usize,
    pub sum_sq: usize,
    pub count: f64,
    pub dim: usize,
}

/// Per-coordinate running statistics and the normalisation they define.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    sum: Vec<f64>,
    sum_sq: Vec<f64>,
    count: f64,
    mean: Vec<f32>,
    std: Vec<f32>,
    /// Floor of the standard deviation (HER baselines: `norm_eps` = 0.01).
    pub eps: f64,
    /// Clip applied to the normalised value (HER baselines: 5).
    pub clip_range: f32,
    /// Clip applied to raw inputs before normalising (HER baselines: 200).
    pub clip_obs: f32,
}

impl Normalizer {
    /// A normaliser for `dim` coordinates with the HER baselines' constants.
    pub fn new(dim: usize) -> Self {
        Self::with_params(dim, 0.01, 5.0, 200.0)
    }

    /// A normaliser with explicit constants.
    pub fn with_params(dim: usize, eps: f64, clip_range: f32, clip_obs: f32) -> Self {
        Self {
            sum: vec![0.0; dim],
            sum_sq: vec![0.0; dim],
            count: 0.0,
            mean: vec![0.0; dim],
            std: vec![1.0; dim],
            eps,
            clip_range,
            clip_obs,
        }
    }

    /// Number of coordinates.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds rows of `dim` values each (a flat slice) to the statistics and
    /// recomputes mean and std.
    pub fn update(&mut self, rows: &[f32]) {
        let d = self.dim();
        assert_eq!(
            rows.len() % d,
            0,
            "normaliser input is not a multiple of {d}"
        );
        for row in rows.chunks_exact(d) {
            for (i, &x) in row.iter().enumerate() {
                let x = f64::from(x.clamp(-self.clip_obs, self.clip_obs));
                self.sum[i] += x;
                self.sum_sq[i] += x * x;
            }
        }
        self.count += (rows.len() / d) as f64;
        if self.count > 0.0 {
            for i in 0..d {
                let mean = self.sum[i] / self.count;
                let var = (self.sum_sq[i] / self.count - mean * mean).max(self.eps * self.eps);
                self.mean[i] = mean as f32;
                self.std[i] = var.sqrt() as f32;
            }
        }
    }

    /// Normalises a flat slice of rows in place.
    pub fn normalize_in_place(&self, rows: &mut [f32]) {
        let d = self.dim();
        for row in rows.chunks_exact_mut(d) {
            for ((x, &m), &s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
                let v = (x.clamp(-self.clip_obs, self.clip_obs) - m) / s;
                *x = v.clamp(-self.clip_range, self.clip_range);
            }
        }
    }

    /// Normalised copy of a flat slice of rows.
    pub fn normalize(&self, rows: &[f32]) -> Vec<f32> {
        let mut out = rows.to_vec();
        self.normalize_in_place(&mut out);
        out
    }

    /// Raw statistics `(sum, sum_sq, count)`, for checkpoints.
    pub fn stats(&self) -> (&[f64], &[f64], f64) {
        (&self.sum, &self.sum_sq, self.count)
    }

    /// Restores raw statistics saved by [`Normalizer::stats`].
    pub fn set_stats(
        &mut self,
        sum: Vec<f64>,
        sum_sq: Vec<f64>,
        count: f64,
    ) -> Result<(), NormalizerError> {
        if sum.len() != self.dim() || sum_sq.len() != self.dim() || count.is_nan() || count < 0.0 {
            return Err(NormalizerError {
                sum: sum.len(),
                sum_sq: sum_sq.len(),
                count,
                dim: self.dim(),
            });
        }
        self.sum = sum;
        self.sum_sq = sum_sq;
        self.count = count;
        self.update(&[]);
        Ok(())
    }

    /// Current mean.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// Current standard deviation (floored at `eps`).
    pub fn std(&self) -> &[f32] {
        &self.std
    }

    /// Number of rows seen.
    pub fn count(&self) -> f64 {
        self.count
    }
}

/// Updates the state normaliser with an episode's states and the goal
/// normaliser with the goals they achieve (coordinates `goal_indices`) and
/// the episode's own goal, as every learner here does.
pub fn observe_episode(
    state: &mut Normalizer,
    goal: &mut Normalizer,
    episode: &crate::replay::Episode,
    goal_indices: &[usize],
) {
    state.update(&episode.states);
    observe_goals(goal, episode, state.dim(), goal_indices);
}

/// Updates the goal normaliser alone with an episode's achieved goals (its
/// states' `goal_indices` coordinates, states of `state_dim`) and its goal.
pub fn observe_goals(
    goal: &mut Normalizer,
    episode: &crate::replay::Episode,
    state_dim: usize,
    goal_indices: &[usize],
) {
    let goals: Vec<f32> = episode
        .states
        .chunks_exact(state_dim)
        .flat_map(|s| goal_indices.iter().map(move |&i| s[i]))
        .chain(episode.goal.iter().copied())
        .collect();
    goal.update(&goals);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_std_match_hand_computation() {
        let mut n = Normalizer::new(2);
        // column 0: 1, 3 -> mean 2, std 1; column 1: constant 4 -> std floored at eps.
        n.update(&[1.0, 4.0, 3.0, 4.0]);
        assert_eq!(n.mean(), &[2.0, 4.0]);
        assert!((n.std()[0] - 1.0).abs() < 1e-7);
        assert!((n.std()[1] - 0.01).abs() < 1e-7);
        assert_eq!(n.count(), 2.0);
        // (5 - 2) / 1 = 3; (4.02 - 4) / 0.01 = 2.
        let out = n.normalize(&[5.0, 4.02]);
        assert!(
            (out[0] - 3.0).abs() < 1e-6 && (out[1] - 2.0).abs() < 1e-3,
            "{out:?}"
        );
    }

    #[test]
    fn statistics_accumulate_across_updates() {
        let mut n = Normalizer::new(1);
        n.update(&[0.0, 2.0]);
        n.update(&[4.0, 6.0]);
        // mean 3, population variance (9 + 1 + 1 + 9) / 4 = 5
        assert_eq!(n.mean(), &[3.0]);
        assert!((n.std()[0] - 5f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn outputs_and_inputs_are_clipped() {
        let mut n = Normalizer::new(1);
        n.update(&[-1.0, 1.0]); // mean 0, std 1
        assert_eq!(n.normalize(&[100.0, -7.0, 0.5]), vec![5.0, -5.0, 0.5]);
        let mut wide = Normalizer::with_params(1, 0.01, 1e9, 200.0);
        wide.update(&[-1.0, 1.0]);
        assert_eq!(
            wide.normalize(&[1e6]),
            vec![200.0],
            "raw input clipped to 200"
        );
    }
}

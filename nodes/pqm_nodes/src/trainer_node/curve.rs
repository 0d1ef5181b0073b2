//! trainer_node's learning curve, `RUN/curve.csv` (the offline runs'
//! format, so `pqm compare` draws both): one row per `cycles_per_epoch`
//! cycles trained, scored on the simulators' greedy test episodes that came
//! meanwhile (success at the last step, as offline, and the first step at
//! which each was within its task's tolerance of its goal). An epoch
//! without test episodes has no score (`NaN`); its losses and counts stand.

use pqm_core::curve::median_time_to_goal;
use pqm_core::train::Score;
use pqm_envs::GoalSpace;
use pqm_msgs::msg::TransitionBatch;
use serde::{Deserialize, Serialize};

/// The test episodes of the current epoch (checkpointed with it).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub(super) struct EpochTests {
    /// Test episodes that ended at their goal.
    successes: usize,
    /// Per test episode, the first step at which it was at its goal.
    reached: Vec<Option<usize>>,
}

impl EpochTests {
    /// Scores a (checked) test episode of the task `goal`.
    pub(super) fn record(&mut self, goal: &GoalSpace, b: &TransitionBatch) {
        self.successes += usize::from(b.success);
        self.reached.push(first_reached(goal, b));
    }

    /// The epoch's score, its tests then forgotten.
    pub(super) fn take_score(&mut self, episode_len: usize) -> Score {
        let tests = std::mem::take(self);
        if tests.reached.is_empty() {
            return Score {
                success_rate: f64::NAN,
                median_time_to_goal: f64::NAN,
            };
        }
        Score {
            success_rate: tests.successes as f64 / tests.reached.len() as f64,
            median_time_to_goal: median_time_to_goal(tests.reached, episode_len),
        }
    }
}

/// The first step whose state is within `goal`'s tolerance of the
/// episode's goal (the distance over the task's coordinates).
fn first_reached(goal: &GoalSpace, b: &TransitionBatch) -> Option<usize> {
    let d = b.state_dim as usize;
    let indices = goal.obs_indices();
    b.states.chunks_exact(d.max(1)).position(|s| {
        let squared: f64 = indices
            .iter()
            .zip(&b.goal)
            .map(|(&i, &g)| f64::from(s[i] - g).powi(2))
            .sum();
        squared.sqrt() < goal.tolerance
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(success: bool, xs: &[f32]) -> TransitionBatch {
        TransitionBatch {
            test: true,
            success,
            state_dim: 1,
            states: xs.to_vec(),
            goal: vec![1.0],
            ..Default::default()
        }
    }

    #[test]
    fn an_epoch_is_scored_on_its_test_episodes_then_starts_afresh() {
        let mut goal = GoalSpace::builtin("reach").unwrap();
        goal.coordinates.truncate(1);
        goal.tolerance = 0.1;
        let mut tests = EpochTests::default();
        let nan = tests.take_score(3);
        assert!(nan.success_rate.is_nan() && nan.median_time_to_goal.is_nan());
        tests.record(&goal, &batch(true, &[0.0, 0.5, 0.95, 1.0]));
        tests.record(&goal, &batch(false, &[0.0, 0.0, 0.0, 0.0]));
        tests.record(&goal, &batch(true, &[1.0, 1.0, 1.0, 1.0]));
        let score = tests.take_score(3);
        assert!((score.success_rate - 2.0 / 3.0).abs() < 1e-12);
        // Reached at 2, never (3), at 0: the median is 2.
        assert_eq!(score.median_time_to_goal, 2.0);
        assert_eq!(tests, EpochTests::default());
    }
}

//! Metric accuracy on bit-flip (paper figure 4): the estimate
//! `min_a f(s, s', a)` against the true distance, the Hamming distance.
//!
//! - `in-task` pairs differ only on the task's bits (as the aimer's targets
//!   do): `s` uniform, then `k ~ U{1..|task|}` task bits flipped;
//! - `random` pairs are two independent uniform states.
//!
//! On continuous tasks (figure 7), [`episode_metric_accuracy`]: the estimate
//! `f(s, s', a(s, s'))` at the start of greedy episodes, `s'` the aimer's
//! target, against the number of steps the episode actually took to reach
//! its goal (successful episodes only).

use crate::discrete::DiscretePqm;
use crate::Result;
use rand::seq::index::sample;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How state pairs are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Pairs {
    InTask,
    Random,
}

/// Estimates for one true distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DistanceRow {
    pub true_distance: usize,
    pub count: usize,
    pub mean: f64,
    pub std: f64,
}

/// Draws `samples` pairs of `n_bits` states.
pub fn draw_pairs(
    n_bits: usize,
    task: &[usize],
    pairs: Pairs,
    samples: usize,
    rng: &mut ChaCha8Rng,
) -> (Vec<f32>, Vec<f32>, Vec<usize>) {
    let bit = |rng: &mut ChaCha8Rng| f32::from(u8::from(rng.random::<bool>()));
    let mut states = Vec::with_capacity(samples * n_bits);
    let mut targets = Vec::with_capacity(samples * n_bits);
    let mut dist = Vec::with_capacity(samples);
    for _ in 0..samples {
        let s: Vec<f32> = (0..n_bits).map(|_| bit(rng)).collect();
        let mut t = s.clone();
        match pairs {
            Pairs::InTask => {
                let k = rng.random_range(1..=task.len());
                for j in sample(rng, task.len(), k) {
                    t[task[j]] = 1.0 - t[task[j]];
                }
            }
            Pairs::Random => t.iter_mut().for_each(|x| *x = bit(rng)),
        }
        dist.push(s.iter().zip(&t).filter(|(a, b)| a != b).count());
        states.extend(s);
        targets.extend(t);
    }
    (states, targets, dist)
}

/// Mean and standard deviation of the estimate per true distance, for the
/// distances that occur.
pub fn summarize(estimates: &[f32], distances: &[usize]) -> Vec<DistanceRow> {
    let max = distances.iter().copied().max().unwrap_or(0);
    let mut sums = vec![(0usize, 0.0f64, 0.0f64); max + 1];
    for (&e, &d) in estimates.iter().zip(distances) {
        let e = f64::from(e);
        sums[d].0 += 1;
        sums[d].1 += e;
        sums[d].2 += e * e;
    }
    sums.iter()
        .enumerate()
        .filter(|(_, (c, _, _))| *c > 0)
        .map(|(d, &(c, s, sq))| {
            let mean = s / c as f64;
            DistanceRow {
                true_distance: d,
                count: c,
                mean,
                std: (sq / c as f64 - mean * mean).max(0.0).sqrt(),
            }
        })
        .collect()
}

/// The metric-accuracy table of a trained PQM agent.
pub fn metric_accuracy(
    agent: &DiscretePqm,
    n_bits: usize,
    task: &[usize],
    pairs: Pairs,
    samples: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<DistanceRow>> {
    let (states, targets, dist) = draw_pairs(n_bits, task, pairs, samples, rng);
    let mut estimates = Vec::with_capacity(samples);
    let chunk = 1024 * n_bits;
    for (s, t) in states.chunks(chunk).zip(targets.chunks(chunk)) {
        estimates.extend(agent.estimate(s, t)?);
    }
    Ok(summarize(&estimates, &dist))
}

/// Figure 7: greedy episodes of `agent` in `env`; for each that reaches
/// its goal, the estimated steps at its first state against the steps it
/// took. Returns the table and the number of episodes that failed.
pub fn episode_metric_accuracy(
    agent: &crate::continuous::ContinuousPqm,
    env: &mut dyn pqm_envs::GoalEnv,
    episodes: usize,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<DistanceRow>, usize)> {
    use crate::continuous::ContinuousAgent;
    let (mut estimates, mut taken, mut failed) = (Vec::new(), Vec::new(), 0usize);
    for _ in 0..episodes {
        let (s0, g) = env.reset(rng);
        if env.is_success(&s0, &g) {
            continue; // already there: nothing to estimate
        }
        let h = agent.aim(&s0, &g)?;
        let estimate = agent.estimate(&s0, &h)?[0];
        let mut s = s0;
        let mut reached = None;
        for t in 0..env.episode_len() {
            let a = ContinuousAgent::act(agent, &s, &g)?;
            let step = env.step(&pqm_envs::Action::Continuous(a))?;
            if step.unstable.is_some() {
                break;
            }
            s = step.state;
            if step.success {
                reached = Some(t + 1);
                break;
            }
        }
        match reached {
            Some(t) => {
                estimates.push(estimate);
                taken.push(t);
            }
            None => failed += 1,
        }
    }
    Ok((summarize(&estimates, &taken), failed))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn in_task_pairs_differ_only_on_task_bits() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let task = [0, 1, 2, 3];
        let (s, t, d) = draw_pairs(8, &task, Pairs::InTask, 500, &mut rng);
        for i in 0..500 {
            let (a, b) = (&s[i * 8..i * 8 + 8], &t[i * 8..i * 8 + 8]);
            assert_eq!(&a[4..], &b[4..]);
            assert!((1..=4).contains(&d[i]));
        }
        assert!((1..=4).all(|k| d.contains(&k)));
    }

    #[test]
    fn summary_is_mean_and_population_std_per_distance() {
        let rows = summarize(&[1.0, 3.0, 5.0, 5.0], &[1, 1, 3, 3]);
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (
                rows[0].true_distance,
                rows[0].count,
                rows[0].mean,
                rows[0].std
            ),
            (1, 2, 2.0, 1.0)
        );
        assert_eq!(
            (rows[1].true_distance, rows[1].mean, rows[1].std),
            (3, 5.0, 0.0)
        );
    }
}

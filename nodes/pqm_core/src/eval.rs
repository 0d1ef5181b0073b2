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

/// How one greedy episode of a continuous-control agent went.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeOutcome {
    /// The state and goal the episode started from.
    pub start: Vec<f32>,
    pub goal: Vec<f32>,
    /// The goal already held at reset.
    pub started_at_goal: bool,
    /// Steps taken when the goal first held, if it ever did.
    pub first_reached: Option<usize>,
    /// The goal holds at the episode's last step: the HER baselines' (and
    /// the training curves') definition of success.
    pub success: bool,
    /// The state the episode ended in (where an unstable one was cut).
    pub end: Vec<f32>,
    /// The simulation went unstable and the episode was cut short.
    pub unstable: bool,
}

/// `episodes` greedy episodes of `agent` in `env` (no exploration), each
/// run to its full length so that both "reached at some step" and "holds
/// at the last step" are known. With `hold_at_goal` (ours, not the
/// paper's), whenever the goal holds the robot is held still
/// ([`pqm_envs::GoalEnv::hold_action`]) instead of acting on the policy.
pub fn greedy_episodes(
    agent: &dyn crate::continuous::ContinuousAgent,
    env: &mut dyn pqm_envs::GoalEnv,
    episodes: usize,
    hold_at_goal: bool,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<EpisodeOutcome>> {
    let mut out = Vec::with_capacity(episodes);
    for _ in 0..episodes {
        let (start, goal) = env.reset(rng);
        let started_at_goal = env.is_success(&start, &goal);
        let (mut s, mut first_reached, mut success, mut unstable) =
            (start.clone(), None, started_at_goal, false);
        for t in 0..env.episode_len() {
            let mut a = agent.act(0, &s, &goal)?.concat();
            if hold_at_goal && env.is_success(&s, &goal) {
                a = env.hold_action(&a).ok_or_else(|| {
                    crate::CoreError::Config("this environment has no hold action".into())
                })?;
            }
            let step = env.step(&pqm_envs::Action::Continuous(a))?;
            if step.unstable.is_some() {
                unstable = true;
                success = false;
                break;
            }
            s = step.state;
            success = step.success;
            if success && first_reached.is_none() {
                first_reached = Some(t + 1);
            }
        }
        out.push(EpisodeOutcome {
            start,
            goal,
            started_at_goal,
            first_reached,
            success,
            unstable,
            end: s,
        });
    }
    Ok(out)
}

/// Figure 7 from greedy episodes of `agent` (see [`greedy_episodes`]): for
/// each that did not start at its goal and reached it, the estimated steps
/// `f(s0, h, a(s0, h))` at its first state, `h` the aimer's target, against
/// the steps it took to first reach the goal. Returns the table and the
/// number of episodes (not started at the goal) that never reached it.
pub fn episode_metric_accuracy(
    agent: &crate::continuous::ContinuousPqm,
    outcomes: &[EpisodeOutcome],
) -> Result<(Vec<DistanceRow>, usize)> {
    let (mut estimates, mut taken, mut failed) = (Vec::new(), Vec::new(), 0usize);
    for o in outcomes.iter().filter(|o| !o.started_at_goal) {
        match o.first_reached {
            Some(t) => {
                let h = agent.aim(&o.start, &o.goal)?;
                estimates.push(agent.estimate(&o.start, &h)?[0]);
                taken.push(t);
            }
            None => failed += 1,
        }
    }
    Ok((summarize(&estimates, &taken), failed))
}

/// A binomial proportion's 95 % Wilson score interval: `successes` of `n`.
pub fn wilson_interval(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (k, n) = (successes as f64, n as f64);
    let z = 1.959_963_984_540_054_f64;
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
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

    #[test]
    fn wilson_interval_matches_hand_computation() {
        // 9 of 10: p = 0.9, z = 1.96; centre (0.9 + 0.19208) / 1.38415 =
        // 0.78899, half 1.96 * sqrt(0.009 + 0.00096) / 1.38415 = 0.14132.
        let (lo, hi) = wilson_interval(9, 10);
        assert!((lo - 0.5958).abs() < 1e-3, "{lo}");
        assert!((hi - 0.9821).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson_interval(0, 50);
        assert!(lo.abs() < 1e-12, "{lo}");
        assert!((hi - 0.0713).abs() < 1e-3, "{hi}");
        assert_eq!(wilson_interval(0, 0), (0.0, 1.0));
    }
}

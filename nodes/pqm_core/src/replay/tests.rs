//! Tests of `replay`.

use super::*;
use rand::SeedableRng;

/// A 1-d "counter" episode: state t of episode e is 100 e + t, action t
/// is t, goal is -1 - e; the goal coordinate is the state itself.
fn buffer(episodes: usize, t_len: usize, capacity: usize) -> ReplayBuffer {
    let shape = ReplayShape {
        state_dim: 1,
        action_dim: 1,
        goal_dim: 1,
        episode_len: t_len,
    };
    let mut b = ReplayBuffer::new(shape, capacity, 4.0, vec![0]);
    for e in 0..episodes {
        b.push(&Episode {
            states: (0..=t_len).map(|t| (100 * e + t) as f32).collect(),
            actions: (0..t_len).map(|t| t as f32).collect(),
            goal: vec![-1.0 - e as f32],
        });
    }
    b
}

#[test]
fn oldest_first_is_the_order_of_arrival_before_and_after_wrapping() {
    let goals = |b: &ReplayBuffer| -> Vec<f32> { b.oldest_first().map(|e| b.goal(e)[0]).collect() };
    assert_eq!(goals(&buffer(3, 3, 15)), vec![-1.0, -2.0, -3.0]);
    // 7 episodes into 5 slots (15 transitions): episodes 2..=6 remain, slot 0 holds 5.
    let wrapped = buffer(7, 3, 15);
    assert_eq!(wrapped.goal(0)[0], -6.0);
    assert_eq!(goals(&wrapped), vec![-3.0, -4.0, -5.0, -6.0, -7.0]);
    assert_eq!(goals(&buffer(5, 3, 15)), vec![-1.0, -2.0, -3.0, -4.0, -5.0]);
}

#[test]
fn named_tensors_restore_the_same_samples() {
    let mut b = buffer(3, 3, 6);
    b.push(&Episode {
        states: vec![7.0, 8.0, 9.0, 10.0],
        actions: vec![0.0, 1.0, 2.0],
        goal: vec![-9.0],
    });
    let map: crate::checkpoint::TensorMap =
        b.named_tensors("replay").unwrap().into_iter().collect();
    let mut back = ReplayBuffer::new(b.shape(), 6, 4.0, vec![0]);
    back.load_named(&map, "replay").unwrap();
    let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(5));
    let (mut m1, mut m2) = (MetricBatch::default(), MetricBatch::default());
    b.sample_metric(64, OtherTargets::Random, &mut r1, &mut m1);
    back.sample_metric(64, OtherTargets::Random, &mut r2, &mut m2);
    assert_eq!(m1, m2);
    // The ring cursor came back too: the next push overwrites the same slot.
    let ep = Episode {
        states: vec![1.0; 4],
        actions: vec![0.0; 3],
        goal: vec![1.0],
    };
    b.push(&ep);
    back.push(&ep);
    assert_eq!(b.named_tensors("replay").unwrap().len(), 4);
    assert_eq!(b.states, back.states);
    // A buffer of another shape refuses it and stays empty.
    let other = ReplayShape {
        state_dim: 2,
        ..b.shape()
    };
    let mut wrong = ReplayBuffer::new(other, 6, 4.0, vec![0]);
    let err = wrong.load_named(&map, "replay").unwrap_err().to_string();
    assert!(
        err.contains("does not fit") && err.contains("state 2"),
        "{err}"
    );
    assert_eq!(wrong.episodes(), 0);
}

/// T = 2 episodes of one coordinate: `moves` of them go 0 -> 1 -> 0
/// (largest distance 1), the others stay at 5.
fn moving_buffer(still: usize, moves: usize, capacity_episodes: usize) -> ReplayBuffer {
    let shape = ReplayShape {
        state_dim: 1,
        action_dim: 1,
        goal_dim: 1,
        episode_len: 2,
    };
    let mut b = ReplayBuffer::new(shape, 2 * capacity_episodes, 4.0, vec![0]);
    for i in 0..still + moves {
        let states = if i < still {
            vec![5.0, 5.0, 5.0]
        } else {
            vec![0.0, 1.0, 0.0]
        };
        b.push(&Episode {
            states,
            actions: vec![0.0; 2],
            goal: vec![0.0],
        });
    }
    b
}

fn share_from_moved(b: &ReplayBuffer, seed: u64) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut batch = MetricBatch::default();
    b.sample_metric(20_000, OtherTargets::Random, &mut rng, &mut batch);
    batch.states.iter().filter(|&&s| s != 5.0).count() as f64 / 20_000.0
}

#[test]
fn moved_priority_draws_its_share_from_episodes_whose_goal_moved() {
    // 1 moved episode in 10: uniform sampling gives it 1/10 of the batch.
    let uniform = moving_buffer(9, 1, 100);
    assert_eq!(uniform.count_moved(0.5), 1);
    assert_eq!(uniform.count_moved(1.0), 0, "the threshold is strict");
    assert!((share_from_moved(&uniform, 1) - 0.1).abs() < 0.01);
    // Share 0.5: half the batch from it, plus its 1/10 of the other half.
    let b = moving_buffer(9, 1, 100).with_moved_priority(MovedPriority {
        share: 0.5,
        min_motion: 0.5,
    });
    assert!((share_from_moved(&b, 1) - 0.55).abs() < 0.015);
    // Share 0 is the uniform buffer, sample for sample.
    let off = moving_buffer(9, 1, 100).with_moved_priority(MovedPriority {
        share: 0.0,
        min_motion: 0.5,
    });
    let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(3));
    let (mut m1, mut m2) = (MetricBatch::default(), MetricBatch::default());
    uniform.sample_metric(64, OtherTargets::Random, &mut r1, &mut m1);
    off.sample_metric(64, OtherTargets::Random, &mut r2, &mut m2);
    assert_eq!(m1, m2);
    // A threshold nothing passes falls back to uniform sampling.
    let none = moving_buffer(9, 1, 100).with_moved_priority(MovedPriority {
        share: 0.5,
        min_motion: 2.0,
    });
    assert!((share_from_moved(&none, 1) - 0.1).abs() < 0.01);
}

#[test]
fn moved_priority_follows_the_ring_and_a_restore() {
    let priority = MovedPriority {
        share: 1.0,
        min_motion: 0.5,
    };
    // Capacity 3 episodes: 2 moved then 3 still ones overwrite them all.
    let mut b = moving_buffer(0, 2, 3).with_moved_priority(priority);
    assert_eq!(share_from_moved(&b, 2), 1.0);
    for _ in 0..3 {
        b.push(&Episode {
            states: vec![5.0; 3],
            actions: vec![0.0; 2],
            goal: vec![0.0],
        });
    }
    assert_eq!(b.count_moved(0.5), 0);
    assert_eq!(share_from_moved(&b, 2), 0.0);
    // One moved episode again, in slot 0; a restored buffer finds it too.
    b.push(&Episode {
        states: vec![0.0, 1.0, 0.0],
        actions: vec![0.0; 2],
        goal: vec![0.0],
    });
    assert_eq!(share_from_moved(&b, 4), 1.0);
    let map: crate::checkpoint::TensorMap =
        b.named_tensors("replay").unwrap().into_iter().collect();
    let mut back = ReplayBuffer::new(b.shape(), 6, 4.0, vec![0]).with_moved_priority(priority);
    back.load_named(&map, "replay").unwrap();
    assert_eq!(back.count_moved(0.5), 1);
    let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
    let (mut m1, mut m2) = (MetricBatch::default(), MetricBatch::default());
    b.sample_metric(64, OtherTargets::Random, &mut r1, &mut m1);
    back.sample_metric(64, OtherTargets::Random, &mut r2, &mut m2);
    assert_eq!(m1, m2);
}

#[test]
fn future_probability_is_four_fifths_for_replay_k_4() {
    assert!((buffer(1, 3, 100).future_p() - 0.8).abs() < 1e-12);
}

#[test]
fn ring_buffer_overwrites_the_oldest_episode() {
    // capacity 6 transitions / T=3 -> 2 episodes; after 3 pushes, episode 2 is in slot 0.
    let b = buffer(3, 3, 6);
    assert_eq!(b.episodes(), 2);
    assert_eq!(b.state(0, 0), &[200.0]);
    assert_eq!(b.state(1, 3), &[103.0]);
    assert_eq!(b.goal(0), &[-3.0]);
    assert_eq!(b.transitions(), 6);
}

#[test]
fn goal_relabelling_draws_only_future_states_or_the_episode_goal() {
    // T = 4. For transition t the relabelled goal is s_{t'} with t' in t+1..=4
    // (probability 0.8, uniform), else the episode goal (0.2).
    let b = buffer(1, 4, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut batch = GoalBatch::default();
    let n = 200_000;
    b.sample_goal(n, &mut rng, &mut batch);
    let mut own = 0usize;
    // counts[t][t'] for t in 0..4, t' in 0..=4
    let mut counts = [[0usize; 5]; 4];
    for i in 0..n {
        let t = batch.states[i] as usize;
        assert_eq!(batch.next_states[i], batch.states[i] + 1.0);
        assert_eq!(batch.actions[i] as usize, t);
        let g = batch.goals[i];
        if g == -1.0 {
            own += 1;
        } else {
            let tf = g as usize;
            assert!(tf > t && tf <= 4, "goal {tf} drawn for t = {t}");
            counts[t][tf] += 1;
        }
    }
    let own_p = own as f64 / n as f64;
    assert!((own_p - 0.2).abs() < 0.005, "own-goal rate {own_p}");
    // P(t, t') = 1/4 * 0.8 * 1/(4 - t): e.g. t = 0 -> 0.05 each, t = 3 -> 0.2.
    for (t, row) in counts.iter().enumerate() {
        for (tf, &c) in row.iter().enumerate().skip(t + 1) {
            let expected = 0.25 * 0.8 / (4 - t) as f64;
            let p = c as f64 / n as f64;
            assert!(
                (p - expected).abs() < 0.004,
                "P(t={t}, t'={tf}) = {p}, expected {expected}"
            );
        }
    }
}

#[test]
fn metric_targets_are_future_states_or_random_buffer_states() {
    let b = buffer(2, 3, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut batch = MetricBatch::default();
    let n = 100_000;
    b.sample_metric(n, OtherTargets::Random, &mut rng, &mut batch);
    let mut future = 0usize;
    for i in 0..n {
        let s = batch.states[i];
        let target = batch.targets[i];
        let same_episode = (target / 100.0).floor() == (s / 100.0).floor();
        if same_episode && target > s {
            future += 1;
        }
        assert_eq!(batch.target_is_next[i] == 1.0, target == s + 1.0);
        assert!((0..2)
            .any(|e| (target - 100.0 * e as f32) >= 0.0 && target - 100.0 * (e as f32) <= 3.0));
    }
    // 0.8 future + 0.2 * P(random state happens to be a later one of the same episode).
    // Random state: 8 states; for a given t in episode e, later states of e: 3 - t.
    // Mean over t in 0..3 of (3 - t)/8 = 2/8 -> 0.8 + 0.2 * 0.25 = 0.85.
    let p = future as f64 / n as f64;
    assert!((p - 0.85).abs() < 0.006, "future rate {p}");
}

#[test]
fn goal_batches_carry_the_state_each_relabelled_goal_was_taken_from() {
    let b = buffer(3, 4, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut batch = GoalBatch::default();
    let n = 5_000;
    b.sample_goal(n, &mut rng, &mut batch);
    assert_eq!(
        (batch.goal_states.len(), batch.goal_from_state.len()),
        (n, n)
    );
    let mut relabelled = 0;
    for i in 0..n {
        let (s, g, from) = (
            batch.states[i],
            batch.goal_states[i],
            batch.goal_from_state[i],
        );
        assert_eq!((g / 100.0).floor(), (s / 100.0).floor(), "other episode");
        if from == 1.0 {
            // The goal is that state's goal coordinate, a later one.
            assert_eq!(batch.goals[i], g);
            assert!(g > s);
            relabelled += 1;
        } else {
            assert!(batch.goals[i] < 0.0, "own goal expected");
        }
    }
    let p = relabelled as f64 / n as f64;
    assert!((p - 0.8).abs() < 0.02, "relabelled share {p}");
}

#[test]
fn with_other_targets_future_every_metric_target_is_a_later_state_of_the_episode() {
    let b = buffer(3, 4, 100);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut batch = MetricBatch::default();
    let n = 20_000;
    b.sample_metric(n, OtherTargets::Future, &mut rng, &mut batch);
    let mut next = 0usize;
    for i in 0..n {
        let (s, target) = (batch.states[i], batch.targets[i]);
        assert_eq!(
            (target / 100.0).floor(),
            (s / 100.0).floor(),
            "other episode"
        );
        assert!(target > s && target - s <= 4.0, "{target} for {s}");
        next += usize::from(batch.target_is_next[i] == 1.0);
    }
    // Some targets are the next state itself (remaining distance 0).
    assert!(next > n / 10, "{next} next-state targets");
}

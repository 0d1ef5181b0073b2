//! The smallest episodes, buffers and plans the loop's unit tests train
//! on: one state coordinate, its goal on it, two steps an episode.

use super::{Plan, Schedule};
use crate::agent::EpsilonGreedy;
use crate::replay::{Episode, ReplayBuffer, ReplayShape};

/// One episode of two steps: states 0, goal 1.
pub fn episode() -> Episode {
    Episode {
        states: vec![0.0; 3],
        actions: vec![0.0; 2],
        goal: vec![1.0],
    }
}

/// `tasks` replay buffers of such episodes.
pub fn buffers(tasks: usize) -> Vec<ReplayBuffer> {
    let shape = ReplayShape {
        state_dim: 1,
        action_dim: 1,
        goal_dim: 1,
        episode_len: 2,
    };
    (0..tasks)
        .map(|_| ReplayBuffer::new(shape, 100, 4.0, vec![0]))
        .collect()
}

/// A plan of `schedule` for `tasks` tasks taking one turn each, with
/// `test_episodes` greedy tests and no exploration.
pub fn plan(schedule: Schedule, test_episodes: usize, tasks: usize) -> Plan<EpsilonGreedy> {
    Plan {
        schedule,
        exploration: EpsilonGreedy {
            epsilon: 0.0,
            n_actions: 2,
        },
        test_episodes,
        turn_order: (0..tasks).collect(),
    }
}

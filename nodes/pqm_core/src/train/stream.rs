//! Episodes pushed as they come (trainer_node's transition stream) on the
//! same [`Learner`] and cycle as [`super::Trainer::run_epoch`]: each
//! training episode is stored and observed at once; once a cycle's
//! [`Schedule::episodes_per_cycle`](super::Schedule) episodes have come,
//! its optimisation steps are owed and taken a slice at a time between
//! arrivals (so new episodes are taken up promptly), then the cycle ends
//! (the target update), as an offline cycle does.

use super::{Learner, LossTally};
use crate::agent::Agent;
use crate::replay::Episode;
use crate::Result;
use serde::{Deserialize, Serialize};

/// Where a stream of episodes stands in its cycles (what a checkpoint
/// keeps beside the learner's turn in the cycle,
/// [`Learner::cycle_step`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Stream {
    /// Training episodes stored towards the next cycle.
    pub in_cycle: usize,
    /// Cycles whose episodes have all come, not yet trained and ended.
    pub owed_cycles: usize,
}

impl Stream {
    /// Stores a training episode of `task` (observed by the learner); the
    /// last episode of a cycle owes that cycle's optimisation steps.
    pub fn receive<A: Agent>(
        &mut self,
        learner: &mut Learner<A>,
        task: usize,
        episode: &Episode,
    ) -> Result<()> {
        learner.store(task, episode)?;
        self.in_cycle += 1;
        if self.in_cycle >= learner.schedule().episodes_per_cycle {
            self.in_cycle = 0;
            self.owed_cycles += 1;
        }
        Ok(())
    }

    /// Whether optimisation steps are owed.
    pub fn owes(&self) -> bool {
        self.owed_cycles > 0
    }

    /// Up to `max` owed optimisation steps; a cycle whose steps are all
    /// taken ends (target update). Returns the turns taken.
    pub fn train<A: Agent>(
        &mut self,
        learner: &mut Learner<A>,
        max: usize,
        losses: &mut LossTally,
    ) -> Result<usize> {
        let mut taken = 0;
        while taken < max && self.owed_cycles > 0 {
            taken += learner.optimise(max - taken, losses)?;
            if learner.cycle_trained() {
                learner.end_cycle()?;
                self.owed_cycles -= 1;
            }
        }
        Ok(taken)
    }

    /// Forgets the owed steps (training stopped: the weights are held).
    pub fn stop(&mut self) {
        *self = Self::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::{EpsilonGreedy, StepLosses};
    use crate::checkpoint::{LoadError, TensorMap};
    use crate::replay::{ReplayBuffer, ReplayShape};
    use crate::train::{Plan, Progress, Schedule};
    use candle_core::Tensor;
    use rand_chacha::ChaCha8Rng;

    /// What the learner was asked, in order.
    #[derive(Default)]
    struct Recorder {
        calls: Vec<String>,
    }

    impl Agent for Recorder {
        type Action = usize;
        fn act(&self, _task: usize, _states: &[f32], _goals: &[f32]) -> Result<Vec<usize>> {
            Ok(Vec::new())
        }
        fn observe(&mut self, task: usize, _episode: &Episode) -> Result<()> {
            self.calls.push(format!("observe {task}"));
            Ok(())
        }
        fn train_step(
            &mut self,
            task: usize,
            _buffer: &ReplayBuffer,
            _rng: &mut ChaCha8Rng,
        ) -> Result<StepLosses> {
            self.calls.push(format!("step {task}"));
            Ok(StepLosses::default())
        }
        fn end_cycle(&mut self) -> Result<()> {
            self.calls.push("end".into());
            Ok(())
        }
        fn weights(&self) -> Result<Vec<(String, Tensor)>> {
            Ok(Vec::new())
        }
        fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
            Ok(Vec::new())
        }
        fn load_weights(&mut self, _map: &TensorMap) -> std::result::Result<(), LoadError> {
            Ok(())
        }
        fn load_optimizer_state(&mut self, _map: &TensorMap) -> std::result::Result<(), LoadError> {
            Ok(())
        }
    }

    fn learner(tasks: usize) -> Learner<Recorder> {
        let shape = ReplayShape {
            state_dim: 1,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 2,
        };
        let buffers = (0..tasks)
            .map(|_| ReplayBuffer::new(shape, 100, 4.0, vec![0]))
            .collect();
        let plan = Plan {
            schedule: Schedule {
                cycles_per_epoch: 1,
                episodes_per_cycle: 2,
                opt_steps_per_cycle: 4,
            },
            exploration: EpsilonGreedy {
                epsilon: 0.0,
                n_actions: 2,
            },
            test_episodes: 0,
            turn_order: (0..tasks).collect(),
        };
        Learner::new(Recorder::default(), buffers, plan, Progress::new(1))
    }

    fn episode() -> Episode {
        Episode {
            states: vec![0.0; 3],
            actions: vec![0.0; 2],
            goal: vec![1.0],
        }
    }

    /// A cycle is its episodes, then its steps (a slice at a time, the
    /// tasks in turn, a task without episodes passing its turn on), then
    /// the target update: the offline cycle's order.
    #[test]
    fn a_cycle_trains_after_its_episodes_and_ends_after_its_steps() {
        let mut l = learner(2);
        let mut s = Stream::default();
        let mut losses = LossTally::default();
        s.receive(&mut l, 0, &episode()).unwrap();
        assert!(!s.owes());
        assert_eq!(s.train(&mut l, 10, &mut losses).unwrap(), 0);
        s.receive(&mut l, 0, &episode()).unwrap();
        assert!(s.owes());
        assert_eq!(s.train(&mut l, 3, &mut losses).unwrap(), 3);
        assert_eq!(l.cycle_step(), 3);
        s.receive(&mut l, 1, &episode()).unwrap();
        assert_eq!(s.train(&mut l, 3, &mut losses).unwrap(), 1);
        assert!(!s.owes());
        assert_eq!(
            l.agent().calls,
            [
                "observe 0",
                "observe 0",
                "step 0",
                "step 0",
                "step 0",
                "observe 1",
                "step 1",
                "end"
            ]
        );
        assert_eq!((losses.steps, l.steps().1), (4, 4));
    }

    /// Buffers may train another of the agent's tasks (a new aimer).
    #[test]
    fn a_buffer_trains_the_aimer_it_is_given() {
        let mut l = learner(1).with_aimers(vec![3]);
        let mut s = Stream::default();
        for _ in 0..2 {
            s.receive(&mut l, 0, &episode()).unwrap();
        }
        s.train(&mut l, 1, &mut LossTally::default()).unwrap();
        assert_eq!(l.agent().calls, ["observe 3", "observe 3", "step 3"]);
    }
}

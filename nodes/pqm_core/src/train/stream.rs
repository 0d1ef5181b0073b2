//! Episodes pushed as they come (trainer_node's transition stream) on the
//! same [`Learner`] and cycle as [`super::Trainer::run_epoch`]: each
//! training episode is stored and observed at once; once a cycle's
//! [`Schedule::episodes_per_cycle`](super::Schedule) episodes have come,
//! its optimisation steps are owed and taken a slice at a time between
//! arrivals (so new episodes are taken up promptly), then the cycle ends
//! (the target update), as an offline cycle does.

use super::{Learner, LossTally, Score};
use crate::agent::Agent;
use crate::curve::EpochRecord;
use crate::replay::Episode;
use crate::Result;
use serde::{Deserialize, Serialize};

/// Where a stream of episodes stands in its cycles and epochs (what a
/// checkpoint keeps beside the learner's turn in the cycle,
/// [`Learner::cycle_step`]). An epoch is
/// [`Schedule::cycles_per_epoch`](super::Schedule) cycles trained; its
/// record is closed by [`Stream::close_epoch`] with the score of the test
/// episodes that came meanwhile.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Stream {
    /// Training episodes stored towards the next cycle.
    pub in_cycle: usize,
    /// Cycles whose episodes have all come, not yet trained and ended.
    pub owed_cycles: usize,
    /// Cycles trained and ended in the current epoch.
    #[serde(default)]
    pub cycles_in_epoch: usize,
    /// The current epoch's optimisation losses.
    #[serde(default)]
    pub losses: LossTally,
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
    pub fn train<A: Agent>(&mut self, learner: &mut Learner<A>, max: usize) -> Result<usize> {
        let mut taken = 0;
        while taken < max && self.owed_cycles > 0 {
            taken += learner.optimise(max - taken, &mut self.losses)?;
            if learner.cycle_trained() {
                learner.end_cycle()?;
                self.owed_cycles -= 1;
                self.cycles_in_epoch += 1;
            }
        }
        Ok(taken)
    }

    /// Whether the current epoch's cycles are all trained.
    pub fn epoch_done<A: Agent>(&self, learner: &Learner<A>) -> bool {
        self.cycles_in_epoch >= learner.schedule().cycles_per_epoch
    }

    /// Closes the epoch with `score` (of the test episodes that came
    /// during it): its record, with the epoch's mean losses.
    pub fn close_epoch<A: Agent>(&mut self, learner: &mut Learner<A>, score: Score) -> EpochRecord {
        let record = learner.close_epoch(score, &self.losses);
        self.cycles_in_epoch = 0;
        self.losses = LossTally::default();
        record
    }

    /// Forgets the owed steps (training stopped: the weights are held).
    pub fn stop(&mut self) {
        self.in_cycle = 0;
        self.owed_cycles = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::StepLosses;
    use crate::checkpoint::{LoadError, TensorMap};
    use crate::replay::ReplayBuffer;
    use crate::train::{fixtures, Progress, Schedule};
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
        let schedule = Schedule {
            cycles_per_epoch: 1,
            episodes_per_cycle: 2,
            opt_steps_per_cycle: 4,
        };
        Learner::new(
            Recorder::default(),
            fixtures::buffers(tasks),
            fixtures::plan(schedule, 0, tasks),
            Progress::new(1),
        )
    }

    /// A cycle is its episodes, then its steps (a slice at a time, the
    /// tasks in turn, a task without episodes passing its turn on), then
    /// the target update: the offline cycle's order.
    #[test]
    fn a_cycle_trains_after_its_episodes_and_ends_after_its_steps() {
        let mut l = learner(2);
        let mut s = Stream::default();
        s.receive(&mut l, 0, &fixtures::episode()).unwrap();
        assert!(!s.owes());
        assert_eq!(s.train(&mut l, 10).unwrap(), 0);
        s.receive(&mut l, 0, &fixtures::episode()).unwrap();
        assert!(s.owes());
        assert_eq!(s.train(&mut l, 3).unwrap(), 3);
        assert_eq!(l.cycle_step(), 3);
        assert!(!s.epoch_done(&l));
        s.receive(&mut l, 1, &fixtures::episode()).unwrap();
        assert_eq!(s.train(&mut l, 3).unwrap(), 1);
        assert!(!s.owes());
        assert!(s.epoch_done(&l), "one cycle an epoch");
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
        assert_eq!((s.losses.steps, l.steps().1), (4, 4));
        let score = Score {
            success_rate: 0.5,
            median_time_to_goal: 3.0,
        };
        let record = s.close_epoch(&mut l, score);
        assert_eq!(
            (record.epoch, record.opt_steps, record.success_rate),
            (1, 4, 0.5)
        );
        assert_eq!((s.cycles_in_epoch, s.losses.steps), (0, 0));
        assert_eq!(l.records(), &[record]);
    }

    /// Buffers may train another of the agent's tasks (a new aimer).
    #[test]
    fn a_buffer_trains_the_aimer_it_is_given() {
        let mut l = learner(1).with_aimers(vec![3]);
        let mut s = Stream::default();
        for _ in 0..2 {
            s.receive(&mut l, 0, &fixtures::episode()).unwrap();
        }
        s.train(&mut l, 1).unwrap();
        assert_eq!(l.agent().calls, ["observe 3", "observe 3", "step 3"]);
    }
}

//! Collecting ahead: one run on two cores. Each cycle's episodes are
//! collected on a second thread while the cycle before takes its
//! optimisation steps ([`Trainer::collecting_ahead`]), a fixed one-cycle
//! lag, so the run stays a function of its seed and resumes exactly.

use super::{Collected, EpisodeSource, Exploration, LossTally, Trainer};
use crate::agent::Agent;
use crate::Result;
use rand_chacha::ChaCha8Rng;

/// What collecting ahead needs: a second learner of the same make that
/// acts (its weights copied from the learning one each cycle), and the
/// seed of the collection's own random streams.
pub(super) struct Ahead<A> {
    actor: A,
    seed: u64,
}

/// Mixed into a run's seed for the streams of episodes collected ahead
/// (one per cycle, see [`ahead_rng`]).
const AHEAD_SEED_MASK: u64 = 0xc011_ec7a_4ead_c011;

/// The random stream of the episodes collected for cycle `cycle` (counted
/// over the whole run from 0) of a run of `seed` collecting ahead: a
/// function of the two alone, so a resumed run draws what the
/// uninterrupted one would have whatever thread ran before.
fn ahead_rng(seed: u64, cycle: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ AHEAD_SEED_MASK);
    rng.set_stream(cycle);
    rng
}

/// `n` training episodes of every task of `source`, acting with `agent`
/// (the episodes of one cycle collected ahead: all tasks with one copy).
fn collect_tasks<A: Agent, S: EpisodeSource<A>>(
    source: &mut S,
    agent: &A,
    n: usize,
    exploration: &Exploration<A>,
    mut rng: ChaCha8Rng,
) -> Result<Vec<Collected>> {
    (0..source.tasks().len())
        .map(|k| source.collect(agent, k, n, exploration, &mut rng))
        .collect()
}

impl<A: Agent, S: EpisodeSource<A> + Send> Trainer<A, S> {
    /// The same trainer collecting ahead, on two cores: each cycle's
    /// episodes are collected on a second thread while the cycle before
    /// takes its optimisation steps, acting with `actor` (a learner of the
    /// same make, its weights copied from the learning one as that cycle
    /// starts: one cycle older than the sequential schedule's) and drawing
    /// from streams of `seed` and the cycle alone ([`ahead_rng`]); an
    /// epoch's first cycle collects before any step. Reproducible from the
    /// seed whatever the threads' timing, and resumable exactly at every
    /// epoch; not the sequential schedule's numbers.
    pub fn collecting_ahead(mut self, actor: A, seed: u64) -> Self {
        self.ahead = Some(Ahead { actor, seed });
        self
    }

    /// An epoch's cycles collecting ahead ([`Trainer::collecting_ahead`]):
    /// cycle `c` stores the episodes collected for it, copies the weights
    /// into the acting copy, and optimises while a second thread collects
    /// cycle `c + 1`'s episodes with that copy (the epoch's last cycle
    /// collects none).
    pub(super) fn cycles_ahead(&mut self, losses: &mut LossTally) -> Result<()> {
        let cycles = self.learner.plan.schedule.cycles_per_epoch;
        let first = (self.learner.progress.epoch * cycles) as u64;
        let mut next = self.collect_ahead(first, None)?;
        for c in 1..=cycles {
            self.store_collected(std::mem::take(&mut next))?;
            let upcoming = (c < cycles).then_some(first + c as u64);
            let training = self.learner.has_episodes();
            next = match upcoming {
                Some(cycle) => self.collect_ahead(cycle, training.then_some(&mut *losses))?,
                None if training => {
                    self.learner.train_cycle(losses)?;
                    Vec::new()
                }
                None => Vec::new(),
            };
        }
        Ok(())
    }

    /// Copies the learner's weights into the acting copy, then collects the
    /// episodes of `cycle` with it: here, or (`training`) on a second
    /// thread while this one trains the current cycle.
    fn collect_ahead(
        &mut self,
        cycle: u64,
        training: Option<&mut LossTally>,
    ) -> Result<Vec<Collected>> {
        let ahead = self.ahead.as_mut().expect("collecting ahead");
        let weights: crate::checkpoint::TensorMap =
            self.learner.agent.weights()?.into_iter().collect();
        ahead.actor.load_weights(&weights).map_err(|e| {
            crate::CoreError::Config(format!(
                "collecting ahead: the acting copy does not take the learner's weights: {e}"
            ))
        })?;
        let n = self.learner.plan.schedule.episodes_per_cycle;
        let exploration = self.learner.plan.exploration.clone();
        let rng = ahead_rng(ahead.seed, cycle);
        let (actor, source, learner) = (&mut ahead.actor, &mut self.source, &mut self.learner);
        let Some(losses) = training else {
            return collect_tasks(source, actor, n, &exploration, rng);
        };
        std::thread::scope(|scope| {
            // `&mut`: the copy is the thread's alone (an `Agent` is `Send`).
            let collector =
                scope.spawn(move || collect_tasks(source, &*actor, n, &exploration, rng));
            let trained = learner.train_cycle(losses);
            let collected = collector.join().expect("the collecting thread panicked");
            trained.and(collected)
        })
    }

    /// Stores one cycle's episodes, task by task (counted, observed).
    fn store_collected(&mut self, collected: Vec<Collected>) -> Result<()> {
        for (k, got) in collected.iter().enumerate() {
            self.learner.store_collected(k, got)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::{EpsilonGreedy, StepLosses};
    use crate::checkpoint::{LoadError, TensorMap};
    use crate::replay::{Episode, ReplayBuffer};
    use crate::train::{fixtures, Progress, Schedule, Score};
    use candle_core::{Device, Tensor};
    use rand::Rng;

    /// A learner whose weights are the number of steps it has taken.
    #[derive(Default)]
    struct Counting {
        steps: u32,
    }

    impl Agent for Counting {
        type Action = usize;
        fn act(&self, _task: usize, _states: &[f32], _goals: &[f32]) -> Result<Vec<usize>> {
            Ok(Vec::new())
        }
        fn observe(&mut self, _task: usize, _episode: &Episode) -> Result<()> {
            Ok(())
        }
        fn train_step(
            &mut self,
            _task: usize,
            _buffer: &ReplayBuffer,
            _rng: &mut ChaCha8Rng,
        ) -> Result<StepLosses> {
            self.steps += 1;
            Ok(StepLosses::default())
        }
        fn end_cycle(&mut self) -> Result<()> {
            Ok(())
        }
        fn weights(&self) -> Result<Vec<(String, Tensor)>> {
            let t = Tensor::new(&[self.steps], &Device::Cpu)?;
            Ok(vec![("steps".into(), t)])
        }
        fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
            Ok(Vec::new())
        }
        fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
            self.steps = map["steps"].to_vec1::<u32>().map_err(LoadError::from)?[0];
            Ok(())
        }
        fn load_optimizer_state(&mut self, _: &TensorMap) -> std::result::Result<(), LoadError> {
            Ok(())
        }
    }

    /// A source that notes, per collection, the weights it acted with and
    /// its stream's first draw.
    #[derive(Default)]
    struct Noting {
        seen: Vec<(u32, u64)>,
    }

    impl EpisodeSource<Counting> for Noting {
        fn tasks(&self) -> Vec<Option<String>> {
            vec![None]
        }
        fn collect(
            &mut self,
            agent: &Counting,
            _task: usize,
            n: usize,
            _exploration: &EpsilonGreedy,
            rng: &mut ChaCha8Rng,
        ) -> Result<Collected> {
            self.seen.push((agent.steps, rng.random()));
            Ok(Collected {
                episodes: vec![fixtures::episode(); n],
                dropped: 0,
                env_steps: 2 * n as u64,
            })
        }
        fn test(&mut self, _: &Counting, _: usize, _: usize, _: &mut ChaCha8Rng) -> Result<Score> {
            Ok(Score {
                success_rate: 0.0,
                median_time_to_goal: 2.0,
            })
        }
    }

    /// A trainer of 4 cycles an epoch, one optimisation step a cycle.
    fn trainer() -> Trainer<Counting, Noting> {
        let schedule = Schedule {
            cycles_per_epoch: 4,
            episodes_per_cycle: 1,
            opt_steps_per_cycle: 1,
        };
        Trainer::new(
            Counting::default(),
            Noting::default(),
            fixtures::buffers(1),
            fixtures::plan(schedule, 1, 1),
            Progress::new(1),
        )
    }

    fn weights_seen(t: &Trainer<Counting, Noting>) -> Vec<u32> {
        t.source.seen.iter().map(|s| s.0).collect()
    }

    /// Sequentially a cycle's episodes act with the weights of every step
    /// before it; collected ahead, with those of all but the last cycle's
    /// (an epoch's first cycle alone has no lag), whatever the threads do.
    #[test]
    fn collecting_ahead_acts_with_weights_one_cycle_older() {
        let mut sequential = trainer();
        sequential.run_epoch().unwrap();
        assert_eq!(weights_seen(&sequential), [0, 1, 2, 3]);
        let mut ahead = trainer().collecting_ahead(Counting::default(), 1);
        for _ in 0..2 {
            ahead.run_epoch().unwrap();
        }
        assert_eq!(weights_seen(&ahead), [0, 0, 1, 2, 4, 4, 5, 6]);
        assert_eq!(ahead.steps(), (16, 8), "every episode and step counted");
        let draws: Vec<u64> = ahead.source.seen.iter().map(|s| s.1).collect();
        let expected: Vec<u64> = (0..8).map(|c| ahead_rng(1, c).random()).collect();
        assert_eq!(draws, expected, "cycle c draws from stream c of the seed");
        let mut distinct = draws.clone();
        distinct.dedup();
        assert_eq!(distinct.len(), 8, "each cycle a stream of its own");
    }
}

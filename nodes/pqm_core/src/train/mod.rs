//! The one training loop (ALGORITHM.md), for every learner and every
//! source of episodes, in the manner of stable-baselines3's `learn()`:
//! an epoch is [`Schedule::cycles_per_epoch`] cycles; a cycle collects
//! [`Schedule::episodes_per_cycle`] episodes of every task from an
//! [`EpisodeSource`] (stored in the task's HER replay, observed by the
//! learner), takes [`Schedule::opt_steps_per_cycle`] optimisation steps
//! shared among the tasks, then ends the cycle ([`Agent::end_cycle`]: the
//! target update). After each epoch, greedy test episodes measure success
//! and time to goal. Bit-flip is 1 x 16 x 40, Fetch 50 x N x 40.
//!
//! What differs between runs is data, not code: the learner (an
//! [`Agent`]), its action space's exploration (a value the loop applies),
//! the schedule, and where episodes come from (local environments,
//! [`local::LocalEnvs`]). [`bitflip`] and [`crate::continuous::trainer`]
//! build trainers from their configurations and own the run folders. A
//! run may collect ahead instead (`ahead`: the next cycle's episodes on a
//! second thread while this one optimises, one cycle's lag).

mod ahead;
pub mod bitflip;
#[cfg(test)]
mod fixtures;
pub mod local;
pub mod stream;

use crate::agent::{Agent, PolicyAction};
use crate::curve::EpochRecord;
use crate::replay::{Episode, ReplayBuffer};
use crate::Result;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::time::Instant;

pub use bitflip::{load_agent, AnyAgent, BitFlipTrainer};

/// How an epoch is divided (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    pub cycles_per_epoch: usize,
    /// Episodes of every task per cycle, run side by side.
    pub episodes_per_cycle: usize,
    /// Optimisation steps per cycle, shared among the tasks.
    pub opt_steps_per_cycle: usize,
}

/// The exploration of an agent's action space.
pub type Exploration<A> = <<A as Agent>::Action as PolicyAction>::Exploration;

/// Everything that fixes how a run trains, beside its learner and its
/// source of episodes.
#[derive(Debug, Clone)]
pub struct Plan<X> {
    pub schedule: Schedule,
    /// How training episodes explore.
    pub exploration: X,
    /// Greedy test episodes of every task after each epoch.
    pub test_episodes: usize,
    /// The order in which one round of optimisation steps visits the
    /// tasks (`0, 1, .., tasks - 1`: one step each in turn).
    pub turn_order: Vec<usize>,
}

/// Episodes of one task collected for a cycle.
#[derive(Debug, Default)]
pub struct Collected {
    pub episodes: Vec<Episode>,
    /// Episodes thrown away (the simulation became unstable), never stored.
    pub dropped: u64,
    /// Environment steps taken.
    pub env_steps: u64,
}

/// Greedy test episodes' success rate and median time to goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Score {
    pub success_rate: f64,
    pub median_time_to_goal: f64,
}

/// Where a trainer's episodes come from.
pub trait EpisodeSource<A: Agent> {
    /// The tasks, first aimer first: a name each, or one `None` (the
    /// environment's own single task).
    fn tasks(&self) -> Vec<Option<String>>;
    /// `n` training episodes of `task`, acting with `agent` and exploring
    /// as `exploration` says, drawing from `rng`.
    fn collect(
        &mut self,
        agent: &A,
        task: usize,
        n: usize,
        exploration: &Exploration<A>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Collected>;
    /// `n` greedy test episodes of `task` (never stored, not counted as
    /// environment steps), drawing from `rng`.
    fn test(&mut self, agent: &A, task: usize, n: usize, rng: &mut ChaCha8Rng) -> Result<Score>;
}

/// Success on one task's test episodes after an epoch (runs of several
/// tasks; the epoch's `success_rate` is their mean).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRecord {
    pub epoch: usize,
    pub task: String,
    pub success_rate: f64,
    pub median_time_to_goal: f64,
}

/// Counters, RNG streams and curves of a run: with the learner's and the
/// replay's tensors, what exact resume restores (each run folder's format
/// writes them in its own metadata).
#[derive(Debug, Clone)]
pub struct Progress {
    pub epoch: usize,
    pub env_steps: u64,
    pub opt_steps: u64,
    pub dropped_episodes: u64,
    /// Wall time of the epochs run so far (as saved: before a resume).
    pub wall_s: f64,
    pub rng: ChaCha8Rng,
    pub test_rng: ChaCha8Rng,
    pub records: Vec<EpochRecord>,
    pub task_records: Vec<TaskRecord>,
}

impl Progress {
    /// A fresh run of `seed`: the training stream seeded with it, the test
    /// stream with it and a fixed mask.
    pub fn new(seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            epoch: 0,
            env_steps: 0,
            opt_steps: 0,
            dropped_episodes: 0,
            wall_s: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            test_rng: ChaCha8Rng::seed_from_u64(seed ^ 0x7e57_7e57_7e57_7e57),
            records: Vec::new(),
            task_records: Vec::new(),
        }
    }
}

/// Sums of optimisation steps' losses (an epoch's, averaged into its
/// [`EpochRecord`]).
#[derive(Debug, Default, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LossTally {
    pub value: f64,
    pub aimer: f64,
    pub actor: f64,
    pub steps: usize,
}

/// The learning half of every run, whatever brings its episodes: a
/// learner, one replay buffer per task, the plan and the run's progress.
/// Episodes are stored ([`Learner::store`]), optimisation steps taken in
/// turn ([`Learner::optimise`]) and cycles ended ([`Learner::end_cycle`])
/// here alone: by [`Trainer::run_epoch`] for episodes it collects, and by
/// [`stream::Stream`] for episodes pushed as they come (trainer_node).
pub struct Learner<A: Agent> {
    agent: A,
    /// One per task, in the source's task order.
    buffers: Vec<ReplayBuffer>,
    /// The learner's task (aimer) of each buffer: `0, 1, ..` unless
    /// [`Learner::with_aimers`] says otherwise.
    aimers: Vec<usize>,
    plan: Plan<Exploration<A>>,
    progress: Progress,
    started: Instant,
    /// Turns of the current cycle taken so far (see [`Learner::optimise`]).
    cycle_step: usize,
}

impl<A: Agent> Learner<A> {
    /// A learner of `agent` with one buffer per task, starting from
    /// `progress` (a fresh run's, or a saved one).
    pub fn new(
        agent: A,
        buffers: Vec<ReplayBuffer>,
        plan: Plan<Exploration<A>>,
        progress: Progress,
    ) -> Self {
        let aimers = (0..buffers.len()).collect();
        Self {
            agent,
            buffers,
            aimers,
            plan,
            progress,
            started: Instant::now(),
            cycle_step: 0,
        }
    }

    /// The same learner, buffer `k` training the agent's task `aimers[k]`
    /// (a new task's aimer added to a trained agent).
    pub fn with_aimers(mut self, aimers: Vec<usize>) -> Self {
        debug_assert_eq!(aimers.len(), self.buffers.len());
        self.aimers = aimers;
        self
    }

    /// The learner.
    pub fn agent(&self) -> &A {
        &self.agent
    }

    /// The learner, to change (a transfer before the first epoch).
    pub fn agent_mut(&mut self) -> &mut A {
        &mut self.agent
    }

    /// How training episodes explore.
    pub fn exploration(&self) -> &Exploration<A> {
        &self.plan.exploration
    }

    /// How an epoch is divided.
    pub fn schedule(&self) -> Schedule {
        self.plan.schedule
    }

    /// The replay buffers, one per task.
    pub fn buffers(&self) -> &[ReplayBuffer] {
        &self.buffers
    }

    /// The learner and the replay buffers, to restore together.
    pub fn agent_and_buffers_mut(&mut self) -> (&mut A, &mut [ReplayBuffer]) {
        (&mut self.agent, &mut self.buffers)
    }

    /// Counters, RNG streams and curves as a checkpoint saves them (wall
    /// time up to now).
    pub fn progress(&self) -> Progress {
        Progress {
            wall_s: self.wall_s(),
            ..self.progress.clone()
        }
    }

    /// Continues from saved progress.
    pub fn restore(&mut self, progress: Progress) {
        self.progress = progress;
        self.started = Instant::now();
    }

    /// Turns of the current cycle taken (a checkpoint between a cycle's
    /// optimisation steps keeps it).
    pub fn cycle_step(&self) -> usize {
        self.cycle_step
    }

    /// Continues a cycle after `step` of its turns (a saved position).
    pub fn restore_cycle_step(&mut self, step: usize) {
        self.cycle_step = step;
    }

    /// Epochs completed.
    pub fn epoch(&self) -> usize {
        self.progress.epoch
    }

    /// The curve so far (a resumed run's includes the epochs before).
    pub fn records(&self) -> &[EpochRecord] {
        &self.progress.records
    }

    /// Per task, its success after each epoch (runs of several tasks).
    pub fn task_records(&self) -> &[TaskRecord] {
        &self.progress.task_records
    }

    /// Environment and optimisation steps taken so far.
    pub fn steps(&self) -> (u64, u64) {
        (self.progress.env_steps, self.progress.opt_steps)
    }

    /// Episodes dropped because the simulation became unstable.
    pub fn dropped_episodes(&self) -> u64 {
        self.progress.dropped_episodes
    }

    /// The figures of a run's closing line after its last epoch `last`
    /// (`pqm train` prints them after the run's name; scripts read the
    /// `key=value` pairs): one place for every family, so a figure added
    /// here is on every run's last line.
    pub fn closing_line(&self, last: &EpochRecord) -> String {
        let p = &self.progress;
        format!(
            "final success_rate={:.3} median_time_to_goal={:.1} env_steps={} opt_steps={} wall_s={:.1} dropped_episodes={}",
            last.success_rate,
            last.median_time_to_goal,
            p.env_steps,
            p.opt_steps,
            last.wall_s,
            p.dropped_episodes
        )
    }

    /// Wall time of the run, including the epochs before a resume.
    fn wall_s(&self) -> f64 {
        self.progress.wall_s + self.started.elapsed().as_secs_f64()
    }

    /// Stores a training episode of `task` in its replay and lets the
    /// learner observe it (its normalisers).
    pub fn store(&mut self, task: usize, episode: &Episode) -> Result<()> {
        self.buffers[task].push(episode);
        self.agent.observe(self.aimers[task], episode)
    }

    /// Stores episodes of `task` collected for a cycle and counts their
    /// environment steps and dropped episodes.
    fn store_collected(&mut self, task: usize, got: &Collected) -> Result<()> {
        self.progress.env_steps += got.env_steps;
        self.progress.dropped_episodes += got.dropped;
        for ep in &got.episodes {
            self.store(task, ep)?;
        }
        Ok(())
    }

    /// Stores a training episode without the learner observing it (held
    /// weights stay as they were tested, normalisers included).
    pub fn store_only(&mut self, task: usize, episode: &Episode) {
        self.buffers[task].push(episode);
    }

    /// Up to `steps` of the current cycle's optimisation steps (at most
    /// what is left of its [`Schedule::opt_steps_per_cycle`]), the tasks
    /// taking turns in the plan's order; a turn whose task has no stored
    /// episode yet goes to the next task in the order that has one.
    /// Returns the turns taken.
    pub fn optimise(&mut self, steps: usize, losses: &mut LossTally) -> Result<usize> {
        let left = self
            .plan
            .schedule
            .opt_steps_per_cycle
            .saturating_sub(self.cycle_step);
        let order = &self.plan.turn_order;
        let turns = steps.min(left);
        for _ in 0..turns {
            let step = self.cycle_step;
            self.cycle_step += 1;
            let ready = (0..order.len())
                .map(|j| order[(step + j) % order.len()])
                .find(|&task| self.buffers[task].episodes() > 0);
            let Some(task) = ready else {
                continue;
            };
            let l = self.agent.train_step(
                self.aimers[task],
                &self.buffers[task],
                &mut self.progress.rng,
            )?;
            losses.value += f64::from(l.value);
            losses.aimer += f64::from(l.aimer);
            losses.actor += f64::from(l.actor);
            losses.steps += 1;
            self.progress.opt_steps += 1;
        }
        Ok(turns)
    }

    /// Whether the current cycle's optimisation steps are all taken.
    pub fn cycle_trained(&self) -> bool {
        self.cycle_step >= self.plan.schedule.opt_steps_per_cycle
    }

    /// Counts environment steps taken for the episodes stored (pushed
    /// episodes: their simulators took them).
    pub fn count_env_steps(&mut self, steps: u64) {
        self.progress.env_steps += steps;
    }

    /// Closes an epoch: its record (the score of its test episodes, the
    /// mean losses of its optimisation steps `losses`) is appended to the
    /// curve and returned. The one place an [`EpochRecord`] is made.
    pub fn close_epoch(&mut self, score: Score, losses: &LossTally) -> EpochRecord {
        let wall_s = self.wall_s();
        let progress = &mut self.progress;
        progress.epoch += 1;
        let k = losses.steps.max(1) as f64;
        let record = EpochRecord {
            epoch: progress.epoch,
            env_steps: progress.env_steps,
            opt_steps: progress.opt_steps,
            success_rate: score.success_rate,
            median_time_to_goal: score.median_time_to_goal,
            value_loss: losses.value / k,
            aimer_loss: losses.aimer / k,
            actor_loss: losses.actor / k,
            wall_s,
        };
        self.progress.records.push(record);
        record
    }

    /// Continues the curve of a run restarted without its progress saved
    /// (trainer_node: its `curve.csv`).
    pub fn restore_records(&mut self, records: Vec<EpochRecord>) {
        self.progress.epoch = records.len();
        self.progress.records = records;
    }

    /// Whether any task has an episode stored (a cycle trains only then).
    fn has_episodes(&self) -> bool {
        self.buffers.iter().any(|b| b.episodes() > 0)
    }

    /// A whole cycle's optimisation steps, then its end.
    fn train_cycle(&mut self, losses: &mut LossTally) -> Result<()> {
        self.optimise(self.plan.schedule.opt_steps_per_cycle, losses)?;
        self.end_cycle()
    }

    /// Ends the cycle: the learner's target update.
    pub fn end_cycle(&mut self) -> Result<()> {
        self.cycle_step = 0;
        self.agent.end_cycle()
    }

    /// One optimisation step on task 0's replay (for benchmarks).
    pub fn train_step(&mut self) -> Result<()> {
        self.agent
            .train_step(self.aimers[0], &self.buffers[0], &mut self.progress.rng)?;
        Ok(())
    }
}

/// One training run whose episodes a source brings: the [`Learner`] and
/// its [`EpisodeSource`] (the learner's methods are the trainer's).
pub struct Trainer<A: Agent, S: EpisodeSource<A>> {
    learner: Learner<A>,
    source: S,
    /// Set: the cycles collect ahead ([`Trainer::collecting_ahead`]).
    ahead: Option<ahead::Ahead<A>>,
}

impl<A: Agent, S: EpisodeSource<A>> std::ops::Deref for Trainer<A, S> {
    type Target = Learner<A>;
    fn deref(&self) -> &Learner<A> {
        &self.learner
    }
}

impl<A: Agent, S: EpisodeSource<A>> std::ops::DerefMut for Trainer<A, S> {
    fn deref_mut(&mut self) -> &mut Learner<A> {
        &mut self.learner
    }
}

impl<A: Agent, S: EpisodeSource<A> + Send> Trainer<A, S> {
    /// A trainer of `agent` on `source`'s episodes, one buffer per task of
    /// the source, starting from `progress` (a fresh run's, or a saved one).
    pub fn new(
        agent: A,
        source: S,
        buffers: Vec<ReplayBuffer>,
        plan: Plan<Exploration<A>>,
        progress: Progress,
    ) -> Self {
        debug_assert_eq!(buffers.len(), source.tasks().len());
        Self {
            learner: Learner::new(agent, buffers, plan, progress),
            source,
            ahead: None,
        }
    }

    /// The tasks, first aimer first (one `None` for a single task).
    pub fn tasks(&self) -> Vec<Option<String>> {
        self.source.tasks()
    }

    /// The source of episodes.
    pub fn source_mut(&mut self) -> &mut S {
        &mut self.source
    }

    /// One epoch: its cycles, then the greedy tests; its record is
    /// appended to the curve and returned.
    pub fn run_epoch(&mut self) -> Result<EpochRecord> {
        let mut losses = LossTally::default();
        if self.ahead.is_some() {
            self.cycles_ahead(&mut losses)?;
        } else {
            self.cycles(&mut losses)?;
        }
        let score = self.evaluate()?;
        let record = self.learner.close_epoch(score, &losses);
        for (task, buffer) in self.source.tasks().iter().zip(&self.learner.buffers) {
            tracing::debug!(
                epoch = record.epoch,
                task = task.as_deref().unwrap_or("-"),
                episodes = buffer.episodes(),
                "replay: stored episodes"
            );
        }
        Ok(record)
    }

    /// An epoch's cycles in turn: collect, store, optimise, end.
    fn cycles(&mut self, losses: &mut LossTally) -> Result<()> {
        let schedule = self.learner.plan.schedule;
        for _ in 0..schedule.cycles_per_epoch {
            let exploration = self.learner.plan.exploration.clone();
            self.collect(schedule.episodes_per_cycle, &exploration)?;
            if self.learner.has_episodes() {
                self.learner.train_cycle(losses)?;
            }
        }
        Ok(())
    }

    /// `n` training episodes of every task, exploring as `exploration`
    /// says: each task's are stored in its replay and observed by the
    /// learner before the next task's are run.
    pub fn collect(&mut self, n: usize, exploration: &Exploration<A>) -> Result<()> {
        let learner = &mut self.learner;
        for k in 0..learner.buffers.len() {
            let got = self.source.collect(
                &learner.agent,
                k,
                n,
                exploration,
                &mut learner.progress.rng,
            )?;
            learner.store_collected(k, &got)?;
        }
        Ok(())
    }

    /// Greedy success rate and median time to goal; of several tasks,
    /// their means, each task's recorded as a [`TaskRecord`] of the coming
    /// epoch.
    pub fn evaluate(&mut self) -> Result<Score> {
        let learner = &mut self.learner;
        let n = learner.plan.test_episodes;
        let tasks = self.source.tasks();
        let mut scores = Vec::with_capacity(tasks.len());
        for k in 0..tasks.len() {
            scores.push(
                self.source
                    .test(&learner.agent, k, n, &mut learner.progress.test_rng)?,
            );
        }
        if let [only] = scores[..] {
            return Ok(only);
        }
        for (task, s) in tasks.iter().zip(&scores) {
            learner.progress.task_records.push(TaskRecord {
                epoch: learner.progress.epoch + 1,
                task: task.clone().unwrap_or_default(),
                success_rate: s.success_rate,
                median_time_to_goal: s.median_time_to_goal,
            });
        }
        let n = scores.len() as f64;
        let mean = |f: fn(&Score) -> f64| scores.iter().fold(0.0, |sum, s| sum + f(s)) / n;
        Ok(Score {
            success_rate: mean(|s| s.success_rate),
            median_time_to_goal: mean(|s| s.median_time_to_goal),
        })
    }
}

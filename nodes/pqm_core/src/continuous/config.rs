//! The configuration of a continuous-control (Fetch) run: the HER
//! baselines' set-up ([`ContinuousTrainConfig::fetch`]), its checks, and
//! what a resumed run may change ([`ResumeOverrides`]).

use super::{ContinuousPqmConfig, DdpgConfig};
use crate::agent::ContinuousAlgo;
use crate::replay::{MovedPriority, ReplayBuffer, ReplayShape};
use crate::{CoreError, Result};
use pqm_envs::{GoalSpace, GraspedStarts};
use serde::{Deserialize, Serialize};

/// Epochs of a Fetch run (the HER baselines' 50).
pub const FETCH_EPOCHS: usize = 50;

/// Reads a file of the PQM's hyper-parameters: YAML of
/// [`ContinuousPqmConfig`]'s fields (those left out at their defaults,
/// unknown ones refused), as `pqm train --pqm-config` and trainer_node's
/// `pqm_config` take it. The error names the file and what is wrong.
pub fn read_pqm_config(path: &std::path::Path) -> Result<ContinuousPqmConfig> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| CoreError::Config(format!("cannot read {}: {e}", path.display())))?;
    serde_norway::from_str(&text).map_err(|e| {
        CoreError::Config(format!(
            "{} is not a PQM configuration: {e}",
            path.display()
        ))
    })
}

/// Everything that defines a continuous-control run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContinuousTrainConfig {
    /// Environment name (`fetch-reach`, `fetch-push`, ...).
    pub env: String,
    pub algo: ContinuousAlgo,
    pub seed: u64,
    pub epochs: usize,
    /// Cycles per epoch (HER baselines: 50).
    pub cycles_per_epoch: usize,
    /// Episodes per cycle, run side by side (one HER-baselines worker: 2).
    pub episodes_per_cycle: usize,
    /// Optimisation steps per cycle (40).
    pub opt_steps_per_cycle: usize,
    /// Greedy test episodes after each epoch.
    pub test_episodes: usize,
    /// Probability of a uniform random action (0.3).
    pub random_eps: f64,
    /// Std of the gaussian action noise (0.2).
    pub noise_eps: f64,
    /// Replay capacity in transitions (1e6).
    pub buffer_size: usize,
    /// HER relabelling ratio (4).
    pub replay_k: f64,
    /// Goal tolerance (Fetch: 0.05 m, Euclidean).
    pub goal_tolerance: f32,
    /// Share of the sampled transitions drawn from episodes whose goal
    /// coordinates moved more than `moved_min_motion` (on Push: the puck
    /// was pushed). 0, the default, samples uniformly as the paper does;
    /// ours, for when the learner's own exploration rarely moves the object.
    #[serde(default)]
    pub moved_share: f64,
    /// How far (goal units, Fetch: metres) an episode's goal coordinates
    /// must get from their start to count as moved (0.05).
    #[serde(default = "default_moved_min_motion")]
    pub moved_min_motion: f32,
    /// Share of training episodes the environment starts with the object
    /// already held (Fetch pick-and-place: the HER paper's exploration
    /// aid; the trainer sets it on every environment it makes, so a
    /// resumed run keeps its own). 0, the default, is the
    /// paper's set-up; test episodes never use it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub grasped_start_share: f64,
    /// The most (m) a grasped start lifts the object above the table:
    /// U(0.02, this). Goals above what the data ever reached are goals the
    /// metric never saw reached (pick-and-place's go up to 0.45 m:
    /// docs/RESULTS.md). 0.10, the default, is what it always was.
    #[serde(
        default = "default_grasped_start_max_lift",
        skip_serializing_if = "is_default_grasped_start_max_lift"
    )]
    pub grasped_start_max_lift: f64,
    /// Collect each cycle's episodes on a second thread while the cycle
    /// before takes its optimisation steps (both cores; the episodes act
    /// with weights one cycle older than the sequential schedule's, and
    /// draw from streams of the seed and the cycle: reproducible and
    /// exactly resumable, not the sequential run's numbers). `false`, the
    /// default, is the HER baselines' sequential schedule.
    #[serde(default, skip_serializing_if = "is_false")]
    pub collect_ahead: bool,
    #[serde(default)]
    pub pqm: ContinuousPqmConfig,
    #[serde(default)]
    pub ddpg: DdpgConfig,
    /// PQM: further tasks (`pick_and_place`, ...), each with its own aimer
    /// on the shared critic and actor, trained on its own simulators'
    /// episodes (the online trainer's `tasks`); their environments share
    /// `env`'s state layout and goal coordinates.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub extra_tasks: Vec<String>,
    /// PQM on one arm serving several tasks: the goal spaces (first aimer
    /// first), each with its own aimer, goal normaliser, environments and
    /// replay on the shared critic and actor. Each cycle runs
    /// `episodes_per_cycle` episodes of every task; optimisation steps go
    /// to the tasks in turn; each epoch tests every task. Empty: the
    /// environment's own task alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tasks: Vec<GoalSpace>,
    /// PQM transfer: the run folder whose metric and actor this run
    /// started from (a record; the weights are taken once, at the start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transferred_from: Option<String>,
    /// Aimers taken over with the transfer, `task=source_task` (a record).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub transferred_aimers: Vec<String>,
    /// PQM with `tasks`: train the aimers alone on the metric and actor as
    /// they start (transferred, [`ContinuousTrainer::transfer_with_aimers`]):
    /// the critic, actor, their targets and the state normaliser never
    /// change (the critic too, unless [`ContinuousPqmConfig::new_task_critic_lr`]
    /// lets it learn on); each task's goal normaliser follows its episodes.
    /// A new task on a trained metric, in one process (the online
    /// trainer's `new_task`).
    #[serde(default, skip_serializing_if = "is_false")]
    pub frozen_metric: bool,
    /// Learning-rate steps taken when the run was resumed
    /// ([`ResumeOverrides::lr`]), oldest first: the run trained with the
    /// algorithm's `adam.lr` as first configured until the first step's
    /// epoch. Empty: one rate throughout.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lr_steps: Vec<LrStep>,
    /// Several tasks: how each cycle's optimisation steps are shared among
    /// them, oldest first (set at the start or stepped when the run is
    /// resumed, [`ResumeOverrides::task_turns`]); the last one applies.
    /// Empty: the tasks take one step each in turn.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub task_turns: Vec<TaskTurns>,
    /// Training episodes come from this recording (a rosbag2 bag of a
    /// suite's `/pqm/transitions`, read by the command line and handed in
    /// with [`ContinuousTrainer::use_recorded`]) instead of rollouts; the
    /// environments run the greedy tests. A record, and what a resumed
    /// run reads again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorded_from: Option<String>,
}

/// From `from_epoch` on, task `k` (in the order of
/// [`ContinuousTrainConfig::tasks`]) takes `turns[k]` of every round of
/// optimisation steps: with turns 1, 3, 6 a cycle's 40 steps go 4, 12, 24
/// to the three tasks, interleaved.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskTurns {
    /// The first epoch trained with these turns (1-based, as in the curve).
    pub from_epoch: usize,
    pub turns: Vec<u32>,
}

/// A change of learning rate in a resumed run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LrStep {
    /// The first epoch trained with `lr` (1-based, as in the curve).
    pub from_epoch: usize,
    pub lr: f64,
}

/// What [`ContinuousTrainer::resume`] may change in a run; the default
/// changes nothing, so the resumed run takes exactly the uninterrupted one's
/// steps.
#[derive(Debug, Clone, Default)]
pub struct ResumeOverrides {
    /// The planned number of epochs.
    pub epochs: Option<usize>,
    /// A new Adam learning rate for every network of the run's algorithm
    /// from the next epoch on (a step down once a run oscillates); the
    /// optimiser moments carry over and the step is recorded in
    /// [`ContinuousTrainConfig::lr_steps`].
    pub lr: Option<f64>,
    /// New optimisation turns for some tasks of a run of several (`(task,
    /// turns)`; tasks not named keep one turn) from the next epoch on,
    /// recorded in [`ContinuousTrainConfig::task_turns`].
    pub task_turns: Option<Vec<(String, u32)>>,
}

impl ResumeOverrides {
    /// `config` as the resumed run trains it from epoch `done + 1` on (the
    /// steps of learning rate and task turns recorded in it).
    pub fn apply(
        &self,
        mut config: ContinuousTrainConfig,
        done: usize,
    ) -> Result<ContinuousTrainConfig> {
        if let Some(n) = self.epochs {
            config.epochs = n;
        }
        if let Some(lr) = self.lr {
            match config.algo {
                ContinuousAlgo::Ddpg => config.ddpg.adam.lr = lr,
                _ => config.pqm.adam.lr = lr,
            }
            config.lr_steps.push(LrStep {
                from_epoch: done + 1,
                lr,
            });
        }
        if let Some(named) = &self.task_turns {
            config.set_task_turns(done + 1, named)?;
        }
        Ok(config)
    }
}

impl ContinuousTrainConfig {
    /// The Fetch preset's defaults, which do not depend on the environment
    /// or the run (FetchReach, PQM, seed 1, no epochs): what `pqm train
    /// --help`, the knobs and the node parameters show as defaults.
    pub fn fetch_defaults() -> Self {
        Self::fetch("fetch-reach", ContinuousAlgo::Pqm, 1, 0)
    }

    /// The HER baselines' Fetch set-up for one worker.
    pub fn fetch(env: &str, algo: ContinuousAlgo, seed: u64, epochs: usize) -> Self {
        Self {
            env: env.into(),
            algo,
            seed,
            epochs,
            cycles_per_epoch: 50,
            episodes_per_cycle: 2,
            opt_steps_per_cycle: 40,
            test_episodes: 10,
            random_eps: 0.3,
            noise_eps: 0.2,
            buffer_size: 1_000_000,
            replay_k: 4.0,
            goal_tolerance: pqm_envs::goal_space::DEFAULT_TOLERANCE as f32,
            moved_share: 0.0,
            moved_min_motion: default_moved_min_motion(),
            grasped_start_share: 0.0,
            grasped_start_max_lift: default_grasped_start_max_lift(),
            collect_ahead: false,
            pqm: ContinuousPqmConfig::default(),
            ddpg: DdpgConfig::default(),
            extra_tasks: Vec::new(),
            tasks: Vec::new(),
            transferred_from: None,
            frozen_metric: false,
            recorded_from: None,
            transferred_aimers: Vec::new(),
            lr_steps: Vec::new(),
            task_turns: Vec::new(),
        }
    }

    /// Shares the optimisation steps among the tasks from `from_epoch` on:
    /// each named task takes its turns per round, the others one. Refused,
    /// naming what is wrong, for a task the run lacks, a task named twice,
    /// 0 turns, or a run of one task.
    pub fn set_task_turns(&mut self, from_epoch: usize, named: &[(String, u32)]) -> Result<()> {
        if self.tasks.len() < 2 {
            return Err(CoreError::Config(
                "task turns share the optimisation steps among several `tasks`; this run has one"
                    .into(),
            ));
        }
        let mut turns = vec![1u32; self.tasks.len()];
        let mut seen = Vec::new();
        for (name, n) in named {
            let Some(k) = self.tasks.iter().position(|t| &t.name == name) else {
                let known: Vec<&str> = self.tasks.iter().map(|t| t.name.as_str()).collect();
                return Err(CoreError::Config(format!(
                    "task turns: `{name}` is not a task of this run (tasks: {})",
                    known.join(", ")
                )));
            };
            if seen.contains(&k) {
                return Err(CoreError::Config(format!(
                    "task turns: `{name}` is named twice"
                )));
            }
            if *n == 0 {
                return Err(CoreError::Config(format!(
                    "task turns: `{name}` = 0 would never train its aimer: allowed >= 1"
                )));
            }
            seen.push(k);
            turns[k] = *n;
        }
        self.task_turns.push(TaskTurns { from_epoch, turns });
        Ok(())
    }

    /// The order in which one round of optimisation steps visits the
    /// `lanes` tasks: every task once, then those with more turns again,
    /// and so on (one turn each: `0, 1, .., lanes - 1`, the plain turn).
    pub fn turn_order(&self, lanes: usize) -> Vec<usize> {
        let turns = match self.task_turns.last() {
            Some(t) if t.turns.len() == lanes => t.turns.clone(),
            _ => vec![1; lanes],
        };
        let rounds = turns.iter().copied().max().unwrap_or(1);
        let mut order = Vec::new();
        for r in 0..rounds {
            order.extend((0..lanes).filter(|&k| turns[k] > r));
        }
        order
    }

    /// This configuration with one aimer, the environment's own task's:
    /// the learner a node or an evaluation serving one task loads a run's
    /// networks into (of a run with an aimer per task, that task's aimer
    /// taken as the first: [`super::pqm::aimer_for`]).
    pub fn one_aimer(&self) -> Self {
        Self {
            tasks: Vec::new(),
            extra_tasks: Vec::new(),
            frozen_metric: false,
            ..self.clone()
        }
    }

    /// The HER replay buffer this configuration describes (capacity,
    /// `replay_k`, the moved-object priority), for episodes of `shape` whose
    /// goals constrain the state coordinates `goal_indices`.
    pub fn replay_buffer(&self, shape: ReplayShape, goal_indices: Vec<usize>) -> ReplayBuffer {
        ReplayBuffer::new(shape, self.buffer_size, self.replay_k, goal_indices).with_moved_priority(
            MovedPriority {
                share: self.moved_share,
                min_motion: self.moved_min_motion,
            },
        )
    }

    /// The grasped starts its training environments make.
    pub fn grasped_starts(&self) -> GraspedStarts {
        GraspedStarts {
            share: self.grasped_start_share,
            max_lift: self.grasped_start_max_lift,
        }
    }

    /// Checks ranges; the error names the field and the allowed range.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, value: String, allowed: &str| {
            Err(CoreError::Config(format!(
                "`{field}` = {value} is out of range: allowed {allowed}"
            )))
        };
        for (field, v) in [
            ("random_eps", self.random_eps),
            ("noise_eps", self.noise_eps),
            ("moved_share", self.moved_share),
            ("grasped_start_share", self.grasped_start_share),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(field, v.to_string(), "0.0..=1.0");
            }
        }
        check_max_lift(self.grasped_start_max_lift)?;
        for (field, v) in [
            ("cycles_per_epoch", self.cycles_per_epoch),
            ("episodes_per_cycle", self.episodes_per_cycle),
            ("test_episodes", self.test_episodes),
        ] {
            if v == 0 {
                return bad(field, "0".into(), ">= 1");
            }
        }
        if !(self.moved_min_motion >= 0.0 && self.moved_min_motion.is_finite()) {
            return bad(
                "moved_min_motion",
                self.moved_min_motion.to_string(),
                "a finite number >= 0",
            );
        }
        for (field, lr) in [
            ("pqm.adam.lr", self.pqm.adam.lr),
            ("ddpg.adam.lr", self.ddpg.adam.lr),
        ] {
            if !(lr > 0.0 && lr <= 1.0) {
                return bad(field, lr.to_string(), "0 < lr <= 1");
            }
        }
        if let Some(m) = self.pqm.max_steps {
            if !(m >= 1.0 && m.is_finite()) {
                return bad(
                    "pqm.max_steps",
                    m.to_string(),
                    "a finite number >= 1 (or absent)",
                );
            }
        }
        if !self.tasks.is_empty() {
            pqm_envs::goal_space::check_goal_spaces(&self.tasks, true)
                .map_err(|e| CoreError::Config(e.to_string()))?;
            if self.algo != ContinuousAlgo::Pqm || !self.extra_tasks.is_empty() {
                return Err(CoreError::Config(
                    "`tasks` (one arm, one aimer per task) needs `algo` = pqm and no `extra_tasks`"
                        .into(),
                ));
            }
        }
        if self.recorded_from.is_some() && !self.tasks.is_empty() {
            return Err(CoreError::Config(
                "`recorded_from` trains a single-task run from recorded episodes; this run has `tasks`".into(),
            ));
        }
        self.check_frozen_metric()?;
        for t in &self.task_turns {
            if t.turns.len() != self.tasks.len() || t.turns.contains(&0) {
                return bad(
                    "task_turns.turns",
                    format!("{:?} (from epoch {})", t.turns, t.from_epoch),
                    "one number >= 1 per task of `tasks`",
                );
            }
        }
        Ok(())
    }

    /// A frozen metric needs the tasks whose aimers it trains, and the
    /// critic's own rate on it means nothing without one.
    fn check_frozen_metric(&self) -> Result<()> {
        if self.frozen_metric && self.tasks.is_empty() {
            return Err(CoreError::Config(
                "`frozen_metric` trains the aimers of `tasks` alone (pqm, `tasks` set); this run has no `tasks`".into(),
            ));
        }
        if self.pqm.new_task_critic_lr > 0.0 && !self.frozen_metric {
            return Err(CoreError::Config(format!(
                "`new_task_critic_lr` = {} is the critic's rate on a frozen metric (`frozen_metric`, \
                 --freeze-metric, a new task); this run trains the whole metric at `adam.lr`",
                self.pqm.new_task_critic_lr
            )));
        }
        Ok(())
    }
}

fn is_false(x: &bool) -> bool {
    !*x
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn default_moved_min_motion() -> f32 {
    0.05
}

/// Refuses a grasped start's most lift out of its range, naming the field.
fn check_max_lift(lift: f64) -> Result<()> {
    if GraspedStarts::allows_max_lift(lift) {
        return Ok(());
    }
    Err(CoreError::Config(format!(
        "`grasped_start_max_lift` = {lift} is out of range: allowed {}",
        GraspedStarts::max_lift_range()
    )))
}

fn default_grasped_start_max_lift() -> f64 {
    pqm_envs::GraspedStarts::DEFAULT_MAX_LIFT
}

fn is_default_grasped_start_max_lift(x: &f64) -> bool {
    *x == default_grasped_start_max_lift()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three_tasks() -> ContinuousTrainConfig {
        let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", ContinuousAlgo::Pqm, 1, 1);
        c.tasks = ["reach", "push", "pick_and_place"]
            .map(|t| pqm_envs::GoalSpace::builtin(t).unwrap())
            .to_vec();
        c
    }

    #[test]
    fn task_turns_share_each_round_of_optimisation_steps_among_the_tasks() {
        let mut c = three_tasks();
        // No turns: one step each in turn, as before turns existed.
        assert_eq!(c.turn_order(3), [0, 1, 2]);
        c.set_task_turns(37, &[("pick_and_place".into(), 6), ("push".into(), 3)])
            .unwrap();
        let order = c.turn_order(3);
        assert_eq!(order, [0, 1, 2, 1, 2, 1, 2, 2, 2, 2]);
        // A cycle's 40 steps: 4, 12, 24.
        let count = |k| (0..40).filter(|&i| order[i % order.len()] == k).count();
        assert_eq!([count(0), count(1), count(2)], [4, 12, 24]);
        assert_eq!(
            c.task_turns,
            [TaskTurns {
                from_epoch: 37,
                turns: vec![1, 3, 6]
            }]
        );
        c.validate().unwrap();
        // The last step applies; the earlier ones stay as the record.
        c.set_task_turns(50, &[]).unwrap();
        assert_eq!(c.turn_order(3), [0, 1, 2]);
        assert_eq!(c.task_turns.len(), 2);
    }

    #[test]
    fn bad_task_turns_are_refused_naming_what_is_wrong() {
        let mut c = three_tasks();
        let err = |c: &mut ContinuousTrainConfig, named: &[(&str, u32)]| {
            let named: Vec<(String, u32)> =
                named.iter().map(|(t, n)| (t.to_string(), *n)).collect();
            c.set_task_turns(1, &named).unwrap_err().to_string()
        };
        let e = err(&mut c, &[("lift", 2)]);
        assert!(
            e.contains("`lift` is not a task of this run")
                && e.contains("reach, push, pick_and_place"),
            "{e}"
        );
        let e = err(&mut c, &[("push", 2), ("push", 3)]);
        assert!(e.contains("`push` is named twice"), "{e}");
        let e = err(&mut c, &[("push", 0)]);
        assert!(e.contains("`push` = 0"), "{e}");
        assert!(c.task_turns.is_empty());
        let mut one = ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 1);
        let e = err(&mut one, &[("push", 2)]);
        assert!(e.contains("several `tasks`"), "{e}");
        // A hand-edited configuration whose turns do not fit its tasks.
        c.task_turns.push(TaskTurns {
            from_epoch: 3,
            turns: vec![1, 2],
        });
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("task_turns.turns") && e.contains("one number >= 1 per task"),
            "{e}"
        );
        c.task_turns.clear();
        c.tasks.clear();
        c.frozen_metric = true;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("`frozen_metric`"), "{e}");
        // The critic's rate on a frozen metric, on a run that trains it all.
        let mut whole = ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 1);
        whole.pqm.new_task_critic_lr = 1e-4;
        let e = whole.validate().unwrap_err().to_string();
        assert!(
            e.contains("`new_task_critic_lr` = 0.0001") && e.contains("frozen metric"),
            "{e}"
        );
    }

    #[test]
    fn max_steps_must_be_a_finite_bound_of_at_least_one_step() {
        let mut c = ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 1);
        c.pqm.max_steps = Some(50.0);
        c.validate().unwrap();
        for bad in [0.5, f32::NAN, f32::INFINITY] {
            c.pqm.max_steps = Some(bad);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("pqm.max_steps"), "{e}");
        }
    }

    #[test]
    fn moved_priority_settings_are_range_checked_by_name() {
        let mut c = ContinuousTrainConfig::fetch("fetch-push", ContinuousAlgo::Pqm, 1, 1);
        c.moved_share = 0.5;
        c.validate().unwrap();
        for bad in [-0.1, 1.5, f64::NAN] {
            c.moved_share = bad;
            let e = c.validate().unwrap_err().to_string();
            assert!(
                e.contains("`moved_share`") && e.contains("0.0..=1.0"),
                "{e}"
            );
        }
        c.moved_share = 0.5;
        for bad in [-0.01, f32::NAN, f32::INFINITY] {
            c.moved_min_motion = bad;
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("`moved_min_motion`"), "{e}");
        }
    }

    #[test]
    fn the_grasped_start_share_is_range_checked_and_kept_in_the_run_config() {
        let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", ContinuousAlgo::Pqm, 1, 1);
        // The paper's set-up writes no such field: older run folders read back.
        let plain = serde_norway::to_string(&c).unwrap();
        assert!(!plain.contains("grasped_start_share"), "{plain}");
        c.grasped_start_share = 0.5;
        c.validate().unwrap();
        let text = serde_norway::to_string(&c).unwrap();
        let back: ContinuousTrainConfig = serde_norway::from_str(&text).unwrap();
        assert_eq!(back.grasped_start_share, 0.5);
        for bad in [-0.1, 1.5, f64::NAN] {
            c.grasped_start_share = bad;
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("`grasped_start_share`"), "{e}");
        }
        // The most lift: written only when not the default, range-checked.
        c.grasped_start_share = 0.5;
        assert!(!text.contains("grasped_start_max_lift"), "{text}");
        c.grasped_start_max_lift = 0.45;
        let text = serde_norway::to_string(&c).unwrap();
        let back: ContinuousTrainConfig = serde_norway::from_str(&text).unwrap();
        assert_eq!(back.grasped_starts(), c.grasped_starts());
        for bad in [0.02, 0.46, f64::NAN] {
            c.grasped_start_max_lift = bad;
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("`grasped_start_max_lift`"), "{e}");
        }
    }
}

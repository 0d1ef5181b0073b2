//! Continuous-control (Fetch) runs on the one training loop
//! ([`crate::train::Trainer`]), as the HER baselines train: an epoch is
//! `cycles_per_epoch` cycles; a cycle runs `episodes_per_cycle` episodes of
//! every task side by side (exploration: a uniform random action with
//! probability `random_eps`, else the policy plus gaussian noise of std
//! `noise_eps`, clipped to [-1, 1]), stores them, takes
//! `opt_steps_per_cycle` optimisation steps, then updates the target
//! networks. After each epoch, greedy test episodes measure the success rate
//! (goal reached at the episode's last step, as the HER baselines) and the
//! median time to goal (first step at which it is reached; never = `T`).
//!
//! Episodes during which the simulation became unstable are dropped (and
//! counted), never stored: the learner never sees such states. The run
//! folder ([`RunFolder`]) holds the weights (serving, transfer), the
//! manifest with the [`ContinuousTrainConfig`], and the resume file
//! (everything exact resume needs, the previous one kept as a fallback).

pub use super::config::{ContinuousTrainConfig, LrStep, ResumeOverrides, TaskTurns};
use super::resume::{load_resume_tensors, resume_tensors, ResumeMeta, RESUME_KEY};
use super::{assemble, ContinuousAgent, EnvFacts};
use crate::agent::{ContinuousAlgo, RandomOrGaussian};
use crate::checkpoint::{CheckpointError, LoadError};
use crate::curve::EpochRecord;
use crate::replay::{Episode, ReplayShape};
use crate::run_folder::{replay_key, to_json, Manifest, RunConfig, RunFolder, Written};
use crate::train::local::{LocalEnvs, SuccessAt};
pub use crate::train::TaskRecord;
use crate::train::{Plan, Progress, Schedule, Score, Trainer};
use crate::{CoreError, Result};
use candle_core::Device;
use pqm_envs::{GoalEnv, GoalSpace};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// Builds one environment instance: of its own task (`None`), or of the
/// arm taking the goals of a given goal space (multi-task runs).
pub type EnvFactory = Box<dyn Fn(Option<&GoalSpace>) -> Result<Box<dyn GoalEnv>> + Send + Sync>;

/// One continuous-control run in progress: its configuration and the one loop.
pub struct ContinuousTrainer {
    config: ContinuousTrainConfig,
    core: Trainer<Box<dyn ContinuousAgent>, LocalEnvs>,
}

/// The configuration of a Fetch run folder (written by `pqm train` or
/// trainer_node: the sizes serving and transfer build their networks
/// with). The error names the file and what is wrong.
pub fn read_run_config(run: &Path) -> Result<ContinuousTrainConfig> {
    Ok(RunFolder::new(run).read_fetch()?)
}

/// The learner `config` (see [`read_run_config`]) describes, with the
/// weights of the run folder `run` (`RUN/model/weights.safetensors`), for
/// environments of `facts` (goals on its `goal_indices`). Of a PQM trained
/// with one aimer per task, `aimer_task`'s aimer is the one loaded (see
/// [`super::pqm::aimer_for`]). Errors name the file and what did not fit.
pub fn load_run_agent(
    run: &Path,
    config: &ContinuousTrainConfig,
    aimer_task: &str,
    facts: &EnvFacts,
    device: &Device,
) -> Result<Box<dyn ContinuousAgent>> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut agent = assemble(&config.one_aimer(), facts, &mut rng, device)?;
    let folder = RunFolder::new(run);
    let mut map = folder.read_weights(device)?;
    let path = folder.weights_path();
    let mismatch = |reason| CoreError::from(CheckpointError::mismatch(&path, reason));
    if config.algo == ContinuousAlgo::Pqm {
        map = super::pqm::aimer_for(&map, aimer_task).map_err(mismatch)?;
    }
    agent.load_weights(&map).map_err(mismatch)?;
    Ok(agent)
}

impl ContinuousTrainer {
    /// A fresh run; `make_env` builds the environments.
    pub fn new(
        config: ContinuousTrainConfig,
        make_env: &EnvFactory,
        device: &Device,
    ) -> Result<Self> {
        config.validate()?;
        let spaces: Vec<Option<&GoalSpace>> = if config.tasks.is_empty() {
            vec![None]
        } else {
            config.tasks.iter().map(Some).collect()
        };
        let n_envs = config.episodes_per_cycle.max(config.test_episodes);
        let mut lanes = Vec::with_capacity(spaces.len());
        for space in &spaces {
            let envs = (0..n_envs)
                .map(|_| {
                    let mut env = make_env(*space)?;
                    env.set_grasped_starts(config.grasped_starts())?;
                    Ok(env)
                })
                .collect::<Result<Vec<_>>>()?;
            lanes.push((space.map(|s| s.name.clone()), envs));
        }
        let facts = EnvFacts::of_env(lanes[0].1[0].as_ref(), &config.env)?;
        let buffers = lanes
            .iter()
            .map(|(_, envs)| {
                let indices = envs[0].task().indices.clone();
                config.replay_buffer(facts.shape_for(indices.len()), indices)
            })
            .collect();
        let mut progress = Progress::new(config.seed);
        let agent = assemble(&config, &facts, &mut progress.rng, device)?;
        let plan = Plan {
            schedule: Schedule {
                cycles_per_epoch: config.cycles_per_epoch,
                episodes_per_cycle: config.episodes_per_cycle,
                opt_steps_per_cycle: config.opt_steps_per_cycle,
            },
            exploration: RandomOrGaussian {
                random_eps: config.random_eps,
                noise_eps: config.noise_eps,
            },
            test_episodes: config.test_episodes,
            turn_order: config.turn_order(lanes.len()),
        };
        let source = LocalEnvs::new(lanes, SuccessAt::LastStep);
        let mut core = Trainer::new(agent, source, buffers, plan, progress);
        if config.collect_ahead {
            // The acting copy's own initial weights are overwritten before
            // it acts: its draws come from a stream of their own, leaving
            // the run's.
            let mut scratch = ChaCha8Rng::seed_from_u64(config.seed);
            let actor = assemble(&config, &facts, &mut scratch, device)?;
            core = core.collecting_ahead(actor, config.seed);
        }
        Ok(Self { config, core })
    }

    /// Continues the run saved in `run` by [`ContinuousTrainer::save`]:
    /// networks, optimiser moments, normalisers, replay buffer, both RNG
    /// streams, counters and the curve so far, so that the resumed run takes
    /// exactly the steps the uninterrupted one would have, unless
    /// `overrides` changes the planned epochs or the learning rate.
    pub fn resume(
        run: &Path,
        overrides: ResumeOverrides,
        make_env: &EnvFactory,
        device: &Device,
    ) -> Result<Self> {
        let folder = RunFolder::new(run);
        let restored = folder.resume_with(&[RESUME_KEY], device, |path, map, _, json| {
            let meta = ResumeMeta::<serde_json::Value>::parse(path, json)?;
            if meta.node.is_some() {
                return Err(CoreError::from(CheckpointError::Corrupt {
                    path: path.to_path_buf(),
                    reason: "a trainer_node checkpoint: restart its trainer_node (parameter `resume`) to continue it".into(),
                }));
            }
            let progress = meta.progress();
            let config = overrides.apply(meta.config, progress.epoch)?;
            let mut trainer = Self::new(config, make_env, device)?;
            trainer
                .restore_tensors(&map)
                .map_err(|reason| CoreError::from(CheckpointError::mismatch(path, reason)))?;
            trainer.core.restore(progress);
            Ok(trainer)
        })?;
        let (_, trainer) = restored.ok_or_else(|| CheckpointError::Missing {
            path: folder.resume_path(),
        })?;
        Ok(trainer)
    }

    /// Trains from `episodes` (recorded elsewhere: a bag of a suite's
    /// transitions, as [`ContinuousTrainConfig::recorded_from`] names it)
    /// in place of rollouts: each cycle takes the next ones in order until
    /// none are left, after which cycles only optimise; the environments
    /// run the greedy tests. A resumed run skips the episodes its
    /// environment-step counter says it took, so it continues exactly. A
    /// single-task run; every episode must have the run's shape (state,
    /// action and goal sizes, episode length) and finite values.
    pub fn use_recorded(&mut self, episodes: Vec<Episode>) -> Result<()> {
        if !self.config.tasks.is_empty() {
            return Err(CoreError::Config(
                "recorded episodes train a single-task run; this run has `tasks`".into(),
            ));
        }
        let facts = EnvFacts::of_env(self.core.source_mut().probe(0), &self.config.env)?;
        let ReplayShape {
            state_dim: d,
            action_dim: a_dim,
            goal_dim: g_dim,
            episode_len: t_len,
        } = facts.shape;
        for (k, e) in episodes.iter().enumerate() {
            let fits = e.states.len() == (t_len + 1) * d
                && e.actions.len() == t_len * a_dim
                && e.goal.len() == g_dim;
            let finite = e
                .states
                .iter()
                .chain(&e.actions)
                .chain(&e.goal)
                .all(|v| v.is_finite());
            if !fits || !finite {
                return Err(CoreError::Config(format!(
                    "recorded episode {k}: {} states / {} actions / {} goal values{}, expected {} / {} / {} for {} ({t_len} steps)",
                    e.states.len(),
                    e.actions.len(),
                    e.goal.len(),
                    if finite { "" } else { ", non-finite values" },
                    (t_len + 1) * d,
                    t_len * a_dim,
                    g_dim,
                    self.config.env
                )));
            }
        }
        let taken = (self.core.steps().0 / t_len as u64) as usize;
        let queue: std::collections::VecDeque<Episode> = episodes.into_iter().skip(taken).collect();
        self.core.source_mut().set_recorded(vec![queue]);
        Ok(())
    }

    /// The replay keys of this run's tasks, in task order.
    fn replay_keys(&self) -> Vec<String> {
        self.core
            .tasks()
            .iter()
            .map(|t| replay_key(t.as_deref()))
            .collect()
    }

    /// Takes networks, optimiser moments and replay from resume tensors.
    fn restore_tensors(
        &mut self,
        map: &crate::checkpoint::TensorMap,
    ) -> std::result::Result<(), LoadError> {
        let keys = self.replay_keys();
        let (agent, buffers) = self.core.agent_and_buffers_mut();
        load_resume_tensors(agent.as_mut(), &keys, buffers, map)
    }

    /// Transfer (paper section 3.2): starts this fresh PQM run from the
    /// metric and actor of `source` (critic, actor, their target networks,
    /// input normalisers: see [`ContinuousAgent::load_metric`]); the aimer
    /// stays fresh and everything is then trained as usual. Refused once
    /// the run has trained, and when the networks do not fit.
    pub fn transfer_from(&mut self, source: &Path) -> Result<()> {
        self.transfer_with_aimers(source, &[])
    }

    /// [`Self::transfer_from`] for a run of several tasks, also taking
    /// aimers: each `(task, source_task)` pair starts this run's `task`
    /// aimer (and its goal normaliser) from the source's `source_task`
    /// aimer (a single-task source's aimer is its environment's task). The
    /// other tasks' goal normalisers start afresh.
    pub fn transfer_with_aimers(
        &mut self,
        source: &Path,
        aimers: &[(String, String)],
    ) -> Result<()> {
        if self.core.epoch() > 0 || self.core.steps().1 > 0 {
            return Err(CoreError::Config(
                "transfer applies to a fresh run, before its first epoch".into(),
            ));
        }
        let folder = RunFolder::new(source);
        let map = folder.read_weights(&Device::Cpu)?;
        let path = folder.weights_path();
        let mismatch = |reason| CoreError::from(CheckpointError::mismatch(&path, reason));
        let tasks = self.core.tasks().len();
        let agent = self.core.agent_mut();
        if self.config.tasks.is_empty() {
            agent.load_metric(&map).map_err(mismatch)?;
        } else {
            // The tasks' goals are not the source's: every goal
            // normaliser starts afresh (or with its aimer, below).
            agent.load_shared(&map).map_err(mismatch)?;
            for k in 0..tasks {
                agent.reset_task_goal_norm(k)?;
            }
        }
        for (task, source_task) in aimers {
            let k = self.task_index(task)?;
            let single = super::pqm::aimer_for(&map, source_task).map_err(mismatch)?;
            self.core
                .agent_mut()
                .load_task_aimer(k, &single)
                .map_err(mismatch)?;
            self.config
                .transferred_aimers
                .push(format!("{task}={source_task}"));
        }
        self.config.transferred_from = Some(source.display().to_string());
        Ok(())
    }

    /// The index of a task of this run; the error lists the run's tasks.
    fn task_index(&self, task: &str) -> Result<usize> {
        self.core
            .tasks()
            .iter()
            .position(|t| t.as_deref() == Some(task))
            .ok_or_else(|| {
                CoreError::Config(format!(
                    "no task `{task}` in this run (its tasks: {})",
                    self.task_names().join(", ")
                ))
            })
    }

    /// The run's task names, first aimer first (empty for a single task).
    pub fn task_names(&self) -> Vec<String> {
        self.core.tasks().into_iter().flatten().collect()
    }

    /// Per task, its success after each epoch (multi-task runs).
    pub fn task_records(&self) -> &[TaskRecord] {
        self.core.task_records()
    }

    /// Epochs completed.
    pub fn epoch(&self) -> usize {
        self.core.epoch()
    }

    /// The curve so far, one record per completed epoch (a resumed run's
    /// includes the epochs before the resume).
    pub fn records(&self) -> &[EpochRecord] {
        self.core.records()
    }

    /// Environment and optimisation steps taken so far.
    pub fn steps(&self) -> (u64, u64) {
        self.core.steps()
    }

    /// The run's configuration.
    pub fn config(&self) -> &ContinuousTrainConfig {
        &self.config
    }

    /// The learner.
    pub fn agent(&self) -> &dyn ContinuousAgent {
        self.core.agent().as_ref()
    }

    /// Episodes dropped because the simulation became unstable.
    pub fn dropped_episodes(&self) -> u64 {
        self.core.dropped_episodes()
    }

    /// The run's closing line ([`crate::train::Learner::closing_line`]).
    pub fn closing_line(&self, last: &EpochRecord) -> String {
        self.core.closing_line(last)
    }

    /// Greedy success rate (at the last step) and median time to goal; of
    /// several tasks, their means, each task's recorded as a
    /// [`TaskRecord`] of the coming epoch.
    pub fn evaluate(&mut self) -> Result<Score> {
        self.core.evaluate()
    }

    /// One epoch.
    pub fn run_epoch(&mut self) -> Result<EpochRecord> {
        self.core.run_epoch()
    }

    /// Writes the run folder `run`: the weights (networks and
    /// normalisers: what serving and transfer read), the manifest, and the
    /// resume file (one atomic file, the previous one kept: networks,
    /// optimiser moments, replay buffers, and in its metadata the
    /// counters, RNG streams and the curve so far).
    pub fn save(&self, run: &Path) -> Result<()> {
        let folder = RunFolder::new(run);
        let agent = self.core.agent().as_ref();
        let resume = resume_tensors(agent, &self.replay_keys(), self.core.buffers())?;
        let meta = ResumeMeta::<()>::new(self.config.clone(), self.core.progress(), None);
        folder.write_resume(&resume, RESUME_KEY, to_json(&meta)?)?;
        folder.write_weights(&agent.weights()?)?;
        let (env_steps, opt_steps) = self.core.steps();
        let written = Written::Train {
            epoch: self.core.epoch(),
            env_steps,
            opt_steps,
            dropped_episodes: self.core.dropped_episodes(),
        };
        folder.write_manifest(
            &Manifest::new(RunConfig::Fetch(self.config.clone()), written),
            "pqm continuous-control run: weights.safetensors (networks, normalisers), resume.safetensors (what --resume continues from)",
        )
    }
}

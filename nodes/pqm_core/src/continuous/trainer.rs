//! The HER baselines' training loop for continuous control (ALGORITHM.md,
//! Fetch): an epoch is `cycles_per_epoch` cycles; a cycle runs
//! `episodes_per_cycle` episodes side by side (exploration: a uniform random
//! action with probability `random_eps`, else the policy plus gaussian noise
//! of std `noise_eps`, clipped to [-1, 1]), stores them, takes
//! `opt_steps_per_cycle` optimisation steps, then updates the target
//! networks. After each epoch, greedy test episodes measure the success rate
//! (goal reached at the episode's last step, as the HER baselines) and the
//! median time to goal (first step at which it is reached; never = `T`).
//!
//! Episodes during which the simulation became unstable are dropped (and
//! counted), never stored: the learner never sees such states.

use super::{ContinuousAgent, ContinuousPqm, ContinuousPqmConfig, Ddpg, DdpgConfig};
use crate::agent::{Algo, GoalTest};
use crate::checkpoint::{
    load_tensors_with_metadata, save_tensors, save_tensors_with_metadata, write_atomic,
    CheckpointError,
};
use crate::curve::{median_time_to_goal, EpochRecord};
use crate::replay::{Episode, MovedPriority, ReplayBuffer, ReplayShape};
use crate::{CoreError, Result};
use candle_core::Device;
use pqm_envs::{Action, ActionSpace, GoalEnv, GoalSpace};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// Everything that defines a continuous-control run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContinuousTrainConfig {
    /// Environment name (`fetch-reach`, `fetch-push`, ...).
    pub env: String,
    pub algo: Algo,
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
    /// change; each task's goal normaliser follows its episodes. A new
    /// task on a trained metric, in one process (the online trainer's
    /// `new_task`).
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

impl ContinuousTrainConfig {
    /// The HER baselines' Fetch set-up for one worker.
    pub fn fetch(env: &str, algo: Algo, seed: u64, epochs: usize) -> Self {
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
            goal_tolerance: 0.05,
            moved_share: 0.0,
            moved_min_motion: default_moved_min_motion(),
            grasped_start_share: 0.0,
            pqm: ContinuousPqmConfig::default(),
            ddpg: DdpgConfig::default(),
            extra_tasks: Vec::new(),
            tasks: Vec::new(),
            transferred_from: None,
            frozen_metric: false,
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
            if self.algo != Algo::Pqm || !self.extra_tasks.is_empty() {
                return Err(CoreError::Config(
                    "`tasks` (one arm, one aimer per task) needs `algo` = pqm and no `extra_tasks`"
                        .into(),
                ));
            }
        }
        if self.frozen_metric && self.tasks.is_empty() {
            return Err(CoreError::Config(
                "`frozen_metric` trains the aimers of `tasks` alone (pqm, `tasks` set); this run has no `tasks`".into(),
            ));
        }
        for t in &self.task_turns {
            if t.turns.len() != self.tasks.len() || t.turns.contains(&0) {
                return bad(
                    "task_turns.turns",
                    format!("{:?} (from epoch {})", t.turns, t.from_epoch),
                    "one number >= 1 per task of `tasks`",
                );
            }
        }
        if self.algo == Algo::Dqn {
            return Err(CoreError::Config(
                "`algo` = dqn needs discrete actions; Fetch takes pqm or ddpg".into(),
            ));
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

/// Builds one environment instance: of its own task (`None`), or of the
/// arm taking the goals of a given goal space (multi-task runs).
pub type EnvFactory = Box<dyn Fn(Option<&GoalSpace>) -> Result<Box<dyn GoalEnv>> + Send + Sync>;

/// The environments and replay buffer of one task of a run.
struct Lane {
    /// The task's name (`None`: the environment's own, single task).
    task: Option<String>,
    envs: Vec<Box<dyn GoalEnv>>,
    buffer: ReplayBuffer,
}

impl Lane {
    /// The resume-file prefix of the lane's replay.
    fn replay_prefix(&self) -> String {
        match &self.task {
            None => "replay".into(),
            Some(t) => format!("replay@{t}"),
        }
    }
}

/// Success on one task's test episodes after an epoch (multi-task runs;
/// the epoch's `success_rate` is their mean).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskRecord {
    pub epoch: usize,
    pub task: String,
    pub success_rate: f64,
    pub median_time_to_goal: f64,
}

/// One continuous-control run in progress.
pub struct ContinuousTrainer {
    config: ContinuousTrainConfig,
    /// One per task (one alone for a single-task run).
    lanes: Vec<Lane>,
    agent: Box<dyn ContinuousAgent>,
    rng: ChaCha8Rng,
    test_rng: ChaCha8Rng,
    action_dim: usize,
    epoch: usize,
    env_steps: u64,
    opt_steps: u64,
    dropped_episodes: u64,
    /// Wall time of the epochs run before a resume.
    wall_before: f64,
    started: Instant,
    records: Vec<EpochRecord>,
    task_records: Vec<TaskRecord>,
}

/// Counters and RNG streams of a run: the resume file's metadata (the
/// tensors hold networks, optimisers and replay).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct ResumeMeta {
    format: u32,
    config: ContinuousTrainConfig,
    epoch: usize,
    env_steps: u64,
    opt_steps: u64,
    dropped_episodes: u64,
    wall_s: f64,
    rng: ChaCha8Rng,
    test_rng: ChaCha8Rng,
    records: Vec<EpochRecord>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    task_records: Vec<TaskRecord>,
}

/// Metadata key of the resume file.
const RESUME_KEY: &str = "pqm.resume";
/// Current resume-file format.
const RESUME_FORMAT: u32 = 1;

/// The resume file of a run folder: everything `--resume` needs.
pub fn resume_path(run: &Path) -> std::path::PathBuf {
    run.join("model").join("resume.safetensors")
}

/// The configuration of a Fetch run folder: `RUN/model/config.yaml`, as
/// [`ContinuousTrainer::save`] writes it (the sizes serving and transfer
/// build their networks with). The error names the file and what is wrong.
pub fn read_run_config(run: &Path) -> Result<ContinuousTrainConfig> {
    let path = run.join("model").join("config.yaml");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        CoreError::Config(format!(
            "cannot read {} (is it a Fetch run folder?): {e}",
            path.display()
        ))
    })?;
    serde_norway::from_str(&text).map_err(|e| {
        CoreError::Config(format!(
            "{} is not a Fetch run configuration: {e}",
            path.display()
        ))
    })
}

/// What a continuous-control learner stores of `env`'s episodes (`name`
/// for the error when its actions are discrete).
pub fn continuous_shape(env: &dyn GoalEnv, name: &str) -> Result<ReplayShape> {
    let ActionSpace::Continuous(action_dim) = env.action_space() else {
        return Err(CoreError::Config(format!(
            "`{name}` has discrete actions: use the bit-flip learners"
        )));
    };
    Ok(ReplayShape {
        state_dim: env.state_dim(),
        action_dim,
        goal_dim: env.task().indices.len(),
        episode_len: env.episode_len(),
    })
}

/// The learner `config` (see [`read_run_config`]) describes, with the
/// weights of the run folder `run` (`RUN/model/weights.safetensors`), for
/// environments of `shape` and a task on the state coordinates `indices`.
/// Of a PQM trained with one aimer per task, `aimer_task`'s aimer is the
/// one loaded (see [`super::pqm::aimer_for`]). Errors name the file and
/// what did not fit.
pub fn load_run_agent(
    run: &Path,
    config: &ContinuousTrainConfig,
    aimer_task: &str,
    shape: ReplayShape,
    indices: &[usize],
    device: &Device,
) -> Result<Box<dyn ContinuousAgent>> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut agent = build_agent(config, shape, indices, &mut rng, device)?;
    let path = run.join("model").join("weights.safetensors");
    let mut map = crate::checkpoint::load_tensors(&path, device)?;
    let mismatch = |reason| {
        CoreError::from(CheckpointError::Mismatch {
            path: path.clone(),
            reason,
        })
    };
    if config.algo == Algo::Pqm {
        map = super::pqm::aimer_for(&map, aimer_task).map_err(mismatch)?;
    }
    agent.load_weights(&map).map_err(mismatch)?;
    Ok(agent)
}

/// The learner a configuration names, for states, actions and episodes of
/// `shape` and a task constraining the state coordinates `indices`.
pub fn build_agent(
    config: &ContinuousTrainConfig,
    shape: ReplayShape,
    indices: &[usize],
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<Box<dyn ContinuousAgent>> {
    let (d, action_dim) = (shape.state_dim, shape.action_dim);
    Ok(match config.algo {
        Algo::Pqm => Box::new(ContinuousPqm::new(
            d,
            action_dim,
            indices.to_vec(),
            config.pqm.clone(),
            rng,
            device,
        )?),
        Algo::Ddpg => Box::new(Ddpg::new(
            d,
            action_dim,
            GoalTest {
                indices: indices.to_vec(),
                tolerance: config.goal_tolerance,
                euclidean: true,
            },
            shape.episode_len,
            config.ddpg.clone(),
            rng,
            device,
        )?),
        Algo::Dqn => {
            return Err(CoreError::Config(
                "`algo` = dqn needs discrete actions; Fetch takes pqm or ddpg".into(),
            ))
        }
    })
}

/// The PQM of a run on one arm serving `config.tasks`: one critic and
/// actor, one aimer per task on its own goal coordinates (the first task's
/// is the first aimer).
pub fn build_multitask_pqm(
    config: &ContinuousTrainConfig,
    shape: ReplayShape,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<ContinuousPqm> {
    let first = config
        .tasks
        .first()
        .ok_or_else(|| CoreError::Config("`tasks` is empty".into()))?;
    let mut pqm = ContinuousPqm::new(
        shape.state_dim,
        shape.action_dim,
        first.obs_indices(),
        config.pqm.clone(),
        rng,
        device,
    )?;
    pqm.name_task(&first.name);
    for space in &config.tasks[1..] {
        pqm.add_aimer_on(&space.name, space.obs_indices(), rng)?;
    }
    Ok(pqm)
}

/// What exact resume needs of a learner and its replay buffers: networks
/// and normalisers, optimiser moments, and each buffer's stored episodes
/// under its prefix (`replay`; the online trainer has one per task).
pub fn resume_tensors(
    agent: &dyn ContinuousAgent,
    buffers: &[(&str, &ReplayBuffer)],
) -> Result<Vec<(String, candle_core::Tensor)>> {
    let mut out = agent.weights()?;
    out.extend(agent.optimizer_state()?);
    for (prefix, buffer) in buffers {
        out.extend(buffer.named_tensors(prefix)?);
    }
    Ok(out)
}

/// Restores what [`resume_tensors`] saved; the error says what did not
/// fit. The buffers are checked into copies first, so a checkpoint whose
/// replay does not fit leaves them unchanged.
pub fn load_resume_tensors(
    agent: &mut dyn ContinuousAgent,
    buffers: &mut [(&str, &mut ReplayBuffer)],
    map: &crate::checkpoint::TensorMap,
) -> std::result::Result<(), String> {
    let mut loaded = Vec::with_capacity(buffers.len());
    for (prefix, buffer) in buffers.iter() {
        let mut copy = (**buffer).clone();
        copy.load_named(map, prefix)?;
        loaded.push(copy);
    }
    agent.load_weights(map)?;
    agent.load_optimizer_state(map)?;
    for ((_, buffer), copy) in buffers.iter_mut().zip(loaded) {
        **buffer = copy;
    }
    Ok(())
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
        let mut lane_envs = Vec::with_capacity(spaces.len());
        for space in &spaces {
            let envs = (0..n_envs)
                .map(|_| {
                    let mut env = make_env(*space)?;
                    env.set_grasped_start_share(config.grasped_start_share)?;
                    Ok(env)
                })
                .collect::<Result<Vec<_>>>()?;
            lane_envs.push(envs);
        }
        let probe = &lane_envs[0][0];
        let shape = continuous_shape(probe.as_ref(), &config.env)?;
        let action_dim = shape.action_dim;
        let indices = probe.task().indices.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let test_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x7e57_7e57_7e57_7e57);
        let agent = if config.tasks.is_empty() {
            build_agent(&config, shape, &indices, &mut rng, device)?
        } else {
            Box::new(build_multitask_pqm(&config, shape, &mut rng, device)?)
        };
        let lanes = lane_envs
            .into_iter()
            .zip(&spaces)
            .map(|(envs, space)| {
                let indices = envs[0].task().indices.clone();
                let shape = ReplayShape {
                    goal_dim: indices.len(),
                    ..shape
                };
                Lane {
                    task: space.map(|s| s.name.clone()),
                    buffer: config.replay_buffer(shape, indices),
                    envs,
                }
            })
            .collect();
        Ok(Self {
            config,
            lanes,
            agent,
            rng,
            test_rng,
            action_dim,
            epoch: 0,
            env_steps: 0,
            opt_steps: 0,
            dropped_episodes: 0,
            wall_before: 0.0,
            started: Instant::now(),
            records: Vec::new(),
            task_records: Vec::new(),
        })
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
        let path = resume_path(run);
        let (map, metadata) = load_tensors_with_metadata(&path, device)?;
        let corrupt = |reason: String| {
            CoreError::from(CheckpointError::Corrupt {
                path: path.clone(),
                reason,
            })
        };
        let meta: ResumeMeta = serde_json::from_str(
            metadata
                .get(RESUME_KEY)
                .ok_or_else(|| corrupt(format!("no `{RESUME_KEY}` metadata")))?,
        )
        .map_err(|e| corrupt(format!("`{RESUME_KEY}` metadata: {e}")))?;
        if meta.format != RESUME_FORMAT {
            return Err(corrupt(format!(
                "format {} (this build reads {RESUME_FORMAT})",
                meta.format
            )));
        }
        let mut config = meta.config.clone();
        if let Some(n) = overrides.epochs {
            config.epochs = n;
        }
        if let Some(lr) = overrides.lr {
            match config.algo {
                Algo::Ddpg => config.ddpg.adam.lr = lr,
                _ => config.pqm.adam.lr = lr,
            }
            config.lr_steps.push(LrStep {
                from_epoch: meta.epoch + 1,
                lr,
            });
        }
        if let Some(named) = &overrides.task_turns {
            config.set_task_turns(meta.epoch + 1, named)?;
        }
        let mut trainer = Self::new(config, make_env, device)?;
        let mismatch = |reason: String| {
            CoreError::from(CheckpointError::Mismatch {
                path: path.clone(),
                reason,
            })
        };
        let prefixes: Vec<String> = trainer.lanes.iter().map(Lane::replay_prefix).collect();
        let mut buffers: Vec<(&str, &mut ReplayBuffer)> = prefixes
            .iter()
            .map(String::as_str)
            .zip(trainer.lanes.iter_mut().map(|l| &mut l.buffer))
            .collect();
        load_resume_tensors(trainer.agent.as_mut(), &mut buffers, &map).map_err(mismatch)?;
        trainer.rng = meta.rng;
        trainer.test_rng = meta.test_rng;
        trainer.epoch = meta.epoch;
        trainer.env_steps = meta.env_steps;
        trainer.opt_steps = meta.opt_steps;
        trainer.dropped_episodes = meta.dropped_episodes;
        trainer.wall_before = meta.wall_s;
        trainer.records = meta.records;
        trainer.task_records = meta.task_records;
        Ok(trainer)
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
        if self.epoch > 0 || self.opt_steps > 0 {
            return Err(CoreError::Config(
                "transfer applies to a fresh run, before its first epoch".into(),
            ));
        }
        let path = source.join("model").join("weights.safetensors");
        let map = crate::checkpoint::load_tensors(&path, &Device::Cpu)?;
        let mismatch = |reason| {
            CoreError::from(CheckpointError::Mismatch {
                path: path.clone(),
                reason,
            })
        };
        if self.config.tasks.is_empty() {
            self.agent.load_metric(&map).map_err(mismatch)?;
        } else {
            // The tasks' goals are not the source's: every goal
            // normaliser starts afresh (or with its aimer, below).
            self.agent.load_shared(&map).map_err(mismatch)?;
            for k in 0..self.lanes.len() {
                self.agent.reset_task_goal_norm(k)?;
            }
        }
        for (task, source_task) in aimers {
            let k = self.task_index(task)?;
            let single = super::pqm::aimer_for(&map, source_task).map_err(mismatch)?;
            self.agent.load_task_aimer(k, &single).map_err(mismatch)?;
            self.config
                .transferred_aimers
                .push(format!("{task}={source_task}"));
        }
        self.config.transferred_from = Some(source.display().to_string());
        Ok(())
    }

    /// The index of a task of this run; the error lists the run's tasks.
    fn task_index(&self, task: &str) -> Result<usize> {
        self.lanes
            .iter()
            .position(|l| l.task.as_deref() == Some(task))
            .ok_or_else(|| {
                CoreError::Config(format!(
                    "no task `{task}` in this run (its tasks: {})",
                    self.task_names().join(", ")
                ))
            })
    }

    /// The run's task names, first aimer first (empty for a single task).
    pub fn task_names(&self) -> Vec<String> {
        self.lanes.iter().filter_map(|l| l.task.clone()).collect()
    }

    /// Per task, its success after each epoch (multi-task runs).
    pub fn task_records(&self) -> &[TaskRecord] {
        &self.task_records
    }

    /// Epochs completed.
    pub fn epoch(&self) -> usize {
        self.epoch
    }

    /// The curve so far, one record per completed epoch (a resumed run's
    /// includes the epochs before the resume).
    pub fn records(&self) -> &[EpochRecord] {
        &self.records
    }

    /// Environment and optimisation steps taken so far.
    pub fn steps(&self) -> (u64, u64) {
        (self.env_steps, self.opt_steps)
    }

    /// The run's configuration.
    pub fn config(&self) -> &ContinuousTrainConfig {
        &self.config
    }

    /// The learner.
    pub fn agent(&self) -> &dyn ContinuousAgent {
        self.agent.as_ref()
    }

    /// Episodes dropped because the simulation became unstable.
    pub fn dropped_episodes(&self) -> u64 {
        self.dropped_episodes
    }

    /// Runs `n` episodes of task `lane` side by side. Returns per episode
    /// the first step the goal was reached, whether it was reached at the
    /// last step, and the episode (`None` when the simulation became
    /// unstable).
    #[allow(clippy::type_complexity)]
    fn rollouts(
        &mut self,
        lane: usize,
        n: usize,
        test: bool,
    ) -> Result<Vec<(Option<usize>, bool, Option<Episode>)>> {
        let envs = &mut self.lanes[lane].envs;
        let t_len = envs[0].episode_len();
        let d = envs[0].state_dim();
        let da = self.action_dim;
        let (random_eps, noise_eps) = if test {
            (0.0, 0.0)
        } else {
            (self.config.random_eps, self.config.noise_eps)
        };
        let noise =
            rand_distr::Normal::new(0.0f32, noise_eps.max(1e-12) as f32).expect("valid std");
        let mut states = Vec::with_capacity(n * d);
        let mut goals = Vec::new();
        let mut out = Vec::with_capacity(n);
        for env in envs[..n].iter_mut() {
            let rng = if test {
                &mut self.test_rng
            } else {
                &mut self.rng
            };
            let (s, g) = if test {
                env.reset(rng)
            } else {
                env.reset_for_training(rng)
            };
            let reached = env.is_success(&s, &g).then_some(0);
            states.extend_from_slice(&s);
            goals.extend_from_slice(&g);
            let mut ep_states = Vec::with_capacity((t_len + 1) * d);
            ep_states.extend_from_slice(&s);
            out.push((
                reached,
                false,
                Some(Episode {
                    states: ep_states,
                    actions: Vec::with_capacity(t_len * da),
                    goal: g,
                }),
            ));
        }
        for t in 0..t_len {
            let policy = self.agent.act_task(lane, &states, &goals)?;
            for (i, env) in envs[..n].iter_mut().enumerate() {
                let rng = if test {
                    &mut self.test_rng
                } else {
                    &mut self.rng
                };
                let mut a: Vec<f32> = policy[i * da..(i + 1) * da].to_vec();
                if random_eps > 0.0 && rng.random_bool(random_eps) {
                    a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
                } else if noise_eps > 0.0 {
                    a.iter_mut()
                        .for_each(|x| *x = (*x + rng.sample(noise)).clamp(-1.0, 1.0));
                }
                let (reached, at_end, episode) = &mut out[i];
                if episode.is_none() {
                    continue;
                }
                let step = env.step(&Action::Continuous(a.clone()))?;
                if let Some(reason) = step.unstable {
                    tracing::warn!(env = %self.config.env, step = t, %reason, "episode dropped");
                    *episode = None;
                    continue;
                }
                if step.success && reached.is_none() {
                    *reached = Some(t + 1);
                }
                *at_end = step.success;
                states[i * d..(i + 1) * d].copy_from_slice(&step.state);
                if let Some(ep) = episode.as_mut() {
                    ep.states.extend_from_slice(&step.state);
                    ep.actions.extend_from_slice(&a);
                }
            }
            if !test {
                self.env_steps += n as u64;
            }
        }
        Ok(out)
    }

    /// Greedy success rate (at the last step) and median time to goal of
    /// task `lane`.
    fn evaluate_lane(&mut self, lane: usize) -> Result<(f64, f64)> {
        let n = self.config.test_episodes;
        let t_len = self.lanes[lane].envs[0].episode_len();
        let results = self.rollouts(lane, n, true)?;
        let success = results.iter().filter(|r| r.1).count() as f64 / n as f64;
        let median = median_time_to_goal(results.iter().map(|r| r.0), t_len);
        Ok((success, median))
    }

    /// Greedy success rate (at the last step) and median time to goal; of
    /// several tasks, their means, each task's recorded as a
    /// [`TaskRecord`] of the coming epoch.
    pub fn evaluate(&mut self) -> Result<(f64, f64)> {
        if self.lanes.len() == 1 {
            return self.evaluate_lane(0);
        }
        let (mut success, mut median) = (0.0, 0.0);
        for k in 0..self.lanes.len() {
            let (s, m) = self.evaluate_lane(k)?;
            self.task_records.push(TaskRecord {
                epoch: self.epoch + 1,
                task: self.lanes[k].task.clone().unwrap_or_default(),
                success_rate: s,
                median_time_to_goal: m,
            });
            success += s;
            median += m;
        }
        let n = self.lanes.len() as f64;
        Ok((success / n, median / n))
    }

    /// One cycle's episodes: `episodes_per_cycle` of every task, stored
    /// in the task's replay and observed by the learner.
    fn collect_cycle(&mut self) -> Result<()> {
        for k in 0..self.lanes.len() {
            for (_, _, ep) in self.rollouts(k, self.config.episodes_per_cycle, false)? {
                match ep {
                    Some(ep) => {
                        self.lanes[k].buffer.push(&ep);
                        if self.config.frozen_metric {
                            self.agent.observe_task_goals(k, &ep)?;
                        } else {
                            self.agent.observe_task(k, &ep)?;
                        }
                    }
                    None => self.dropped_episodes += 1,
                }
            }
        }
        Ok(())
    }

    /// One epoch.
    pub fn run_epoch(&mut self) -> Result<EpochRecord> {
        let (mut value, mut aimer, mut k) = (0.0, 0.0, 0usize);
        let order = self.config.turn_order(self.lanes.len());
        for _ in 0..self.config.cycles_per_epoch {
            self.collect_cycle()?;
            if self.lanes.iter().all(|l| l.buffer.episodes() == 0) {
                continue;
            }
            for step in 0..self.config.opt_steps_per_cycle {
                let lane = order[step % order.len()];
                if self.lanes[lane].buffer.episodes() == 0 {
                    continue;
                }
                let buffer = &self.lanes[lane].buffer;
                let l = if self.config.frozen_metric {
                    self.agent
                        .train_task_aimer_step(lane, buffer, &mut self.rng)?
                } else {
                    self.agent.train_task_step(lane, buffer, &mut self.rng)?
                };
                value += f64::from(l.value);
                aimer += f64::from(l.aimer);
                k += 1;
                self.opt_steps += 1;
            }
            if !self.config.frozen_metric {
                self.agent.update_targets()?;
            }
        }
        let (success_rate, median_time_to_goal) = self.evaluate()?;
        self.epoch += 1;
        for lane in &self.lanes {
            tracing::debug!(
                epoch = self.epoch,
                task = lane.task.as_deref().unwrap_or(&self.config.env),
                episodes = lane.buffer.episodes(),
                moved = lane.buffer.count_moved(self.config.moved_min_motion),
                "replay: stored episodes, and those whose goal coordinates moved"
            );
        }
        let k = k.max(1) as f64;
        let record = EpochRecord {
            epoch: self.epoch,
            env_steps: self.env_steps,
            opt_steps: self.opt_steps,
            success_rate,
            median_time_to_goal,
            value_loss: value / k,
            aimer_loss: aimer / k,
            wall_s: self.wall_s(),
        };
        self.records.push(record);
        Ok(record)
    }

    /// Wall time of the run, including the epochs before a resume.
    fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Writes `run/model/`: `weights.safetensors` (networks and
    /// normalisers: what serving and transfer read), `config.yaml`, and
    /// `resume.safetensors` (one atomic file: networks, optimiser moments,
    /// replay buffer, and in its metadata the counters, RNG streams and the
    /// curve so far).
    pub fn save(&self, run: &Path) -> Result<()> {
        let dir = run.join("model");
        let weights = self.agent.weights()?;
        let prefixes: Vec<String> = self.lanes.iter().map(Lane::replay_prefix).collect();
        let buffers: Vec<(&str, &ReplayBuffer)> = prefixes
            .iter()
            .map(String::as_str)
            .zip(self.lanes.iter().map(|l| &l.buffer))
            .collect();
        let resume = resume_tensors(self.agent.as_ref(), &buffers)?;
        let meta = ResumeMeta {
            format: RESUME_FORMAT,
            config: self.config.clone(),
            epoch: self.epoch,
            env_steps: self.env_steps,
            opt_steps: self.opt_steps,
            dropped_episodes: self.dropped_episodes,
            wall_s: self.wall_s(),
            rng: self.rng.clone(),
            test_rng: self.test_rng.clone(),
            records: self.records.clone(),
            task_records: self.task_records.clone(),
        };
        let json = serde_json::to_string(&meta).map_err(|e| CoreError::Config(e.to_string()))?;
        save_tensors_with_metadata(
            &resume_path(run),
            &resume,
            [(RESUME_KEY.to_string(), json)].into(),
        )?;
        save_tensors(&dir.join("weights.safetensors"), &weights)?;
        let yaml =
            serde_norway::to_string(&self.config).map_err(|e| CoreError::Config(e.to_string()))?;
        let text = format!(
            "# pqm continuous-control run: epoch {}, env steps {}, optimisation steps {}, dropped episodes {}\n{yaml}",
            self.epoch, self.env_steps, self.opt_steps, self.dropped_episodes
        );
        write_atomic(&dir.join("config.yaml"), text.as_bytes())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn three_tasks() -> ContinuousTrainConfig {
        let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", Algo::Pqm, 1, 1);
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
        let mut one = ContinuousTrainConfig::fetch("fetch-push", Algo::Pqm, 1, 1);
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
    }

    #[test]
    fn max_steps_must_be_a_finite_bound_of_at_least_one_step() {
        let mut c = ContinuousTrainConfig::fetch("fetch-push", Algo::Pqm, 1, 1);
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
        let mut c = ContinuousTrainConfig::fetch("fetch-push", Algo::Pqm, 1, 1);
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
        let mut c = ContinuousTrainConfig::fetch("fetch-pick-and-place", Algo::Pqm, 1, 1);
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
    }
}

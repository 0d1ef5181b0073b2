//! `trainer_node`: consumes finished episodes on `pqm/transitions` from any
//! number of simulators (on this machine or others: DDS is the
//! distribution layer), checks and stores them in the HER replay buffer,
//! trains the metric, actor and aimer online on the offline trainer's
//! [`Learner`] and cycle ([`Stream`]: once a cycle's `episodes_per_cycle`
//! episodes have come, its `opt_steps_per_episode` x `episodes_per_cycle`
//! optimisation steps are taken, in slices between arrivals, then the
//! target networks are updated), publishes
//! the weights on `pqm/weights` every `publish_period_s`, and checkpoints
//! atomically every `checkpoint_period_s` (networks, optimisers, replay,
//! RNG, per-simulator sequence numbers), resuming from it on restart.
//!
//! Multi-task: `tasks` names further tasks (their simulators' `env`
//! shares the state layout of `env`); each task has its own replay buffer
//! and aimer, while critic and actor learn from every task's episodes
//! (optimisation steps go round the tasks that have data). The published
//! weights name each aimer (`aimer@<task>`), and every aimer_node takes
//! its own task's.
//!
//! The simulators' greedy test episodes (flagged `test`) are never trained
//! on; they score the weights that drove them, and with `hold_success`
//! training stops once the last `hold_window` of them reach it, keeping
//! and serving those weights ([`crate::trainer_node::hold`]).
//!
//! Transitions with the wrong sizes, non-finite values, duplicate or
//! out-of-order sequence numbers are dropped and counted, never trained
//! on; gaps in a simulator's sequence numbers are counted as lost.

mod checkpoint;
mod curve;
pub mod hold;
mod online;
pub mod transitions;

use crate::counters::Counter;
use crate::runtime::node::{Health, NodeSpec, RosNode};
use crate::runtime::params::{ParamSpec, Params, Range};
use crate::runtime::take::take_timeout;
use crate::serving::model::{fetch_facts, learner_preset as preset, to_chunks, NetParams};
use crate::topics;
use crate::trainer_node::hold::{Hold, TestScore};
use crate::trainer_node::transitions::SeqBook;
use anyhow::{anyhow, Result};
use candle_core::Device;
use curve::EpochTests;
use online::Online;
use pqm_core::agent::RandomOrGaussian;
use pqm_core::checkpoint::CheckpointError;
use pqm_core::continuous::config::read_pqm_config;
use pqm_core::continuous::knobs::{Knob, KnobKind, KNOBS};
use pqm_core::continuous::{
    assemble_pqm, ContinuousAgent, ContinuousPqm, ContinuousTrainConfig, EnvFacts,
};
use pqm_core::replay::{Episode, ReplayBuffer, ReplayShape};
use pqm_core::run_folder::RunFolder;
use pqm_core::train::stream::Stream;
use pqm_core::train::{Learner, Plan, Progress, Schedule};
use pqm_core::Agent;
use pqm_core::ContinuousAlgo;
use pqm_envs::fetch::FetchModel;
use pqm_envs::GoalSpace;
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{TransitionBatch, WeightsChunk};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ros2_client::ParameterValue;
use std::path::Path;
use std::time::Duration;

crate::declare_params! {
    /// trainer_node's own parameters (beside the networks' [`NetParams`]).
    pub struct TrainerParams {
        /// run folder: model/weights.safetensors (served), model/config.yaml,
        /// model/resume.safetensors (and the one before it)
        checkpoint_dir: String = "runs/trainer", Range::Any;
        /// continue from checkpoint_dir's resume file when there is one
        resume: bool = true, Range::Any;
        /// optimisation steps per episode received: a cycle of
        /// episodes_per_cycle episodes owes this many times as many, taken
        /// once its episodes have come (HER baselines: 40 per 2-episode
        /// cycle)
        opt_steps_per_episode: usize = preset().opt_steps_per_cycle / preset().episodes_per_cycle, Range::Int(0, 10_000);
        /// episodes per cycle: its optimisation steps, then a
        /// target-network update
        episodes_per_cycle: usize = preset().episodes_per_cycle, Range::Int(1, 10_000);
        /// cycles per row of RUN/curve.csv (the offline epoch's), scored on
        /// the simulators' test episodes that came meanwhile
        cycles_per_epoch: usize = preset().cycles_per_epoch, Range::Int(1, 1_000_000);
        /// seconds between weight publications (when they changed)
        publish_period_s: f64 = 2.0, Range::Double(0.05, 3600.0);
        /// seconds between checkpoints
        checkpoint_period_s: f64 = 30.0, Range::Double(0.1, 86_400.0);
        /// steps per episode of the simulators feeding this trainer
        episode_len: usize = pqm_envs::fetch::EPISODE_STEPS, Range::Int(1, 100_000);
        /// further tasks, each with its own aimer and replay, trained on the
        /// episodes of their simulators (env fetch-<task>, the same state
        /// layout as `env`); critic and actor are shared
        tasks: Vec<String> = Vec::new(), Range::OneOf(&pqm_envs::GoalSpace::BUILTIN);
        /// a new task on the one arm of `init_weights` (a run of several
        /// tasks, `pqm train --tasks`): built-in or defined in task_file;
        /// only its aimer is trained, on the run's frozen metric and actor
        /// (critic, actor, their targets, the state normaliser and the
        /// other aimers never change), from the transitions that name it
        /// (fetch_sim tasks:=[NAME]); empty: train everything
        new_task: String = "", Range::Any;
        /// with new_task: the run folder whose metric, actor and aimers the
        /// trainer starts from
        init_weights: String = "", Range::Any;
        /// YAML task definitions (params/tasks.yaml) that new_task may name
        task_file: String = "", Range::Any;
        /// YAML of the PQM's hyper-parameters, as `pqm train --pqm-config`
        /// reads it (lambda1, lambda2, action_l2, aimer_target_weight,
        /// max_steps, other_targets, actor_aimer_weight, polyak, adam,
        /// ...); hidden, aimer_hidden, lr and the learner settings
        /// (batch_size, aimer_anchor_weight, ...: their own parameters)
        /// apply on top; empty: the defaults
        pqm_config: String = "", Range::Any;
        /// Adam learning rate of what trains (with new_task: the new aimer
        /// alone); 0: the configuration's own (1e-3, or init_weights' with
        /// new_task). Part of the checkpoint: a resumed trainer keeps its rate
        lr: f64 = 0.0, Range::Double(0.0, 1.0);
        /// early stopping on the test goals: once the success over the last
        /// hold_window test episodes reaches this, training stops and the
        /// weights those episodes ran on are kept and served (republished
        /// as a new version; a restart keeps the hold); 0: train on
        hold_success: f64 = 0.0, Range::Double(0.0, 1.0);
        /// test episodes the hold_success rate is taken over
        hold_window: usize = 20usize, Range::Int(1, 100_000);
    }
}

/// The node's declaration.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "trainer_node",
        about: "online trainer: transitions from any number of simulators -> HER replay -> metric, actor and aimer updates -> weights",
        params: [NetParams::specs(), TrainerParams::specs(), KnobValues::specs()].concat(),
        topics: vec![&topics::TRANSITIONS, &topics::WEIGHTS, &topics::DIAGNOSTICS],
    }
}

/// The learner settings declared in the core ([`KNOBS`]: batch_size,
/// buffer_size, replay_k, moved_share, moved_min_motion,
/// aimer_anchor_weight, new_task_critic_lr), as the node's parameters give
/// them: a parameter each, described, ranged and defaulted by its
/// declaration. A value the user gave (a parameter file, `-p`) is kept
/// apart from one left at its default, which sets nothing: the run's
/// configuration (the preset, `pqm_config`'s file, `init_weights`'s run)
/// keeps its own value.
pub(crate) struct KnobValues(Vec<(&'static Knob, Option<f64>)>);

impl KnobValues {
    /// The parameters' declarations.
    fn specs() -> Vec<ParamSpec> {
        KNOBS
            .iter()
            .map(|k| {
                let (default, range) = match k.kind {
                    KnobKind::Integer => (
                        ParameterValue::Integer(k.default_value() as i64),
                        Range::Int(k.min as i64, k.max as i64),
                    ),
                    KnobKind::Real => (
                        ParameterValue::Double(k.default_value()),
                        Range::Double(k.min, k.max),
                    ),
                };
                ParamSpec::new(k.name, default, range, k.doc)
            })
            .collect()
    }

    /// The values given in `params` (declared by [`Self::specs`]); those
    /// left at their defaults are `None`.
    fn read(params: &Params) -> Self {
        let given = |k: &Knob| {
            if !params.given(k.name) {
                return None;
            }
            Some(match params.get(k.name) {
                ParameterValue::Integer(v) => *v as f64,
                ParameterValue::Double(v) => *v,
                other => unreachable!("parameter `{}` is declared a number: {other:?}", k.name),
            })
        };
        Self(KNOBS.iter().map(|k| (k, given(k))).collect())
    }

    /// Sets each given value in `config`; a trainer of a new task
    /// (`new_task`) keeps the run's values of those whose declaration says
    /// so (what the run's data means), and says so when one was given.
    fn apply(&self, config: &mut ContinuousTrainConfig, new_task: bool) -> Result<()> {
        for (knob, value) in &self.0 {
            let Some(value) = value else { continue };
            if new_task && knob.new_task_keeps_run {
                tracing::warn!(target: "pqm", parameter = knob.name, given = value, kept = knob.get(config), "a new task keeps its run's value of this parameter (its replay's sampling)");
            } else {
                knob.set(config, *value)?;
            }
        }
        Ok(())
    }
}

/// A replay lane: what it takes (the simulators' `env` and the task
/// their transitions name), the goal space its episodes are scored on and
/// the agent's aimer that learns from them.
struct Lane {
    /// The simulators' `env` (`fetch-push`).
    env: String,
    /// The task the transitions name (`new_task`), or empty: the env's own.
    task: String,
    /// The task's goal space (`push`, or `new_task`'s): its replay key, and
    /// what its test episodes are scored on.
    goal: GoalSpace,
    /// The aimer this lane's episodes train.
    aimer: usize,
}

struct Trainer {
    /// The learner's configuration (`new_task`: `frozen_metric`, only
    /// that task's aimer trains).
    config: ContinuousTrainConfig,
    /// The learner, one replay per lane, the optimisation steps and RNG:
    /// the offline trainer's own.
    learner: Learner<ContinuousPqm>,
    /// The env's own task first, then `tasks` (one replay each, in order).
    lanes: Vec<Lane>,
    /// Where the transition stream stands in its cycles and epochs.
    stream: Stream,
    /// The current epoch's test episodes.
    tests: EpochTests,
    /// Training episodes received.
    episodes: u64,
    version: u64,
    seq: SeqBook,
    folder: RunFolder,
    /// The test episodes' record (`hold_success`).
    score: TestScore,
}

impl Trainer {
    /// Takes a training episode of lane `k` (its simulator took `steps`
    /// environment steps): stored in the lane's replay and, unless the
    /// weights are held, observed towards the stream's cycle (held weights
    /// stay as tested: normalisers and targets included).
    fn take_episode(&mut self, k: usize, episode: &Episode, steps: u64) -> Result<()> {
        self.episodes += 1;
        self.learner.count_env_steps(steps);
        if self.score.held().is_none() {
            self.stream.receive(&mut self.learner, k, episode)?;
        } else {
            self.learner.store_only(k, episode);
        }
        Ok(())
    }

    /// Closes an epoch: its record, scored on its test episodes, appended
    /// to `RUN/curve.csv`.
    fn close_epoch(&mut self, episode_len: usize) -> Result<()> {
        let score = self.tests.take_score(episode_len);
        let record = self.stream.close_epoch(&mut self.learner, score);
        pqm_core::curve::write_csv(&self.folder.curve_path(), self.learner.records())?;
        tracing::info!(target: "pqm", epoch = record.epoch, success_rate = record.success_rate, median_time_to_goal = record.median_time_to_goal, opt_steps = record.opt_steps, value_loss = record.value_loss, "epoch");
        Ok(())
    }
}

fn report(health: &Health, t: &Trainer) {
    health.set(Counter::EpisodesTrainedOn, t.episodes);
    health.set(Counter::OptSteps, t.learner.steps().1);
    health.set(Counter::WeightsVersion, t.version);
    health.set(Counter::TransitionsReceived, t.seq.received);
    health.set(Counter::TransitionsLost, t.seq.lost);
    health.set(Counter::TransitionsDuplicate, t.seq.duplicates);
    health.set(Counter::SimRestarts, t.seq.restarts);
    health.set(Counter::HeldVersion, t.score.held().unwrap_or(0));
    if let Some(rate) = t.score.rate() {
        health.set(Counter::TestSuccessPercent, (rate * 100.0).round() as u64);
    }
    let buffers = t.learner.buffers();
    health.set(
        Counter::ReplayEpisodes,
        buffers.iter().map(ReplayBuffer::episodes).sum::<usize>(),
    );
    if t.lanes.len() > 1 {
        for (lane, buffer) in t.lanes.iter().zip(buffers) {
            health.set_at(Counter::ReplayEpisodes, &lane.env, buffer.episodes());
        }
    }
}

/// "fetch-push, fetch-pick-and-place task `lift`": what a trainer's lanes take.
fn lanes_text(lanes: &[Lane]) -> String {
    lanes
        .iter()
        .map(|l| {
            if l.task.is_empty() {
                l.env.clone()
            } else {
                format!("{} task `{}`", l.env, l.task)
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The lanes of a trainer of every network: the env's own task, then
/// `config.extra_tasks` (environments of the same state layout and goal
/// coordinates), each with its aimer, in that order.
fn all_task_lanes(config: &ContinuousTrainConfig, model: FetchModel) -> Result<Vec<Lane>> {
    let lane = |model: FetchModel, aimer| Lane {
        env: model.name().to_string(),
        task: String::new(),
        goal: model.goal_space(),
        aimer,
    };
    let mut lanes = vec![lane(model, 0)];
    for extra in &config.extra_tasks {
        let other = FetchModel::of_space(extra)?;
        if other.obs_dim() != model.obs_dim() || other.goal_indices() != model.goal_indices() {
            anyhow::bail!(
                "parameter `tasks`: `{extra}` has {}-dimensional states with goal coordinates {:?}, `{}` {} with {:?}: one critic and actor cannot serve both",
                other.obs_dim(),
                other.goal_indices(),
                config.env,
                model.obs_dim(),
                model.goal_indices()
            );
        }
        if lanes.iter().any(|l| l.env == other.name()) {
            anyhow::bail!("parameter `tasks`: `{extra}` is listed twice (or is env's own task)");
        }
        lanes.push(lane(other, lanes.len()));
    }
    Ok(lanes)
}

/// The learner of a trainer of every network, and its lanes
/// ([`all_task_lanes`]); the aimers are named, so that an aimer_node of
/// another task refuses these weights.
fn all_task_learner(
    config: &ContinuousTrainConfig,
    model: FetchModel,
    facts: &EnvFacts,
    rng: &mut ChaCha8Rng,
) -> Result<(ContinuousPqm, Vec<Lane>)> {
    let lanes = all_task_lanes(config, model)?;
    let mut agent = assemble_pqm(config, facts, rng, &Device::Cpu)?;
    agent.name_task(model.space_name());
    Ok((agent, lanes))
}

/// The configuration and learner of `new_task`: the one-arm run
/// `init_weights` (its configuration, metric, actor and aimers) with an
/// aimer added for the new task on the frozen metric, and one lane, for
/// the transitions that name it.
fn new_task_learner(
    net: &NetParams,
    tp: &TrainerParams,
    knobs: &KnobValues,
    facts: &EnvFacts,
    rng: &mut ChaCha8Rng,
) -> Result<(ContinuousTrainConfig, ContinuousPqm, Vec<Lane>)> {
    let bad = |msg: String| anyhow::Error::from(crate::runtime::node::BadParameter(msg));
    let (name, init) = (&tp.new_task, &tp.init_weights);
    if init.is_empty() {
        return Err(bad(format!("parameter `new_task` = {name} needs `init_weights`: the run whose frozen metric the new aimer learns on")));
    }
    let run = Path::new(init);
    let mut config = pqm_core::continuous::trainer::read_run_config(run)
        .map_err(|e| bad(format!("parameter `init_weights` = {init}: {e}")))?;
    if config.tasks.is_empty() || config.env != net.env {
        return Err(bad(format!(
            "parameter `init_weights` = {init}: a run of one arm serving several tasks on env {} is needed (`pqm train --tasks`); it is a run of {}",
            net.env,
            config.env
        )));
    }
    let space =
        crate::serving::task_file::resolve_spaces(&[name.to_string()], &tp.task_file, true)?
            .remove(0);
    if config.tasks.iter().any(|t| t.name == space.name) {
        return Err(bad(format!(
            "parameter `new_task` = {name}: run {init} has an aimer for it already"
        )));
    }
    config.tasks.push(space.clone());
    // The run's turns shared its own rounds among its own tasks; here the
    // new aimer is the one that trains, so they would name one task too few.
    config.task_turns.clear();
    // Only the new aimer trains: observing an episode updates its goal
    // normaliser alone, a step moves its aimer alone, no target updates.
    config.frozen_metric = true;
    apply_overrides(&mut config, tp, knobs)?;
    let mut agent = assemble_pqm(&config, facts, rng, &Device::Cpu)?;
    let init_folder = RunFolder::new(run);
    let map = init_folder.read_weights(&Device::Cpu)?;
    let path = init_folder.weights_path();
    let refused = |e| CheckpointError::mismatch(&path, e);
    agent.load_shared(&map).map_err(refused)?;
    for (k, t) in config.tasks[..config.tasks.len() - 1].iter().enumerate() {
        let own = pqm_core::continuous::pqm::aimer_for(&map, &t.name).map_err(refused)?;
        agent.load_task_aimer(k, &own).map_err(refused)?;
    }
    let lane = Lane {
        env: config.env.clone(),
        task: space.name.clone(),
        aimer: agent.task_index(&space.name).expect("added above"),
        goal: space,
    };
    Ok((config, agent, vec![lane]))
}

/// What the trainer's parameters set of the run it trains, whatever the
/// run started from (a new task's `init_weights` too): the Adam rate when
/// set, the cycle, and the learner settings ([`KnobValues::apply`]).
fn apply_overrides(
    config: &mut ContinuousTrainConfig,
    tp: &TrainerParams,
    knobs: &KnobValues,
) -> Result<()> {
    if tp.lr > 0.0 {
        config.pqm.adam.lr = tp.lr;
    }
    config.episodes_per_cycle = tp.episodes_per_cycle;
    config.opt_steps_per_cycle = tp.opt_steps_per_episode * tp.episodes_per_cycle;
    knobs.apply(config, config.frozen_metric)
}

/// The configuration of a trainer of every network: the learner preset
/// for `env` with `pqm_config`'s file (or the defaults), the network sizes,
/// the further `tasks` and the trainer's overrides on top.
fn all_task_config(
    net: &NetParams,
    tp: &TrainerParams,
    knobs: &KnobValues,
) -> Result<ContinuousTrainConfig> {
    let mut config = ContinuousTrainConfig::fetch(&net.env, ContinuousAlgo::Pqm, net.seed, 0);
    if !tp.pqm_config.is_empty() {
        config.pqm = read_pqm_config(Path::new(&tp.pqm_config)).map_err(|e| {
            crate::runtime::node::BadParameter(format!(
                "parameter `pqm_config` = {}: {e}",
                tp.pqm_config
            ))
        })?;
    }
    config.pqm.hidden = net.hidden.clone();
    config.pqm.aimer_hidden = net.aimer_hidden.clone();
    config.extra_tasks = tp.tasks.clone();
    apply_overrides(&mut config, tp, knobs)?;
    Ok(config)
}

/// The learner and replay a trainer starts with, from its parameters
/// (`new_task`: a new aimer on a frozen metric; else every network), and
/// the first lane's episode shape.
fn learner(
    net: &NetParams,
    tp: &TrainerParams,
    knobs: &KnobValues,
) -> Result<(Trainer, ReplayShape)> {
    let model = FetchModel::parse(&net.env)?;
    let mut facts = fetch_facts(model, None);
    facts.shape.episode_len = tp.episode_len;
    let mut rng = ChaCha8Rng::seed_from_u64(net.seed);
    let (config, agent, lanes) = if tp.new_task.is_empty() {
        let config = all_task_config(net, tp, knobs)?;
        let (agent, lanes) = all_task_learner(&config, model, &facts, &mut rng)?;
        (config, agent, lanes)
    } else {
        new_task_learner(net, tp, knobs, &facts, &mut rng)?
    };
    let buffers: Vec<ReplayBuffer> = lanes
        .iter()
        .map(|l| {
            let indices = l.goal.obs_indices();
            config.replay_buffer(facts.shape_for(indices.len()), indices)
        })
        .collect();
    let shape = buffers[0].shape();
    let plan = Plan {
        schedule: Schedule {
            cycles_per_epoch: tp.cycles_per_epoch,
            episodes_per_cycle: config.episodes_per_cycle,
            opt_steps_per_cycle: config.opt_steps_per_cycle,
        },
        // The simulators' policy nodes explore; the trainer never acts.
        exploration: RandomOrGaussian {
            random_eps: config.random_eps,
            noise_eps: config.noise_eps,
        },
        test_episodes: 0,
        turn_order: (0..lanes.len()).collect(),
    };
    let mut progress = Progress::new(net.seed);
    progress.rng = rng;
    let aimers = lanes.iter().map(|l| l.aimer).collect();
    // A new task's trainer continues the run's weights, which the nodes
    // serving it hold as version 1: its first weights are 2.
    let version = u64::from(config.frozen_metric);
    let trainer = Trainer {
        config,
        learner: Learner::new(agent, buffers, plan, progress).with_aimers(aimers),
        lanes,
        stream: Stream::default(),
        tests: EpochTests::default(),
        episodes: 0,
        version,
        seq: SeqBook::default(),
        folder: RunFolder::new(&tp.checkpoint_dir),
        score: TestScore::new(tp.hold_success, tp.hold_window),
    };
    Ok((trainer, shape))
}

/// Runs the node until SIGINT/SIGTERM; checkpoints on the way out.
pub fn run(node: &mut RosNode) -> Result<()> {
    let (net, tp) = (
        NetParams::read(&node.params),
        TrainerParams::read(&node.params),
    );
    let (mut t, shape) = learner(&net, &tp, &KnobValues::read(&node.params))?;
    let dir = t.folder.root().to_path_buf();
    if tp.resume {
        if let Some(path) = t.resume()? {
            let replay: usize = t.learner.buffers().iter().map(ReplayBuffer::episodes).sum();
            tracing::info!(target: "pqm", path = %path.display(), episodes = t.episodes, opt_steps = t.learner.steps().1, version = t.version, replay_episodes = replay, held = ?t.score.held(), "resumed");
        }
    }
    let trans_sub = node.subscription::<TransitionBatch>(&topics::TRANSITIONS)?;
    let weights_pub = node.publisher::<WeightsChunk>(&topics::WEIGHTS)?;
    let health = node.health.clone();
    let mut online = Online::new(&tp, shape);
    tracing::info!(target: "pqm", lanes = %lanes_text(&t.lanes), frozen_metric = t.config.frozen_metric, dir = %dir.display(), "training");
    while node.gate(|| {}) {
        // Take everything that arrived, then train a slice, then repeat.
        let wait = if t.stream.owes() {
            Duration::ZERO
        } else {
            Duration::from_millis(50)
        };
        let mut first = take_timeout(&trans_sub, wait);
        while let Some(r) = first.take().or_else(|| trans_sub.take().transpose()) {
            match r {
                Ok((b, _)) => online.receive(&mut t, b, &weights_pub, node)?,
                Err(e) => health.warn(
                    Counter::TransitionsUndecodable,
                    format_args!("undecodable transitions: {e:?}"),
                ),
            }
        }
        online.train(&mut t)?;
        if t.stream.epoch_done(&t.learner) {
            t.close_epoch(shape.episode_len)?;
        }
        online.publish_and_save(&mut t, &weights_pub, node)?;
        report(&health, &t);
    }
    if t.episodes > 0 {
        t.save()?;
    }
    tracing::info!(target: "pqm", episodes = t.episodes, opt_steps = t.learner.steps().1, received = t.seq.received, lost = t.seq.lost, duplicates = t.seq.duplicates, "stopping");
    Ok(())
}

/// Publishes one weights version in chunks, stamped `stamp`.
fn publish_weights(
    weights_pub: &ros2_client::Publisher<WeightsChunk>,
    version: u64,
    bytes: &[u8],
    stamp: Time,
) -> Result<()> {
    for mut c in to_chunks(version, "pqm", bytes) {
        c.header.stamp = stamp.clone();
        weights_pub
            .publish(c)
            .map_err(|e| anyhow!("cannot publish weights: {e:?}"))?;
    }
    Ok(())
}

/// Stops training on the weights of `hold`: the learner takes them back,
/// they are republished as the next version (the nodes hold a later one)
/// and checkpointed, so a restart keeps them.
fn hold_weights(
    t: &mut Trainer,
    hold: &Hold,
    weights_pub: &ros2_client::Publisher<WeightsChunk>,
    stamp: Time,
) -> Result<()> {
    let map = pqm_core::checkpoint::tensors_from_bytes(&hold.bytes, &Device::Cpu)
        .map_err(|e| anyhow!("held weights of version {}: {e}", hold.version))?;
    t.learner
        .agent_mut()
        .load_weights(&map)
        .map_err(|e| anyhow!("held weights of version {}: {e}", hold.version))?;
    t.version += 1;
    publish_weights(weights_pub, t.version, &hold.bytes, stamp)?;
    t.save()?;
    tracing::info!(target: "pqm", tested_version = hold.version, published_as = t.version, success = hold.rate, "test goals reached: training stops, these weights are held");
    Ok(())
}

#[cfg(test)]
mod tests;

//! The planning quasi-metric for continuous actions (paper section 3.2):
//! critic `f(s, s', a) >= 0` (softplus output), actor `a(s, s')` (tanh, with
//! the squared pre-activation penalty), and an aimer `h(s, g)` whose output
//! lives in the normalised state space.
//!
//! - metric loss (equation 3): `(f(s_t, s_{t+1}, a_t) - 1)^2 +
//!   (f(s_t, s', a_t) - (1 + f~(s_{t+1}, s', a~(s_{t+1}, s'))))^2`, the
//!   remaining distance 0 when `s' = s_{t+1}`;
//! - actor loss: `f(s, s', a(s, s')) + action_l2 * mean(pre^2)`, critic frozen;
//! - aimer loss: `f(s, h, a(s, h)) + lambda1 d(h, g) + lambda2 v(h)` with
//!   critic and actor frozen; `d` the Euclidean distance over the task's
//!   coordinates (metres); `v` the validity penalty (below).
//!
//! Validity `v(h)`, per sample: `sum_j relu(|h_j| - 3)^2` over the
//! normalised coordinates (a target state stays within 3 standard
//! deviations of the states seen), plus, for every block of coordinates
//! the environment declares a difference of two others
//! ([`pqm_envs::StateDifference`]; Fetch: the relative position `obs[6..9]`
//! of `obs[3..6] - obs[0..3]`), the squared inconsistency in its units (1 cm).

use super::inference::PqmInference;
use super::{action_rows, ContinuousAgent, Mlps};
use crate::agent::{Agent, StepLosses};
use crate::checkpoint::{
    input_normalizer_tensors, load_input_normalizers, load_normalizer, normalizer_tensors,
    LoadError, TensorMap,
};
use crate::dense::DenseMlp;
use crate::discrete::matrix;
use crate::mlp::{load_all, named_all, Mlp};
use crate::normalizer::{observe_goals, Normalizer};
use crate::optim::{Adam, AdamConfig};
use crate::replay::{Episode, GoalBatch, MetricBatch, OtherTargets, ReplayBuffer};
use crate::Result;
use candle_core::{Device, Tensor};
use pqm_envs::StateDifference;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Hyper-parameters of the continuous PQM.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContinuousPqmConfig {
    /// Hidden layers of critic and actor (paper: 3 x 512).
    pub hidden: Vec<usize>,
    /// Hidden layers of the aimer (paper: 3 x 256).
    pub aimer_hidden: Vec<usize>,
    /// Weight of the goal distance (paper: 500).
    pub lambda1: f32,
    /// Weight of the validity penalty (paper: 50).
    pub lambda2: f32,
    /// Weight of the squared actor pre-activations (1.0).
    pub action_l2: f32,
    /// Weight of the Bellman term on the aimer's own targets in the critic
    /// loss: `(f(s_t, h, a_t) - (1 + f~(s_{t+1}, h, a~(s_{t+1}, h))))^2`
    /// with `h = h(s_t, g)` (not in the paper; 0 turns it off). Without it
    /// the critic is never trained on the states the aimer proposes, and the
    /// aimer learns to pick targets the critic under-estimates.
    pub aimer_target_weight: f32,
    /// Upper bound on the critic's Bellman targets, in steps (not in the
    /// paper; `None`, the default, leaves them unbounded). DDPG+HER clips
    /// its targets to its horizon `1 / (1 - gamma)` = 50 steps; without a
    /// bound, targets nothing in the data ever reaches (another episode's
    /// object position, an aimer's state off the data) only ever grow.
    pub max_steps: Option<f32>,
    /// Metric targets that are not a later state of the same episode:
    /// `random` (a random stored state, the default) or `future`.
    pub other_targets: OtherTargets,
    /// Weight of an anchor of the aimer on the data (not in the paper; 0,
    /// the default, turns it off): for goals HER took from a later state
    /// `s_k` of the episode, `w * |h - s_k|^2` in normalised units, so the
    /// aimer's targets stay near real states in the goal, where the critic
    /// and the actor were trained.
    pub aimer_anchor_weight: f32,
    /// Weight of the actor's loss on the aimer's targets (not in the paper;
    /// 0, the default, turns it off): `w * f(s, h, a(s, h))` with
    /// `h = h(s, g)` (aimer and critic frozen) beside the paper's actor loss
    /// on the data's targets. The policy is `a(s, h(s, g))`, but without it
    /// the actor is only trained toward stored states; on Push those are
    /// mostly states where the object did not move, and it learns to move
    /// the gripper while ignoring the object in the aimer's target.
    pub actor_aimer_weight: f32,
    /// Polyak decay of the target networks (0.95).
    pub polyak: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Adam settings (lr 1e-3).
    pub adam: AdamConfig,
}

impl Default for ContinuousPqmConfig {
    fn default() -> Self {
        Self {
            hidden: vec![512, 512, 512],
            aimer_hidden: vec![256, 256, 256],
            lambda1: 500.0,
            lambda2: 50.0,
            action_l2: 1.0,
            aimer_target_weight: 1.0,
            max_steps: None,
            other_targets: OtherTargets::Random,
            aimer_anchor_weight: 0.0,
            actor_aimer_weight: 0.0,
            polyak: 0.95,
            batch_size: 256,
            adam: AdamConfig::default(),
        }
    }
}

/// An aimer for one more task, trained on that task's replay against the
/// shared critic and actor (multi-task: transfer keeps `f` and `a`).
struct TaskAimer {
    task: String,
    net: Mlp,
    opt: Adam,
    /// The task's own goal coordinates and goal normaliser (saved as
    /// `goal_norm@<task>`), when they differ from the first aimer's; `None`:
    /// the first aimer's, shared (tasks on the same coordinates).
    goal: Option<TaskGoal>,
}

/// Goal coordinates of a task and the normaliser of its goals.
struct TaskGoal {
    indices: Vec<usize>,
    norm: Normalizer,
}

/// Checkpoint prefix of a named task's goal normaliser (`goal_norm@reach`).
pub fn goal_norm_prefix(task: &str) -> String {
    format!("goal_norm@{task}")
}

/// Checkpoint prefix of a named task's aimer (`aimer@push`); the first
/// aimer is also saved as plain `aimer`.
pub fn aimer_prefix(task: &str) -> String {
    format!("aimer@{task}")
}

/// The weights a node serving `task` loads: the file's `aimer@<task>`
/// tensors as its `aimer`. A file without task-named aimers (one task) is
/// returned as it is; a file with aimers for other tasks only is refused.
pub fn aimer_for(map: &TensorMap, task: &str) -> std::result::Result<TensorMap, LoadError> {
    let named: std::collections::BTreeSet<&str> = map
        .keys()
        .filter_map(|k| k.strip_prefix("aimer@"))
        .filter_map(|k| k.split('.').next())
        .collect();
    if named.is_empty() {
        return Ok(map.clone());
    }
    if !named.contains(task) {
        return Err(LoadError::NoAimer {
            task: task.to_string(),
            held: named.into_iter().collect::<Vec<_>>().join(", "),
        });
    }
    let own = format!("{}.", aimer_prefix(task));
    let own_goal = format!("{}.", goal_norm_prefix(task));
    let has_own_goal = map.keys().any(|k| k.starts_with(&own_goal));
    let replaced = |k: &str| {
        k.starts_with("aimer.")
            || k.starts_with("aimer@")
            || k.starts_with("goal_norm@")
            || (has_own_goal && k.starts_with("goal_norm."))
    };
    Ok(map
        .iter()
        .filter(|(k, _)| !replaced(k))
        .map(|(k, v)| (k.clone(), v.clone()))
        .chain(map.iter().filter_map(|(k, v)| {
            k.strip_prefix(&own)
                .map(|rest| (format!("aimer.{rest}"), v.clone()))
                .or_else(|| {
                    k.strip_prefix(&own_goal)
                        .map(|rest| (format!("goal_norm.{rest}"), v.clone()))
                })
        }))
        .collect())
}

/// Continuous PQM: critic, actor, their targets, one aimer per task.
pub struct ContinuousPqm {
    state_dim: usize,
    action_dim: usize,
    goal_indices: Vec<usize>,
    device: Device,
    config: ContinuousPqmConfig,
    critic: Mlp,
    actor: Mlp,
    critic_target: Mlp,
    actor_target: Mlp,
    aimer: Mlp,
    critic_opt: Adam,
    actor_opt: Adam,
    aimer_opt: Adam,
    /// The first aimer's task, when named (multi-task).
    task: Option<String>,
    /// Aimers of further tasks, after the first.
    extra: Vec<TaskAimer>,
    state_norm: Normalizer,
    goal_norm: Normalizer,
    metric_batch: MetricBatch,
    goal_batch: GoalBatch,
    /// Training the aimers alone ([`ContinuousAgent::freeze_metric`]).
    metric_frozen: bool,
    /// The state's difference blocks, which a target must keep (validity).
    differences: Vec<StateDifference>,
}

/// `softplus(x) = relu(x) + ln(1 + exp(-|x|))`, stable and differentiable.
fn softplus(x: &Tensor) -> candle_core::Result<Tensor> {
    x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?
}

impl ContinuousPqm {
    /// A fresh agent.
    pub fn new(
        state_dim: usize,
        action_dim: usize,
        goal_indices: Vec<usize>,
        config: ContinuousPqmConfig,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Self> {
        let dg = goal_indices.len();
        let critic = Mlp::new(
            &Mlps::sizes(2 * state_dim + action_dim, &config.hidden, 1),
            rng,
            device,
        )?;
        let actor = Mlp::new(
            &Mlps::sizes(2 * state_dim, &config.hidden, action_dim),
            rng,
            device,
        )?;
        let aimer = Mlp::new(
            &Mlps::sizes(state_dim + dg, &config.aimer_hidden, state_dim),
            rng,
            device,
        )?;
        Ok(Self {
            state_dim,
            action_dim,
            device: device.clone(),
            critic_target: critic.deep_copy()?,
            actor_target: actor.deep_copy()?,
            critic_opt: Adam::new(critic.vars(), config.adam)?,
            actor_opt: Adam::new(actor.vars(), config.adam)?,
            aimer_opt: Adam::new(aimer.vars(), config.adam)?,
            critic,
            actor,
            aimer,
            state_norm: Normalizer::new(state_dim),
            goal_norm: Normalizer::new(dg),
            goal_indices,
            config,
            task: None,
            extra: Vec::new(),
            metric_batch: MetricBatch::default(),
            goal_batch: GoalBatch::default(),
            metric_frozen: false,
            differences: Vec::new(),
        })
    }

    /// The agent for states with the difference blocks `differences`
    /// (the environment's [`pqm_envs::GoalEnv::state_differences`]), which
    /// the validity term holds targets to.
    pub fn with_state_differences(mut self, differences: Vec<StateDifference>) -> Self {
        self.differences = differences;
        self
    }

    /// Names the first aimer's task (it is then also saved as `aimer@<task>`).
    pub fn name_task(&mut self, task: &str) {
        self.task = Some(task.to_string());
    }

    /// Adds a fresh aimer for another task with the same goal coordinates,
    /// sharing critic, actor and normalisers; it is trained by
    /// [`ContinuousPqm::train_task_step`] with its index.
    pub fn add_aimer(&mut self, task: &str, rng: &mut ChaCha8Rng) -> Result<usize> {
        self.push_aimer(task, None, rng)
    }

    /// Adds a fresh aimer for a task whose goals constrain the state
    /// coordinates `indices` (its own goal normaliser), sharing critic,
    /// actor and the state normaliser: one metric serving tasks of
    /// different goal spaces. Returns its index.
    pub fn add_aimer_on(
        &mut self,
        task: &str,
        indices: Vec<usize>,
        rng: &mut ChaCha8Rng,
    ) -> Result<usize> {
        if indices.is_empty() || indices.iter().any(|&i| i >= self.state_dim) {
            return Err(crate::CoreError::Config(format!(
                "task `{task}`: goal coordinates {indices:?} do not fit states of {} coordinates",
                self.state_dim
            )));
        }
        let norm = Normalizer::new(indices.len());
        self.push_aimer(task, Some(TaskGoal { indices, norm }), rng)
    }

    fn push_aimer(
        &mut self,
        task: &str,
        goal: Option<TaskGoal>,
        rng: &mut ChaCha8Rng,
    ) -> Result<usize> {
        if self.aimer_tasks().iter().any(|t| t == task) {
            return Err(crate::CoreError::Config(format!(
                "task `{task}` has an aimer already"
            )));
        }
        let dg = goal
            .as_ref()
            .map_or(self.goal_indices.len(), |g| g.indices.len());
        let net = Mlp::new(
            &Mlps::sizes(
                self.state_dim + dg,
                &self.config.aimer_hidden,
                self.state_dim,
            ),
            rng,
            &self.device,
        )?;
        let opt = Adam::new(net.vars(), self.config.adam)?;
        self.extra.push(TaskAimer {
            task: task.to_string(),
            net,
            opt,
            goal,
        });
        Ok(self.extra.len())
    }

    /// Aimer `k`'s goal coordinates and goal normaliser.
    fn goal_of(&self, k: usize) -> (&[usize], &Normalizer) {
        match k.checked_sub(1).and_then(|e| self.extra[e].goal.as_ref()) {
            Some(g) => (&g.indices, &g.norm),
            None => (&self.goal_indices, &self.goal_norm),
        }
    }

    /// Aimer `k`'s goal coordinates and its goal normaliser, to update.
    fn goal_of_mut(&mut self, k: usize) -> (&[usize], &mut Normalizer) {
        match k.checked_sub(1).and_then(|e| self.extra[e].goal.as_mut()) {
            Some(g) => (&g.indices, &mut g.norm),
            None => (&self.goal_indices, &mut self.goal_norm),
        }
    }

    /// Updates the state normaliser and task `k`'s goal normaliser with a
    /// finished episode of that task.
    pub fn observe_task(&mut self, k: usize, episode: &Episode) {
        self.state_norm.update(&episode.states);
        let d = self.state_dim;
        let (indices, norm) = self.goal_of_mut(k);
        observe_goals(norm, episode, d, indices);
    }

    /// Starts task `k`'s goal normaliser afresh (a task whose aimer was not
    /// taken over in a transfer: the transferred statistics are of another
    /// task's goals).
    pub fn reset_goal_norm(&mut self, k: usize) {
        let (indices, norm) = self.goal_of_mut(k);
        *norm = Normalizer::new(indices.len());
    }

    /// Takes aimer `k` and its goal normaliser from the single-aimer
    /// weights `map` (`aimer.*`, `goal_norm.*`: see [`aimer_for`]), e.g.
    /// another run's aimer for a task of the same goal coordinates;
    /// nothing changes on error.
    pub fn load_aimer(&mut self, k: usize, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let (indices, norm) = self.goal_of(k);
        let mut norm = norm.clone();
        let dg = indices.len();
        crate::checkpoint::load_normalizer(map, "goal_norm", &mut norm)?;
        if norm.dim() != dg {
            return Err(LoadError::Unfit(format!(
                "the goal normaliser has {} coordinates, the task {dg}",
                norm.dim()
            )));
        }
        load_all(map, &[(self.aimer_net(k), "aimer")])?;
        *self.goal_of_mut(k).1 = norm;
        Ok(())
    }

    /// One optimisation step of task `k`'s aimer alone on that task's
    /// replay: critic, actor, their targets and the other aimers do not
    /// move (a new task learned on a frozen metric). Returns its loss.
    pub fn train_aimer_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<f32> {
        self.check_task(k)?;
        self.aimer_step(k, buffer, rng)
    }

    /// Updates task `k`'s goal normaliser alone with an episode of that
    /// task (the state normaliser, an input of the frozen metric, stays).
    pub fn observe_goals(&mut self, k: usize, episode: &Episode) -> Result<()> {
        self.check_task(k)?;
        let d = self.state_dim;
        let (indices, norm) = self.goal_of_mut(k);
        observe_goals(norm, episode, d, indices);
        Ok(())
    }

    /// Takes the task-agnostic part of `map` (critic, actor, their target
    /// networks, the state normaliser), leaving every aimer and goal
    /// normaliser; nothing changes on error.
    pub fn load_shared(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let mut state_norm = self.state_norm.clone();
        load_normalizer(map, "state_norm", &mut state_norm)?;
        load_all(
            map,
            &[
                (&self.critic, "critic"),
                (&self.actor, "actor"),
                (&self.critic_target, "critic_target"),
                (&self.actor_target, "actor_target"),
            ],
        )?;
        self.state_norm = state_norm;
        Ok(())
    }

    /// The index of the named task's aimer.
    pub fn task_index(&self, task: &str) -> Option<usize> {
        self.aimer_tasks().iter().position(|t| t == task)
    }

    /// The aimer's target states for task `k` (raw units, flat).
    pub fn aim_task(&self, k: usize, states: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        self.check_task(k)?;
        let s = self.norm_states(states)?;
        let h = self.aim_norm_with(k, &s, goals)?;
        let (mean, std) = self.stats()?;
        Ok(h.broadcast_mul(&std)?
            .broadcast_add(&mean)?
            .flatten_all()?
            .to_vec1()?)
    }

    /// The policy `a(s, h_k(s, g))` of task `k`.
    pub fn act_task(&self, k: usize, states: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        self.check_task(k)?;
        let s = self.norm_states(states)?;
        let h = self.aim_norm_with(k, &s, goals)?;
        Ok(Self::pre(&self.actor, &s, &h, true)?
            .tanh()?
            .flatten_all()?
            .to_vec1()?)
    }

    /// The named tasks, first aimer first (empty for an unnamed single task).
    pub fn aimer_tasks(&self) -> Vec<String> {
        self.task
            .iter()
            .cloned()
            .chain(self.extra.iter().map(|a| a.task.clone()))
            .collect()
    }

    fn check_task(&self, k: usize) -> Result<()> {
        if k > self.extra.len() {
            return Err(crate::CoreError::Config(format!(
                "no aimer {k}: this agent has {}",
                self.extra.len() + 1
            )));
        }
        Ok(())
    }

    /// Aimer `k` (0: the first).
    fn aimer_net(&self, k: usize) -> &Mlp {
        if k == 0 {
            &self.aimer
        } else {
            &self.extra[k - 1].net
        }
    }

    /// One optimisation step on task `k`'s replay: critic and actor (with
    /// the Bellman term on aimer `k`'s targets), then aimer `k`; the other
    /// aimers are untouched.
    pub fn train_task_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        self.check_task(k)?;
        let (value, actor) = self.metric_step(k, buffer, rng)?;
        let aimer = self.aimer_step(k, buffer, rng)?;
        Ok(StepLosses {
            value,
            aimer,
            actor,
        })
    }

    fn norm_states(&self, states: &[f32]) -> Result<Tensor> {
        Ok(matrix(
            &self.state_norm.normalize(states),
            self.state_dim,
            &self.device,
        )?)
    }

    /// `f(s, s', a)` for normalised state tensors.
    fn f(
        net: &Mlp,
        s: &Tensor,
        t: &Tensor,
        a: &Tensor,
        frozen: bool,
    ) -> candle_core::Result<Tensor> {
        let x = Tensor::cat(&[s, t, a], 1)?;
        let out = if frozen {
            net.forward_frozen(&x)?
        } else {
            net.forward(&x)?
        };
        softplus(&out)
    }

    /// Actor pre-activations for normalised `(s, s')`.
    fn pre(net: &Mlp, s: &Tensor, t: &Tensor, frozen: bool) -> candle_core::Result<Tensor> {
        let x = Tensor::cat(&[s, t], 1)?;
        if frozen {
            net.forward_frozen(&x)
        } else {
            net.forward(&x)
        }
    }

    /// Aimer `k`'s targets, normalised.
    fn aim_norm_with(&self, k: usize, s: &Tensor, goals: &[f32]) -> Result<Tensor> {
        let (indices, norm) = self.goal_of(k);
        let g = matrix(&norm.normalize(goals), indices.len(), &self.device)?;
        Ok(self.aimer_net(k).forward(&Tensor::cat(&[s, &g], 1)?)?)
    }

    /// The aimer's target states in raw units, flat.
    pub fn aim(&self, states: &[f32], goals: &[f32]) -> Result<Vec<f32>> {
        self.aim_task(0, states, goals)
    }

    /// `f(s, s', a(s, s'))`: the estimated steps from each `s` to its `s'`.
    pub fn estimate(&self, states: &[f32], targets: &[f32]) -> Result<Vec<f32>> {
        let s = self.norm_states(states)?;
        let t = self.norm_states(targets)?;
        let a = Self::pre(&self.actor, &s, &t, true)?.tanh()?;
        Ok(Self::f(&self.critic, &s, &t, &a, true)?
            .flatten_all()?
            .to_vec1()?)
    }

    /// The actor's actions `a(s, s')` toward given target states (raw units).
    pub fn act_toward(&self, states: &[f32], targets: &[f32]) -> Result<Vec<f32>> {
        let s = self.norm_states(states)?;
        let t = self.norm_states(targets)?;
        Ok(Self::pre(&self.actor, &s, &t, true)?
            .tanh()?
            .flatten_all()?
            .to_vec1()?)
    }

    /// `f(s, s', a)` for given actions.
    pub fn estimate_action(
        &self,
        states: &[f32],
        targets: &[f32],
        actions: &[f32],
    ) -> Result<Vec<f32>> {
        let s = self.norm_states(states)?;
        let t = self.norm_states(targets)?;
        let a = matrix(actions, self.action_dim, &self.device)?;
        Ok(Self::f(&self.critic, &s, &t, &a, true)?
            .flatten_all()?
            .to_vec1()?)
    }

    /// A snapshot of the first aimer, actor, critic and normalisers for
    /// fast single-sample inference ([`PqmInference`]).
    pub fn inference(&self) -> PqmInference {
        PqmInference {
            state_norm: self.state_norm.clone(),
            goal_norm: self.goal_norm.clone(),
            aimer: DenseMlp::from_mlp(&self.aimer),
            actor: DenseMlp::from_mlp(&self.actor),
            critic: DenseMlp::from_mlp(&self.critic),
        }
    }

    /// State, action and goal sizes.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.state_dim, self.action_dim, self.goal_indices.len())
    }

    fn stats(&self) -> Result<(Tensor, Tensor)> {
        let d = self.state_dim;
        Ok((
            Tensor::from_slice(self.state_norm.mean(), (1, d), &self.device)?,
            Tensor::from_slice(self.state_norm.std(), (1, d), &self.device)?,
        ))
    }

    fn metric_step(
        &mut self,
        k: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<(f32, f32)> {
        let b = self.config.batch_size;
        buffer.sample_metric(b, self.config.other_targets, rng, &mut self.metric_batch);
        let mb = &self.metric_batch;
        let s = self.norm_states(&mb.states)?;
        let n = self.norm_states(&mb.next_states)?;
        let t = self.norm_states(&mb.targets)?;
        let a = matrix(&mb.actions, self.action_dim, &self.device)?;
        let a_next = Self::pre(&self.actor_target, &n, &t, true)?.tanh()?;
        let rest: Vec<f32> = Self::f(&self.critic_target, &n, &t, &a_next, true)?
            .flatten_all()?
            .to_vec1()?;
        let cap = self.config.max_steps.unwrap_or(f32::INFINITY);
        let y2: Vec<f32> = (0..b)
            .map(|i| (1.0 + (1.0 - mb.target_is_next[i]) * rest[i]).min(cap))
            .collect();
        let mut y = vec![1.0f32; b];
        y.extend(y2);
        let y = Tensor::from_vec(y, (2 * b, 1), &self.device)?;
        let ss = Tensor::cat(&[&s, &s], 0)?;
        let tt = Tensor::cat(&[&n, &t], 0)?;
        let aa = Tensor::cat(&[&a, &a], 0)?;
        let f = Self::f(&self.critic, &ss, &tt, &aa, false)?;
        let mut critic_loss = ((f - y)?.sqr()?.mean_all()? * 2.0)?;
        let (w, wa) = (
            self.config.aimer_target_weight,
            self.config.actor_aimer_weight,
        );
        // One goal batch and the aimer's targets for it serve both terms on
        // those targets (the critic's and the actor's); the aimer is frozen.
        let aimed = if w > 0.0 || wa > 0.0 {
            buffer.sample_goal(b, rng, &mut self.goal_batch);
            Some(self.goal_batch_targets(k)?)
        } else {
            None
        };
        if let Some((sg, h)) = aimed.as_ref().filter(|_| w > 0.0) {
            critic_loss = (critic_loss + (self.aimer_target_loss(sg, h)? * f64::from(w))?)?;
        }
        self.critic_opt.backward_step(&critic_loss)?;
        // Actor through the frozen critic.
        let pre = Self::pre(&self.actor, &s, &t, false)?;
        let f_pi = Self::f(&self.critic, &s, &t, &pre.tanh()?, true)?;
        let l2 = f64::from(self.config.action_l2);
        let mut actor_loss = (f_pi.mean_all()? + (pre.sqr()?.mean_all()? * l2)?)?;
        if let Some((sg, h)) = aimed.as_ref().filter(|_| wa > 0.0) {
            let pre_h = Self::pre(&self.actor, sg, h, false)?;
            let f_h = Self::f(&self.critic, sg, h, &pre_h.tanh()?, true)?;
            let on_aimer = (f_h.mean_all()? + (pre_h.sqr()?.mean_all()? * l2)?)?;
            actor_loss = (actor_loss + (on_aimer * f64::from(wa))?)?;
        }
        self.actor_opt.backward_step(&actor_loss)?;
        Ok((critic_loss.to_scalar()?, actor_loss.to_scalar()?))
    }

    /// The goal batch's states and aimer `k`'s targets for them, both
    /// normalised (aimer frozen).
    fn goal_batch_targets(&self, k: usize) -> Result<(Tensor, Tensor)> {
        let gb = &self.goal_batch;
        let s = self.norm_states(&gb.states)?;
        let (indices, norm) = self.goal_of(k);
        let g = matrix(&norm.normalize(&gb.goals), indices.len(), &self.device)?;
        let h = self
            .aimer_net(k)
            .forward_frozen(&Tensor::cat(&[&s, &g], 1)?)?;
        Ok((s, h))
    }

    /// The Bellman residual of the critic on the aimer's targets `h` for the
    /// goal batch's states `s` (see
    /// [`ContinuousPqmConfig::aimer_target_weight`]).
    fn aimer_target_loss(&self, s: &Tensor, h: &Tensor) -> Result<Tensor> {
        let gb = &self.goal_batch;
        let n = self.norm_states(&gb.next_states)?;
        let a = matrix(&gb.actions, self.action_dim, &self.device)?;
        let a_next = Self::pre(&self.actor_target, &n, h, true)?.tanh()?;
        let mut y = (Self::f(&self.critic_target, &n, h, &a_next, true)? + 1.0)?;
        if let Some(cap) = self.config.max_steps {
            y = y.minimum(f64::from(cap))?;
        }
        let f = Self::f(&self.critic, s, h, &a, false)?;
        Ok((f - y)?.sqr()?.mean_all()?)
    }

    fn aimer_step(&mut self, k: usize, buffer: &ReplayBuffer, rng: &mut ChaCha8Rng) -> Result<f32> {
        let b = self.config.batch_size;
        let indices = self.goal_of(k).0.to_vec();
        let dg = indices.len();
        buffer.sample_goal(b, rng, &mut self.goal_batch);
        let s = self.norm_states(&self.goal_batch.states)?;
        let goals = self.goal_batch.goals.clone();
        let h = self.aim_norm_with(k, &s, &goals)?;
        let a = Self::pre(&self.actor, &s, &h, true)?.tanh()?;
        let f = Self::f(&self.critic, &s, &h, &a, true)?;
        let (mean, std) = self.stats()?;
        let raw = h.broadcast_mul(&std)?.broadcast_add(&mean)?;
        let idx = Tensor::from_vec(
            indices.iter().map(|&i| i as u32).collect::<Vec<_>>(),
            dg,
            &self.device,
        )?;
        let g = matrix(&goals, dg, &self.device)?;
        let dist = ((raw.index_select(&idx, 1)? - g)?.sqr()?.sum(1)? + 1e-8)?.sqrt()?;
        let v = self.validity(&h, &raw)?;
        let c = &self.config;
        let mut loss = ((f.mean_all()? + (dist.mean_all()? * f64::from(c.lambda1))?)?
            + (v.mean_all()? * f64::from(c.lambda2))?)?;
        if c.aimer_anchor_weight > 0.0 {
            let w = f64::from(c.aimer_anchor_weight);
            let anchor = self.norm_states(&self.goal_batch.goal_states)?;
            let mask = Tensor::from_slice(&self.goal_batch.goal_from_state, (b, 1), &self.device)?;
            let sq = (h - anchor)?.sqr()?.sum_keepdim(1)?;
            loss = (loss + ((sq * mask)?.mean_all()? * w)?)?;
        }
        if k == 0 {
            self.aimer_opt.backward_step(&loss)?;
        } else {
            self.extra[k - 1].opt.backward_step(&loss)?;
        }
        Ok(loss.to_scalar()?)
    }

    /// The validity penalty per sample (see the module doc).
    fn validity(&self, h_norm: &Tensor, raw: &Tensor) -> candle_core::Result<Tensor> {
        let mut v = (h_norm.abs()? - 3.0)?.relu()?.sqr()?.sum(1)?;
        for d in &self.differences {
            let minuend = raw.narrow(1, d.minuend, d.len)?;
            let subtrahend = raw.narrow(1, d.subtrahend, d.len)?;
            let diff = raw.narrow(1, d.at, d.len)?;
            let incons = ((diff - (minuend - subtrahend)?)? * d.per_unit)?
                .sqr()?
                .sum(1)?;
            v = (v + incons)?;
        }
        Ok(v)
    }
}

impl ContinuousPqm {
    /// Every network with its checkpoint prefix: what `weights` saves and
    /// `load_weights` restores.
    fn nets(&self) -> Vec<(&Mlp, String)> {
        let mut nets = vec![
            (&self.critic, "critic".to_string()),
            (&self.actor, "actor".to_string()),
            (&self.critic_target, "critic_target".to_string()),
            (&self.actor_target, "actor_target".to_string()),
            (&self.aimer, "aimer".to_string()),
        ];
        nets.extend(self.extra.iter().map(|a| (&a.net, aimer_prefix(&a.task))));
        nets
    }
}

/// `(&Mlp, &str)` pairs for [`named_all`] and [`load_all`].
fn borrowed<'a>(nets: &'a [(&'a Mlp, String)]) -> Vec<(&'a Mlp, &'a str)> {
    nets.iter().map(|(n, p)| (*n, p.as_str())).collect()
}

impl ContinuousPqm {
    /// Polyak update of the critic's and the actor's target networks.
    pub fn update_targets(&mut self) -> Result<()> {
        self.critic_target
            .polyak_from(&self.critic, self.config.polyak)?;
        self.actor_target
            .polyak_from(&self.actor, self.config.polyak)?;
        Ok(())
    }
}

impl Agent for ContinuousPqm {
    type Action = Vec<f32>;

    fn act(&self, task: usize, states: &[f32], goals: &[f32]) -> Result<Vec<Vec<f32>>> {
        Ok(action_rows(
            &self.act_task(task, states, goals)?,
            self.action_dim,
        ))
    }

    fn observe(&mut self, task: usize, episode: &Episode) -> Result<()> {
        if self.metric_frozen {
            return self.observe_goals(task, episode);
        }
        self.check_task(task)?;
        self.observe_task(task, episode);
        Ok(())
    }

    fn train_step(
        &mut self,
        task: usize,
        buffer: &ReplayBuffer,
        rng: &mut ChaCha8Rng,
    ) -> Result<StepLosses> {
        if self.metric_frozen {
            let aimer = self.train_aimer_step(task, buffer, rng)?;
            return Ok(StepLosses {
                aimer,
                ..StepLosses::default()
            });
        }
        self.train_task_step(task, buffer, rng)
    }

    /// The critic's and actor's targets follow once per cycle (none on a
    /// frozen metric).
    fn end_cycle(&mut self) -> Result<()> {
        if self.metric_frozen {
            return Ok(());
        }
        self.update_targets()
    }

    fn weights(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = named_all(&borrowed(&self.nets()));
        if let Some(task) = &self.task {
            out.extend(self.aimer.named_tensors(&aimer_prefix(task)));
        }
        out.extend(input_normalizer_tensors(&self.state_norm, &self.goal_norm)?);
        for a in &self.extra {
            if let Some(g) = &a.goal {
                out.extend(normalizer_tensors(&g.norm, &goal_norm_prefix(&a.task))?);
            }
        }
        Ok(out)
    }

    fn optimizer_state(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.critic_opt.named_tensors("critic_opt")?;
        out.extend(self.actor_opt.named_tensors("actor_opt")?);
        out.extend(self.aimer_opt.named_tensors("aimer_opt")?);
        for a in &self.extra {
            out.extend(a.opt.named_tensors(&format!("aimer_opt@{}", a.task))?);
        }
        Ok(out)
    }

    fn load_optimizer_state(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.critic_opt.load_named(map, "critic_opt")?;
        self.actor_opt.load_named(map, "actor_opt")?;
        self.aimer_opt.load_named(map, "aimer_opt")?;
        for a in &mut self.extra {
            a.opt.load_named(map, &format!("aimer_opt@{}", a.task))?;
        }
        Ok(())
    }

    fn load_weights(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let (mut state_norm, mut goal_norm) = (self.state_norm.clone(), self.goal_norm.clone());
        load_input_normalizers(map, &mut state_norm, &mut goal_norm)?;
        let mut task_norms = Vec::new();
        for a in &self.extra {
            if let Some(g) = &a.goal {
                let mut norm = g.norm.clone();
                load_normalizer(map, &goal_norm_prefix(&a.task), &mut norm)?;
                task_norms.push(norm);
            }
        }
        load_all(map, &borrowed(&self.nets()))?;
        (self.state_norm, self.goal_norm) = (state_norm, goal_norm);
        let mut norms = task_norms.into_iter();
        for a in &mut self.extra {
            if let Some(g) = a.goal.as_mut() {
                g.norm = norms.next().expect("one per task with its own goals");
            }
        }
        Ok(())
    }
}

impl ContinuousAgent for ContinuousPqm {
    fn aim(&self, states: &[f32], goals: &[f32]) -> Result<Option<Vec<f32>>> {
        Ok(Some(ContinuousPqm::aim(self, states, goals)?))
    }

    fn estimate(&self, states: &[f32], targets: &[f32]) -> Result<Option<Vec<f32>>> {
        Ok(Some(ContinuousPqm::estimate(self, states, targets)?))
    }

    fn load_metric(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        let mut goal_norm = self.goal_norm.clone();
        load_normalizer(map, "goal_norm", &mut goal_norm)?;
        ContinuousPqm::load_shared(self, map)?;
        self.goal_norm = goal_norm;
        Ok(())
    }

    fn load_shared(&mut self, map: &TensorMap) -> std::result::Result<(), LoadError> {
        ContinuousPqm::load_shared(self, map)
    }

    fn load_task_aimer(&mut self, k: usize, map: &TensorMap) -> std::result::Result<(), LoadError> {
        self.check_task(k)
            .map_err(|e| LoadError::Refused(e.to_string()))?;
        self.load_aimer(k, map)
    }

    fn reset_task_goal_norm(&mut self, k: usize) -> Result<()> {
        self.check_task(k)?;
        self.reset_goal_norm(k);
        Ok(())
    }

    fn freeze_metric(&mut self) -> Result<()> {
        self.metric_frozen = true;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay::ReplayShape;
    use rand::SeedableRng;

    fn set(net: &Mlp, values: &[&[f32]]) {
        for (v, d) in net.vars().iter().zip(values) {
            v.set(&Tensor::from_slice(d, v.dims(), v.device()).unwrap())
                .unwrap();
        }
    }

    fn sp(x: f64) -> f64 {
        (1.0 + x.exp()).ln()
    }

    /// The tiny agent's critic as it is now, `f(s, t, a) = softplus(w . (s, t, a) + b)`.
    fn linear_critic(agent: &ContinuousPqm) -> impl Fn(f64, f64, f64) -> f64 {
        let v = |i: usize| -> Vec<f64> {
            agent.critic.vars()[i]
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
                .into_iter()
                .map(f64::from)
                .collect()
        };
        let (w, b) = (v(0), v(1));
        move |s, t, a| sp(w[0] * s + w[1] * t + w[2] * a + b[0])
    }

    /// 1-d states, 1-d actions, linear nets: hand-computed losses.
    fn tiny(batch: usize) -> (ContinuousPqm, ReplayBuffer) {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let config = ContinuousPqmConfig {
            hidden: vec![],
            aimer_hidden: vec![],
            aimer_target_weight: 0.0,
            batch_size: batch,
            ..Default::default()
        };
        let agent = ContinuousPqm::new(1, 1, vec![0], config, &mut rng, &Device::Cpu).unwrap();
        // critic f = softplus(s + 2 t + 0.5 a); actor pre = t - s; aimer h = 0.5 s + g.
        for net in [&agent.critic, &agent.critic_target] {
            set(net, &[&[1.0, 2.0, 0.5], &[0.0]]);
        }
        for net in [&agent.actor, &agent.actor_target] {
            set(net, &[&[-1.0, 1.0], &[0.0]]);
        }
        set(&agent.aimer, &[&[0.5, 1.0], &[0.0]]);
        let shape = ReplayShape {
            state_dim: 1,
            action_dim: 1,
            goal_dim: 1,
            episode_len: 2,
        };
        let mut buffer = ReplayBuffer::new(shape, 100, 4.0, vec![0]);
        buffer.push(&Episode {
            states: vec![0.0, 0.5, 1.0],
            actions: vec![0.25, -0.5],
            goal: vec![2.0],
        });
        (agent, buffer)
    }

    #[test]
    fn critic_and_actor_losses_match_hand_computation() {
        let (mut agent, buffer) = tiny(6);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut probe = rng.clone();
        let mut mb = MetricBatch::default();
        buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
        let f = |s: f64, t: f64, a: f64| sp(s + 2.0 * t + 0.5 * a);
        let (mut critic, mut actor) = (0.0, 0.0);
        for i in 0..6 {
            let (s, a, n, t) = (
                mb.states[i] as f64,
                mb.actions[i] as f64,
                mb.next_states[i] as f64,
                mb.targets[i] as f64,
            );
            let rest = if n == t { 0.0 } else { f(n, t, (t - n).tanh()) };
            critic += ((f(s, n, a) - 1.0).powi(2) + (f(s, t, a) - 1.0 - rest).powi(2)) / 6.0;
        }
        // `estimate` is f(s, s', a(s, s')) with the actor's action.
        let estimates = agent.estimate(&mb.states, &mb.targets).unwrap();
        for ((&s, &t), &e) in mb.states.iter().zip(&mb.targets).zip(&estimates) {
            let (s, t) = (f64::from(s), f64::from(t));
            assert!((f64::from(e) - f(s, t, (t - s).tanh())).abs() < 1e-5);
            actor += (t - s).powi(2) / 6.0;
        }
        let (c, a) = agent.metric_step(0, &buffer, &mut rng).unwrap();
        assert!((f64::from(c) - critic).abs() < 1e-4, "{c} vs {critic}");
        // The actor loss uses the critic after its Adam step (actor unchanged then):
        // mean f_new(s, t, tanh(t - s)) + mean (t - s)^2.
        let f_new = linear_critic(&agent);
        for i in 0..6 {
            let (s, t) = (mb.states[i] as f64, mb.targets[i] as f64);
            actor += f_new(s, t, (t - s).tanh()) / 6.0;
        }
        assert!((f64::from(a) - actor).abs() < 1e-4, "{a} vs {actor}");
    }

    #[test]
    fn critic_loss_includes_the_bellman_term_on_aimer_targets() {
        let (mut agent, buffer) = tiny(6);
        agent.config.aimer_target_weight = 0.5;
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut probe = rng.clone();
        let (mut mb, mut gb) = (MetricBatch::default(), GoalBatch::default());
        buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
        buffer.sample_goal(6, &mut probe, &mut gb);
        let f = |s: f64, t: f64, a: f64| sp(s + 2.0 * t + 0.5 * a);
        let mut expected = 0.0;
        for i in 0..6 {
            let (s, a, n, t) = (
                mb.states[i] as f64,
                mb.actions[i] as f64,
                mb.next_states[i] as f64,
                mb.targets[i] as f64,
            );
            let rest = if n == t { 0.0 } else { f(n, t, (t - n).tanh()) };
            expected += ((f(s, n, a) - 1.0).powi(2) + (f(s, t, a) - 1.0 - rest).powi(2)) / 6.0;
        }
        for i in 0..6 {
            let (s, a, n, g) = (
                gb.states[i] as f64,
                gb.actions[i] as f64,
                gb.next_states[i] as f64,
                gb.goals[i] as f64,
            );
            let h = 0.5 * s + g; // the aimer's target, never reached exactly
            let y = 1.0 + f(n, h, (h - n).tanh());
            expected += 0.5 * (f(s, h, a) - y).powi(2) / 6.0;
        }
        let aimer_before = agent.aimer.snapshot();
        let (c, _) = agent.metric_step(0, &buffer, &mut rng).unwrap();
        assert!((f64::from(c) - expected).abs() < 1e-4, "{c} vs {expected}");
        assert_eq!(
            aimer_before,
            agent.aimer.snapshot(),
            "the aimer is frozen here"
        );
    }

    #[test]
    fn the_actor_can_also_be_trained_toward_the_aimers_targets() {
        let (mut agent, buffer) = tiny(6);
        agent.config.actor_aimer_weight = 2.0;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut probe = rng.clone();
        let (mut mb, mut gb) = (MetricBatch::default(), GoalBatch::default());
        buffer.sample_metric(6, OtherTargets::Random, &mut probe, &mut mb);
        buffer.sample_goal(6, &mut probe, &mut gb);
        let aimer_before = agent.aimer.snapshot();
        let (_, a) = agent.metric_step(0, &buffer, &mut rng).unwrap();
        // The actor's loss is taken with the critic after its step.
        let critic = linear_critic(&agent);
        let f_new = |s: f64, t: f64| {
            let a = (t - s).tanh(); // actor pre = t - s
            critic(s, t, a) + (t - s).powi(2)
        };
        let on_data: f64 = (0..6)
            .map(|i| f_new(mb.states[i] as f64, mb.targets[i] as f64) / 6.0)
            .sum();
        let on_aimer: f64 = (0..6)
            .map(|i| {
                let (s, g) = (gb.states[i] as f64, gb.goals[i] as f64);
                f_new(s, 0.5 * s + g) / 6.0 // h(s, g) = 0.5 s + g
            })
            .sum();
        let expected = on_data + 2.0 * on_aimer;
        assert!((f64::from(a) - expected).abs() < 1e-4, "{a} vs {expected}");
        assert!(on_aimer > 1e-3, "the aimer's part must count");
        assert_eq!(aimer_before, agent.aimer.snapshot(), "aimer frozen");
    }

    #[test]
    fn transfer_takes_metric_actor_and_normalisers_and_keeps_the_fresh_aimer() {
        let (source, _) = tiny(4);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut fresh =
            ContinuousPqm::new(1, 1, vec![0], source.config.clone(), &mut rng, &Device::Cpu)
                .unwrap();
        let aimer_before = fresh.aimer.snapshot();
        assert_ne!(fresh.critic.snapshot(), source.critic.snapshot());
        let map: TensorMap = source.weights().unwrap().into_iter().collect();
        fresh.load_metric(&map).unwrap();
        for (a, b) in [
            (&fresh.critic, &source.critic),
            (&fresh.actor, &source.actor),
            (&fresh.critic_target, &source.critic_target),
            (&fresh.actor_target, &source.actor_target),
        ] {
            assert_eq!(a.snapshot(), b.snapshot());
        }
        assert_eq!(
            fresh.aimer.snapshot(),
            aimer_before,
            "the aimer stays fresh"
        );
        // Networks of another size are refused and nothing changes.
        let mut other = ContinuousPqm::new(
            1,
            1,
            vec![0],
            ContinuousPqmConfig {
                hidden: vec![3],
                ..source.config.clone()
            },
            &mut rng,
            &Device::Cpu,
        )
        .unwrap();
        let before = other.critic.snapshot();
        assert!(other.load_metric(&map).is_err());
        assert_eq!(other.critic.snapshot(), before);
    }

    /// The tiny agent's aimer loss over `gb` by hand: `h(s, g) = 0.5 s + g`
    /// (normalisers are the identity before any update), lambda1 500,
    /// lambda2 50, and the anchor with weight `anchor_w`.
    fn expected_aimer_loss(gb: &GoalBatch, anchor_w: f64) -> f64 {
        let n = gb.goals.len();
        (0..n)
            .map(|i| {
                let (s, g) = (gb.states[i] as f64, gb.goals[i] as f64);
                let h = 0.5 * s + g;
                let f = sp(s + 2.0 * h + 0.5 * (h - s).tanh());
                let d = ((h - g).powi(2) + 1e-8).sqrt();
                let v = (h.abs() - 3.0).max(0.0).powi(2);
                let anchor =
                    f64::from(gb.goal_from_state[i]) * (h - gb.goal_states[i] as f64).powi(2);
                (f + 500.0 * d + 50.0 * v + anchor_w * anchor) / n as f64
            })
            .sum()
    }

    #[test]
    fn aimer_loss_matches_hand_computation_and_leaves_critic_and_actor_alone() {
        let (mut agent, buffer) = tiny(5);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut probe = rng.clone();
        let mut gb = GoalBatch::default();
        buffer.sample_goal(5, &mut probe, &mut gb);
        let expected = expected_aimer_loss(&gb, 0.0);
        // h(s, g) = 0.5 s + g in raw units (identity normalisers); DDPG has no aimer.
        let h = ContinuousAgent::aim(&agent, &[0.5], &[2.0])
            .unwrap()
            .expect("PQM has an aimer");
        assert!((h[0] - 2.25).abs() < 1e-6, "{h:?}");
        let frozen = (agent.critic.snapshot(), agent.actor.snapshot());
        let aimer_before = agent.aimer.snapshot();
        let loss = agent.aimer_step(0, &buffer, &mut rng).unwrap();
        assert!(
            (f64::from(loss) - expected).abs() < 1e-3 * expected.max(1.0),
            "{loss} vs {expected}"
        );
        assert_ne!(
            aimer_before,
            agent.aimer.snapshot(),
            "the aimer step trains the aimer"
        );
        assert_eq!(
            frozen,
            (agent.critic.snapshot(), agent.actor.snapshot()),
            "the aimer step must not move critic or actor"
        );
    }

    #[test]
    fn the_aimer_anchor_adds_its_distance_to_the_state_each_relabelled_goal_came_from() {
        let (mut agent, buffer) = tiny(5);
        agent.config.aimer_anchor_weight = 3.0;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mut probe = rng.clone();
        let mut gb = GoalBatch::default();
        buffer.sample_goal(5, &mut probe, &mut gb);
        let expected = expected_aimer_loss(&gb, 3.0);
        assert!(
            gb.goal_from_state.contains(&1.0),
            "no relabelled goal drawn"
        );
        let loss = agent.aimer_step(0, &buffer, &mut rng).unwrap();
        assert!(
            (f64::from(loss) - expected).abs() < 1e-3 * expected.max(1.0),
            "{loss} vs {expected}"
        );
    }

    #[test]
    fn each_task_trains_its_own_aimer_and_weights_name_them() {
        let (mut agent, buffer) = tiny(6);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        agent.name_task("push");
        assert_eq!(agent.add_aimer("pick_and_place", &mut rng).unwrap(), 1);
        assert!(agent.add_aimer("push", &mut rng).is_err());
        assert_eq!(agent.aimer_tasks(), ["push", "pick_and_place"]);
        let (first, second) = (agent.aimer.snapshot(), agent.extra[0].net.snapshot());
        agent.train_task_step(1, &buffer, &mut rng).unwrap();
        assert_eq!(first, agent.aimer.snapshot(), "task 1's step moved aimer 0");
        assert_ne!(second, agent.extra[0].net.snapshot());
        agent.train_task_step(0, &buffer, &mut rng).unwrap();
        assert_ne!(first, agent.aimer.snapshot());
        assert!(agent.train_task_step(2, &buffer, &mut rng).is_err());
        // The weights name both aimers; a node of either task loads its own.
        let map: TensorMap = agent.weights().unwrap().into_iter().collect();
        assert!(
            map.contains_key("aimer@push.0.weight")
                && map.contains_key("aimer@pick_and_place.0.weight")
        );
        let pnp = aimer_for(&map, "pick_and_place").unwrap();
        let mut served = tiny(6).0;
        served.load_weights(&pnp).unwrap();
        assert_eq!(served.aimer.snapshot(), agent.extra[0].net.snapshot());
        served
            .load_weights(&aimer_for(&map, "push").unwrap())
            .unwrap();
        assert_eq!(served.aimer.snapshot(), agent.aimer.snapshot());
        let err = aimer_for(&map, "slide").unwrap_err().to_string();
        assert!(
            err.contains("push, pick_and_place") || err.contains("pick_and_place, push"),
            "{err}"
        );
        // A one-task file is taken as it is.
        let single: TensorMap = served.weights().unwrap().into_iter().collect();
        assert_eq!(aimer_for(&single, "slide").unwrap().len(), single.len());
        // Resume: networks and optimisers of every aimer round-trip.
        let mut again = tiny(6).0;
        again.name_task("push");
        again.add_aimer("pick_and_place", &mut rng).unwrap();
        again.load_weights(&map).unwrap();
        let opt: TensorMap = agent.optimizer_state().unwrap().into_iter().collect();
        again.load_optimizer_state(&opt).unwrap();
        assert_eq!(again.extra[0].net.snapshot(), agent.extra[0].net.snapshot());
    }

    #[test]
    fn softplus_is_stable_and_non_negative() {
        let x = Tensor::new(&[-200.0f32, -1.0, 0.0, 1.0, 200.0], &Device::Cpu).unwrap();
        let y: Vec<f32> = softplus(&x).unwrap().to_vec1().unwrap();
        assert!(y.iter().all(|v| v.is_finite() && *v >= 0.0), "{y:?}");
        assert!((y[2] - 2f32.ln()).abs() < 1e-6 && (y[4] - 200.0).abs() < 1e-3);
    }
}

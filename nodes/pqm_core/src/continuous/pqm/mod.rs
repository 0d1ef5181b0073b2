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
//! Validity `v(h)`, per sample: `sum_j relu(|h_j| - k)^2` over the
//! normalised coordinates (a target state stays within `k` =
//! `validity_sigmas`, 3 by default, standard deviations of the states
//! seen), plus, for every block of coordinates
//! the environment declares a difference of two others
//! ([`pqm_envs::StateDifference`]; Fetch: the relative position `obs[6..9]`
//! of `obs[3..6] - obs[0..3]`), the squared inconsistency in its units (1 cm).

use super::inference::PqmInference;
use super::{action_rows, ContinuousAgent, Mlps};
use crate::agent::{Agent, StepLosses};
use crate::checkpoint::{load_normalizer, normalizer_tensors, LoadError, TensorMap};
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
    /// The validity penalty's box: a target coordinate more than this many
    /// standard deviations of the states seen from their mean is penalised
    /// (ours: the paper does not say how validity is judged; 3, the
    /// default, is what it always was). Pick-and-place's highest goals lie
    /// about 7 deviations above the states' mean object height (most
    /// states rest on the table): a box of 3 keeps every target below
    /// 0.21 m of lift (docs/RESULTS.md).
    #[serde(skip_serializing_if = "is_default_validity_sigmas")]
    pub validity_sigmas: f32,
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
    /// A new task on a frozen metric ([`ContinuousAgent::freeze_metric`]):
    /// the Adam rate at which the critic alone goes on learning from the new
    /// task's replay (its loss with the Bellman term on the new aimer's
    /// targets; its target network follows once a cycle), so the new aimer
    /// cannot go on exploiting the errors of a critic that never sees its
    /// targets (not in the paper; 0, the default, freezes the critic too).
    /// The actor, its target and the state normaliser stay as they are,
    /// so the policy of every other task is unchanged.
    pub new_task_critic_lr: f64,
    /// Each optimisation step's critic update on a second thread beside the
    /// actor's and the aimer's, which then read the critic as the step found
    /// it instead of as its update left it (ours, to train on both cores:
    /// docs/BENCHMARKS.md; `false`, the default, is the sequential order of
    /// every earlier result). Reproducible from the seed and exactly
    /// resumable, but its numbers are its own.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub parallel_updates: bool,
    /// Polyak decay of the target networks (0.95).
    pub polyak: f64,
    /// Minibatch size (256).
    pub batch_size: usize,
    /// Adam settings (lr 1e-3).
    pub adam: AdamConfig,
}

/// [`ContinuousPqmConfig::validity_sigmas`]'s default.
const DEFAULT_VALIDITY_SIGMAS: f32 = 3.0;

fn is_default_validity_sigmas(x: &f32) -> bool {
    *x == DEFAULT_VALIDITY_SIGMAS
}

impl Default for ContinuousPqmConfig {
    fn default() -> Self {
        Self {
            hidden: vec![512, 512, 512],
            aimer_hidden: vec![256, 256, 256],
            lambda1: 500.0,
            lambda2: 50.0,
            validity_sigmas: DEFAULT_VALIDITY_SIGMAS,
            action_l2: 1.0,
            aimer_target_weight: 1.0,
            max_steps: None,
            other_targets: OtherTargets::Random,
            aimer_anchor_weight: 0.0,
            actor_aimer_weight: 0.0,
            new_task_critic_lr: 0.0,
            parallel_updates: false,
            polyak: 0.95,
            batch_size: 256,
            adam: AdamConfig::default(),
        }
    }
}

/// One aimer `h_k(s, g)`: a task's, trained on that task's replay against
/// the shared critic and actor (multi-task: transfer keeps `f` and `a`).
struct Aimer {
    /// The task's name; `None` for a single task's aimer (then the only one).
    task: Option<String>,
    net: Mlp,
    opt: Adam,
    /// Which of the agent's `goals` it reads its goals through.
    goal: usize,
}

/// Goal coordinates of a task and the normaliser of its goals, saved under
/// `key` (`goal_norm`, or `goal_norm@<task>` for a task on coordinates of
/// its own). Aimers of tasks on the same coordinates share one.
struct TaskGoal {
    key: String,
    indices: Vec<usize>,
    norm: Normalizer,
}

/// Checkpoint prefix of a named task's goal normaliser (`goal_norm@reach`).
pub fn goal_norm_prefix(task: &str) -> String {
    format!("goal_norm@{task}")
}

/// Checkpoint prefix of a named task's aimer (`aimer@push`); the first
/// aimer is also saved as plain `aimer` (the files' layout before named
/// aimers, which single-task runs still have).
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
    device: Device,
    config: ContinuousPqmConfig,
    critic: Mlp,
    actor: Mlp,
    critic_target: Mlp,
    actor_target: Mlp,
    critic_opt: Adam,
    actor_opt: Adam,
    /// The aimers, indexed by task from 0 (never empty).
    aimers: Vec<Aimer>,
    /// The goal coordinates and normalisers the aimers read goals through.
    goals: Vec<TaskGoal>,
    state_norm: Normalizer,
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
            aimers: vec![Aimer {
                task: None,
                opt: Adam::new(aimer.vars(), config.adam)?,
                net: aimer,
                goal: 0,
            }],
            goals: vec![TaskGoal {
                key: "goal_norm".into(),
                indices: goal_indices,
                norm: Normalizer::new(dg),
            }],
            critic,
            actor,
            state_norm: Normalizer::new(state_dim),
            config,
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
        self.aimers[0].task = Some(task.to_string());
    }

    /// Adds a fresh aimer for another task with the same goal coordinates,
    /// sharing critic, actor and normalisers; it is trained by
    /// [`ContinuousPqm::train_task_step`] with its index.
    pub fn add_aimer(&mut self, task: &str, rng: &mut ChaCha8Rng) -> Result<usize> {
        self.push_aimer(task, 0, rng)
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
        self.goals.push(TaskGoal {
            key: goal_norm_prefix(task),
            norm: Normalizer::new(indices.len()),
            indices,
        });
        let goal = self.goals.len() - 1;
        self.push_aimer(task, goal, rng).inspect_err(|_| {
            self.goals.pop();
        })
    }

    /// Adds a fresh aimer for `task` reading its goals through `goals[goal]`.
    fn push_aimer(&mut self, task: &str, goal: usize, rng: &mut ChaCha8Rng) -> Result<usize> {
        if self.task_index(task).is_some() {
            return Err(crate::CoreError::Config(format!(
                "task `{task}` has an aimer already"
            )));
        }
        let dg = self.goals[goal].indices.len();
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
        self.aimers.push(Aimer {
            task: Some(task.to_string()),
            net,
            opt,
            goal,
        });
        Ok(self.aimers.len() - 1)
    }

    /// Aimer `k`'s goal coordinates and goal normaliser.
    fn goal_of(&self, k: usize) -> (&[usize], &Normalizer) {
        let g = &self.goals[self.aimers[k].goal];
        (&g.indices, &g.norm)
    }

    /// Aimer `k`'s goal coordinates and its goal normaliser, to update.
    fn goal_of_mut(&mut self, k: usize) -> (&[usize], &mut Normalizer) {
        let g = &mut self.goals[self.aimers[k].goal];
        (&g.indices, &mut g.norm)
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
        load_all(map, &[(&self.aimers[k].net, "aimer")])?;
        *self.goal_of_mut(k).1 = norm;
        Ok(())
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
        self.aimers
            .iter()
            .position(|a| a.task.as_deref() == Some(task))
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
        self.aimers.iter().filter_map(|a| a.task.clone()).collect()
    }

    fn check_task(&self, k: usize) -> Result<()> {
        if k >= self.aimers.len() {
            return Err(crate::CoreError::Config(format!(
                "no aimer {k}: this agent has {}",
                self.aimers.len()
            )));
        }
        Ok(())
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
        if self.config.parallel_updates {
            return self.train_task_step_parallel(k, buffer, rng);
        }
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
        Ok(self.aimers[k].net.forward(&Tensor::cat(&[s, &g], 1)?)?)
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
            goal_norm: self.goal_of(0).1.clone(),
            aimer: DenseMlp::from_mlp(&self.aimers[0].net),
            actor: DenseMlp::from_mlp(&self.actor),
            critic: DenseMlp::from_mlp(&self.critic),
        }
    }

    /// State, action and goal sizes.
    pub fn dims(&self) -> (usize, usize, usize) {
        (self.state_dim, self.action_dim, self.goal_of(0).0.len())
    }

    fn stats(&self) -> Result<(Tensor, Tensor)> {
        let d = self.state_dim;
        Ok((
            Tensor::from_slice(self.state_norm.mean(), (1, d), &self.device)?,
            Tensor::from_slice(self.state_norm.std(), (1, d), &self.device)?,
        ))
    }
}

mod agent;
mod losses;

#[cfg(test)]
mod tests;

//! Environments for PQM: goal-conditioned tasks defined as subsets of state
//! coordinates. Nothing here knows about candle or ROS.
//!
//! The learning core drives any [`GoalEnv`]; a *task* ([`Task`]) names the
//! state coordinates its goals constrain, so the same environment carries as
//! many tasks as there are coordinate subsets.

// No function over 80 lines (clippy.toml); clippy -D warnings makes it an error.
#![warn(clippy::too_many_lines)]

pub mod bitflip;
#[cfg(feature = "fetch")]
pub mod fetch;
pub mod goal_space;
pub mod task;

pub use bitflip::BitFlip;
pub use goal_space::GoalSpace;
pub use task::Task;

use rand_chacha::ChaCha8Rng;

/// Errors raised by environments and task definitions: each names what was
/// wrong and what was expected.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    #[error("unknown task `{name}`: expected one of {valid} or an explicit comma-separated list of coordinate indices such as `0,1,2`")]
    UnknownTask { name: String, valid: String },
    #[error("unknown task `{name}` (known: {valid})")]
    UnknownGoalSpace { name: String, valid: String },
    #[error("task coordinate {index} is out of range: the state has {dim} coordinates (valid indices 0..={max})", max = dim - 1)]
    IndexOutOfRange { index: usize, dim: usize },
    #[error("task `{name}` lists coordinate {index} twice")]
    DuplicateIndex { name: String, index: usize },
    #[error("task `{name}` is empty: it must constrain at least one coordinate")]
    EmptyTask { name: String },
    #[error("unknown environment `{name}`: valid environments are {valid}")]
    UnknownEnv { name: String, valid: String },
    #[error("invalid action {action}: this environment has {n} discrete actions (0..={max})", max = n - 1)]
    InvalidAction { action: usize, n: usize },
    #[error("invalid parameter `{name}` = {value}: {expected}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        expected: String,
    },
    #[error("cannot load MuJoCo model {path}: {reason}")]
    Model { path: String, reason: String },
    #[error("the model has no {kind} named `{name}`")]
    MissingName { kind: String, name: String },
    #[error("Fetch assets not found (looked in: {tried}); run ./scripts/setup.sh, which installs them into .deps/assets, or point PQM_FETCH_ASSETS (or --assets) at a folder holding fetch/push.xml")]
    MissingAssets { tried: String },
    #[error("`{field}` holds NaN or infinite values; refusing to simulate them")]
    NonFinite { field: &'static str },
    #[error("`{field}` has length {got}, expected {expected}")]
    WrongLength {
        field: &'static str,
        got: usize,
        expected: usize,
    },
}

/// The action space of an environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionSpace {
    /// `n` discrete actions, `0..n`.
    Discrete(usize),
    /// A box `[-1, 1]^dim`.
    Continuous(usize),
}

/// One action, discrete or continuous.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    Discrete(usize),
    Continuous(Vec<f32>),
}

/// What a step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The state after the step.
    pub state: Vec<f32>,
    /// Whether the goal's coordinates are matched after the step.
    pub success: bool,
    /// Why the episode must end now (simulation unstable), if it must.
    pub unstable: Option<String>,
}

/// A block of state coordinates that is the difference of two others
/// (Fetch: the object's position relative to the gripper,
/// `obs[6..9] = obs[3..6] - obs[0..3]`): a state a planner proposes is
/// only reachable if it keeps the relation. Its violation is measured in
/// units of `1 / per_unit` (Fetch: 100 per metre, 1 cm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateDifference {
    /// First coordinate of the difference block.
    pub at: usize,
    /// First coordinate of the block subtracted from.
    pub minuend: usize,
    /// First coordinate of the block subtracted.
    pub subtrahend: usize,
    /// Coordinates per block.
    pub len: usize,
    /// Scale of a violation (its units per state unit).
    pub per_unit: f64,
}

/// Which training episodes start with the object already held between the
/// fingers, lifted off the table by a scripted grasp (the HER paper's
/// exploration aid for pick-and-place: the learner sees lifted objects long
/// before it learns to grasp). `share` 0, the default, is the paper's
/// set-up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspedStarts {
    /// Share of training episodes that start grasped, in 0..=1.
    pub share: f64,
    /// The most the grasp lifts the object (m): each grasped start lifts
    /// it by U(0.02, max_lift). Goals higher than the data ever got are
    /// goals the learner has never seen reached (docs/RESULTS.md).
    pub max_lift: f64,
}

impl GraspedStarts {
    /// The least a grasped start lifts the object (m), and the most it
    /// lifted it before `max_lift` was a setting.
    pub const MIN_LIFT: f64 = 0.02;
    pub const DEFAULT_MAX_LIFT: f64 = 0.10;
    /// The highest `max_lift` (m): pick-and-place's highest goal.
    pub const HIGHEST_LIFT: f64 = 0.45;

    /// Whether `max_lift` is one a grasped start can draw up to: above
    /// [`Self::MIN_LIFT`], at most [`Self::HIGHEST_LIFT`].
    pub fn allows_max_lift(max_lift: f64) -> bool {
        max_lift > Self::MIN_LIFT && max_lift <= Self::HIGHEST_LIFT
    }

    /// The allowed `max_lift`s, as the refusals say them.
    pub fn max_lift_range() -> String {
        format!(
            "metres, above {} and at most {}",
            Self::MIN_LIFT,
            Self::HIGHEST_LIFT
        )
    }

    /// `share` of the episodes, lifted as before (up to 0.10 m).
    pub fn share(share: f64) -> Self {
        Self {
            share,
            max_lift: Self::DEFAULT_MAX_LIFT,
        }
    }
}

impl Default for GraspedStarts {
    fn default() -> Self {
        Self::share(0.0)
    }
}

/// A goal-conditioned environment whose goals constrain the coordinates of
/// a [`Task`]. States are flat `f32` vectors; goals are the target values of
/// the task's coordinates.
pub trait GoalEnv: Send {
    /// Dimension of the state vector.
    fn state_dim(&self) -> usize;
    /// The action space.
    fn action_space(&self) -> ActionSpace;
    /// The task whose goals this environment samples.
    fn task(&self) -> &Task;
    /// Steps per episode.
    fn episode_len(&self) -> usize;
    /// Starts a new episode; returns the initial state and the goal.
    fn reset(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>);
    /// Starts a training episode: [`Self::reset`] unless the environment
    /// was set up with an exploration aid for training (Fetch's grasped
    /// starts); test and evaluation episodes always use `reset`.
    fn reset_for_training(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        self.reset(rng)
    }
    /// Sets which training episodes start with the object already held
    /// (Fetch's grasped starts, used by [`Self::reset_for_training`]). An
    /// environment without that aid accepts only a share of 0.
    fn set_grasped_starts(&mut self, starts: GraspedStarts) -> Result<(), EnvError> {
        if starts.share == 0.0 {
            Ok(())
        } else {
            Err(EnvError::InvalidParameter {
                name: "grasped_start_share",
                value: starts.share.to_string(),
                expected: "0 (this environment has no grasped starts)".into(),
            })
        }
    }
    /// Applies one action.
    fn step(&mut self, action: &Action) -> Result<Step, EnvError>;
    /// Whether `state` is in the goal `goal` (the task's coordinates match).
    fn is_success(&self, state: &[f32], goal: &[f32]) -> bool;
    /// The action that keeps the robot where it is, from the one a policy
    /// chose (Fetch: no gripper motion, the policy's finger command kept so
    /// a held object stays held); `None` where the environment has no such
    /// action (bit-flip).
    fn hold_action(&self, _action: &[f32]) -> Option<Vec<f32>> {
        None
    }
    /// The state's coordinate blocks that are differences of others (none
    /// by default; Fetch's relative object position).
    fn state_differences(&self) -> Vec<StateDifference> {
        Vec::new()
    }
}

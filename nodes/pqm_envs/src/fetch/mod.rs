//! The four Fetch tasks of gymnasium-robotics (v4: Reach, Push, Slide,
//! PickAndPlace) on MuJoCo, step for step the same computation as
//! `gymnasium_robotics.envs.fetch.fetch_env.MujocoFetchEnv` with its
//! `mujoco_utils` (as fixed by the plain-integer enum shim, see
//! `tests/python/fetch_reference.py`).
//!
//! A step: clip the action to [-1, 1]; position deltas scaled by 0.05; the
//! mocap is moved to the gripper body then by the delta, its quaternion
//! incremented by (1, 0, 1, 0); gripper actuators get the gripper command
//! (zero when the gripper is blocked); 20 `mj_step`s of 0.002 s; blocked
//! fingers are put back to 0 and the kinematics recomputed (gymnasium-robotics
//! runs a full `mj_forward` there; only its kinematics and com stages feed
//! anything that follows, and the parity test shows identical trajectories);
//! then the observation.

mod dynamics;
pub mod frames;
mod model;
pub mod pose;
#[cfg(feature = "render")]
pub mod render;
pub mod robot;
mod sim;
pub mod urdf;

pub use crate::goal_space::{Coordinate, GoalHeight, GoalRegion, GoalSpace};
use crate::{Action, ActionSpace, EnvError, GoalEnv, Step, Task};
use model::Params;
pub use model::{find_assets, FetchModel, ASSETS_ENV};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use robot::Robot;
use serde::{Deserialize, Serialize};
use sim::{Obj, Sim, EQ_WELD, JNT_BALL, JNT_FREE};
use std::path::{Path, PathBuf};

/// Steps per episode (gymnasium-robotics' `max_episode_steps`).
pub const EPISODE_STEPS: usize = 50;
/// Distance to the goal below which an episode is a success (m): the goal
/// spaces' default tolerance, the one place it is written.
pub const DISTANCE_THRESHOLD: f64 = crate::goal_space::DEFAULT_TOLERANCE;
const N_SUBSTEPS: usize = 20;
/// Action size of every Fetch task: gripper dx, dy, dz and the fingers.
pub const ACTION_DIM: usize = 4;
/// How far (m) the gripper's target moves in a step for a position action
/// of 1 (gymnasium-robotics' `pos_ctrl *= 0.05`).
pub const POSITION_STEP_M: f64 = 0.05;

/// The gripper velocity (m/s, world axes) of an action's position part
/// taken every `dt` seconds: what a Cartesian velocity controller (MoveIt
/// Servo) would be told to do the same.
pub fn velocity_of_action(action: &[f32], dt: f64) -> [f64; 3] {
    std::array::from_fn(|i| f64::from(action[i].clamp(-1.0, 1.0)) * POSITION_STEP_M / dt)
}

/// The position part of the action that moves the gripper at `velocity`
/// (m/s, world axes) for a step of `dt` seconds, clamped to [-1, 1]
/// (teleop in).
pub fn action_of_velocity(velocity: [f64; 3], dt: f64) -> [f32; 3] {
    std::array::from_fn(|i| (velocity[i] * dt / POSITION_STEP_M).clamp(-1.0, 1.0) as f32)
}

/// gymnasium-robotics' reward types.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RewardType {
    /// 0 when the achieved goal is within 0.05 m of the goal, else -1.
    #[default]
    Sparse,
    /// Minus the distance between achieved and desired goal.
    Dense,
}

/// The state a run can start from (as read from the Python env after reset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FetchState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub time: f64,
    pub goal: Vec<f64>,
    /// Mocap position and quaternion; absent means "as after a reset"
    /// (every step re-seats the mocap on the gripper before moving it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mocap_pos: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mocap_quat: Option<Vec<f64>>,
}

/// What one step returns, in f64 as gymnasium-robotics computes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FetchStep {
    pub observation: Vec<f64>,
    pub achieved_goal: Vec<f64>,
    pub desired_goal: Vec<f64>,
    /// Reward of the environment's [`RewardType`] (sparse by default).
    pub reward: f64,
    pub is_success: bool,
    pub qpos: Vec<f64>,
    /// Set when MuJoCo warned (instability) or the state became non-finite
    /// during this step: the episode must end (`reset`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unstable: Option<String>,
}

/// One Fetch environment.
pub struct FetchEnv {
    task: FetchModel,
    /// What goals constrain and where they are drawn.
    space: GoalSpace,
    goal_task: Task,
    p: Params,
    sim: Sim,
    grip_site: usize,
    object_site: Option<usize>,
    object_qpos: Option<usize>,
    finger_qpos: [usize; 2],
    /// (qpos address, dof address) of the robot joints, in joint-id order.
    robot_joints: Vec<(usize, usize)>,
    welds: Vec<(usize, usize)>,
    actuators: Vec<(i32, usize)>,
    initial_time: f64,
    initial_qpos: Vec<f64>,
    initial_qvel: Vec<f64>,
    initial_gripper_xpos: [f64; 3],
    height_offset: f64,
    goal: [f64; 3],
    jacp: Vec<f64>,
    jacr: Vec<f64>,
    steps: usize,
    physics: std::time::Duration,
    callback_physics: std::time::Duration,
    reward_type: RewardType,
    grasped_starts: crate::GraspedStarts,
    /// The robot description read from the model (URDF, link frames).
    robot: Robot,
}

/// The robot's joints' qpos and qvel addresses (each 1-dof).
fn robot_joints(sim: &Sim) -> Vec<(usize, usize)> {
    sim.joint_names()
        .iter()
        .enumerate()
        .filter(|(_, n)| n.starts_with("robot"))
        .map(|(j, _)| {
            let (t, q, d) = sim.joint(j);
            assert_eq!(
                (joint_qpos_len(t), joint_qvel_len(t)),
                (1, 1),
                "robot joints are 1-dof"
            );
            (q, d)
        })
        .collect()
}

/// The weld constraints, each as the mocap it moves and the body welded to
/// it; a weld joining no mocap body is refused, naming the model file.
fn welds(sim: &Sim, xml: &str) -> Result<Vec<(usize, usize)>, EnvError> {
    let mut welds = Vec::new();
    for (t, o1, o2) in sim.equalities() {
        if t != EQ_WELD {
            continue;
        }
        let (mocap, body) = match sim.body_mocapid(o1) {
            -1 => (sim.body_mocapid(o2), o1),
            m => (m, o2),
        };
        if mocap == -1 {
            return Err(EnvError::Model {
                path: xml.into(),
                reason: "a weld constraint joins no mocap body".into(),
            });
        }
        welds.push((mocap as usize, body));
    }
    Ok(welds)
}

fn joint_qpos_len(jtype: i32) -> usize {
    match jtype {
        JNT_FREE => 7,
        JNT_BALL => 4,
        _ => 1,
    }
}

fn joint_qvel_len(jtype: i32) -> usize {
    match jtype {
        JNT_FREE => 6,
        // As gymnasium-robotics' get_joint_qvel (4 for a ball joint).
        JNT_BALL => 4,
        _ => 1,
    }
}

impl FetchEnv {
    /// Loads the task's model from `assets` (see [`find_assets`]) and runs
    /// gymnasium-robotics' `_env_setup`.
    pub fn new(task: FetchModel, assets: &Path) -> Result<Self, EnvError> {
        let mut env = Self::with_goal_space(task, task.goal_space(), assets)?;
        env.goal_task.name = task.name().into();
        Ok(env)
    }

    /// The arm of `model`'s task (its MJCF model, gripper and object)
    /// taking the goals of `space`: one arm serving several tasks (on the
    /// pick-and-place model, gripper free). The space is checked against
    /// the model (an object coordinate needs an object).
    pub fn with_goal_space(
        model: FetchModel,
        space: GoalSpace,
        assets: &Path,
    ) -> Result<Self, EnvError> {
        let task = model;
        let p = task.params();
        space.validate(p.has_object)?;
        let xml = assets.join("fetch").join(p.xml);
        let sim = Sim::load(&xml)?;
        let robot = Robot::from_model(&sim, &xml)?;
        let grip_site = sim.id(Obj::Site, "robot0:grip")?;
        let (object_site, object_qpos) = if p.has_object {
            let j = sim.id(Obj::Joint, "object0:joint")?;
            (Some(sim.id(Obj::Site, "object0")?), Some(sim.joint(j).1))
        } else {
            (None, None)
        };
        let finger = |sim: &Sim, name: &str| -> Result<usize, EnvError> {
            Ok(sim.joint(sim.id(Obj::Joint, name)?).1)
        };
        let finger_qpos = [
            finger(&sim, "robot0:l_gripper_finger_joint")?,
            finger(&sim, "robot0:r_gripper_finger_joint")?,
        ];
        let robot_joints = robot_joints(&sim);
        let welds = welds(&sim, p.xml)?;
        let actuators = sim.actuators();
        let (nq, nv) = sim.dims();
        let goal_task = Task::new(&space.name, space.obs_indices(), task.obs_dim())?;
        let mut env = Self {
            task,
            space,
            goal_task,
            p,
            sim,
            grip_site,
            object_site,
            object_qpos,
            finger_qpos,
            robot_joints,
            welds,
            actuators,
            initial_time: 0.0,
            initial_qpos: vec![0.0; nq],
            initial_qvel: vec![0.0; nv],
            initial_gripper_xpos: [0.0; 3],
            height_offset: 0.0,
            goal: [0.0; 3],
            jacp: vec![0.0; 3 * nv],
            jacr: vec![0.0; 3 * nv],
            steps: 0,
            physics: std::time::Duration::ZERO,
            callback_physics: std::time::Duration::ZERO,
            reward_type: RewardType::Sparse,
            grasped_starts: crate::GraspedStarts::default(),
            robot,
        };
        env.env_setup()?;
        Ok(env)
    }

    fn env_setup(&mut self) -> Result<(), EnvError> {
        for (name, value) in self.p.initial_qpos.clone() {
            let j = self.sim.id(Obj::Joint, name)?;
            let (t, q, _) = self.sim.joint(j);
            let n = joint_qpos_len(t);
            assert_eq!(n, value.len(), "initial qpos of {name}");
            self.sim.qpos_mut()[q..q + n].copy_from_slice(&value);
        }
        // reset_mocap_welds
        let neq = self.sim.equalities();
        for (i, (t, _, _)) in neq.iter().enumerate() {
            if *t == EQ_WELD {
                self.sim.eq_data_mut(i)[..7].copy_from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
            }
        }
        self.sim.forward();
        self.sim.forward();
        let grip = self.site_xpos(self.grip_site);
        let target = [
            -0.498 + grip[0],
            0.005 + grip[1],
            -0.431 + self.p.gripper_extra_height + grip[2],
        ];
        let mocap = self.sim.id(Obj::Body, "robot0:mocap")?;
        let m = self.sim.body_mocapid(mocap) as usize;
        self.sim.mocap_pos_mut()[3 * m..3 * m + 3].copy_from_slice(&target);
        self.sim.mocap_quat_mut()[4 * m..4 * m + 4].copy_from_slice(&[1.0, 0.0, 1.0, 0.0]);
        for _ in 0..10 {
            self.sim.step(N_SUBSTEPS);
        }
        self.initial_gripper_xpos = self.site_xpos(self.grip_site);
        if let Some(o) = self.object_site {
            self.height_offset = self.site_xpos(o)[2];
        }
        self.initial_time = self.sim.time();
        self.initial_qpos = self.sim.qpos().to_vec();
        self.initial_qvel = self.sim.qvel().to_vec();
        Ok(())
    }

    fn site_xpos(&self, site: usize) -> [f64; 3] {
        let s = &self.sim.site_xpos()[3 * site..3 * site + 3];
        [s[0], s[1], s[2]]
    }

    /// Chooses sparse (the default) or dense rewards.
    pub fn set_reward_type(&mut self, reward_type: RewardType) {
        self.reward_type = reward_type;
    }

    /// The task whose model this is.
    pub fn fetch_task(&self) -> FetchModel {
        self.task
    }

    /// The goal space goals are drawn from and judged on.
    pub fn goal_space(&self) -> &GoalSpace {
        &self.space
    }

    /// Takes the goals of another task from now on (the arm and the goal
    /// point stay as they are): one arm serving several tasks. The space
    /// is checked against the model; nothing changes on error.
    pub fn set_goal_space(&mut self, space: GoalSpace) -> Result<(), EnvError> {
        space.validate(self.object_site.is_some())?;
        self.goal_task = Task::new(&space.name, space.obs_indices(), self.task.obs_dim())?;
        self.space = space;
        Ok(())
    }

    /// `(nq, nv)` of the model.
    pub fn dims(&self) -> (usize, usize) {
        self.sim.dims()
    }

    /// Control period: 20 substeps of the model's time step (0.04 s).
    pub fn dt(&self) -> f64 {
        N_SUBSTEPS as f64 * self.sim.timestep()
    }

    /// The current goal.
    pub fn goal(&self) -> [f64; 3] {
        self.goal
    }
}

/// gymnasium-robotics' `rotations.mat2euler` for one row-major 3x3 matrix.
fn mat2euler(m: &[f64]) -> [f64; 3] {
    let at = |r: usize, c: usize| m[3 * r + c];
    let cy = (at(2, 2) * at(2, 2) + at(1, 2) * at(1, 2)).sqrt();
    let eps4 = f64::EPSILON * 4.0;
    if cy > eps4 {
        [
            -(at(1, 2)).atan2(at(2, 2)),
            -(-at(0, 2)).atan2(cy),
            -(at(0, 1)).atan2(at(0, 0)),
        ]
    } else {
        [0.0, -(-at(0, 2)).atan2(cy), -(-at(1, 0)).atan2(at(1, 1))]
    }
}

/// The Fetch action that keeps the gripper where it is, from the one a
/// policy chose: actions are (dx, dy, dz, fingers) and the mocap moves by
/// the delta, so a zero delta holds the gripper; the finger command is
/// kept so a held object stays held.
pub fn hold_still(action: &[f32]) -> Vec<f32> {
    let mut hold = action.to_vec();
    hold[..3].fill(0.0);
    hold
}

impl GoalEnv for FetchEnv {
    /// Makes [`GoalEnv::reset_for_training`] start `starts.share` of the
    /// training episodes with the object already held between the fingers,
    /// lifted U(0.02, `starts.max_lift`) m above the table (the HER paper's
    /// exploration aid for pick-and-place). Tasks whose gripper is blocked
    /// or that have no object ignore it. A share of 0, the default, is the
    /// paper's set-up.
    fn set_grasped_starts(&mut self, starts: crate::GraspedStarts) -> Result<(), EnvError> {
        if !(0.0..=1.0).contains(&starts.share) {
            return Err(EnvError::InvalidParameter {
                name: "grasped_start_share",
                value: starts.share.to_string(),
                expected: "a share in 0.0..=1.0".into(),
            });
        }
        if !crate::GraspedStarts::allows_max_lift(starts.max_lift) {
            return Err(EnvError::InvalidParameter {
                name: "grasped_start_max_lift",
                value: starts.max_lift.to_string(),
                expected: crate::GraspedStarts::max_lift_range(),
            });
        }
        self.grasped_starts = starts;
        Ok(())
    }

    fn hold_action(&self, action: &[f32]) -> Option<Vec<f32>> {
        Some(hold_still(action))
    }

    fn state_differences(&self) -> Vec<crate::StateDifference> {
        self.task.state_differences()
    }

    fn state_dim(&self) -> usize {
        self.task.obs_dim()
    }

    fn action_space(&self) -> ActionSpace {
        ActionSpace::Continuous(ACTION_DIM)
    }

    fn task(&self) -> &Task {
        &self.goal_task
    }

    fn episode_len(&self) -> usize {
        EPISODE_STEPS
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        let s = self.reset_f64(rng);
        (to_f32(&s.observation), to_f32(&s.desired_goal))
    }

    fn reset_for_training(&mut self, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        let starts = self.grasped_starts;
        if starts.share > 0.0 && rng.random_bool(starts.share) {
            let lift = rng.random_range(crate::GraspedStarts::MIN_LIFT..starts.max_lift);
            match self.reset_grasped(rng, lift) {
                Ok(s) if s.unstable.is_none() => {
                    return (to_f32(&s.observation), to_f32(&s.desired_goal))
                }
                // A grasp the physics rejected: an ordinary start instead.
                _ => {}
            }
        }
        self.reset(rng)
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let Action::Continuous(a) = action else {
            return Err(EnvError::WrongLength {
                field: "action (Fetch takes 4 continuous values)",
                got: 1,
                expected: 4,
            });
        };
        let s = self.step_f32(a)?;
        Ok(Step {
            state: to_f32(&s.observation),
            success: s.is_success,
            unstable: s.unstable,
        })
    }

    fn is_success(&self, state: &[f32], goal: &[f32]) -> bool {
        let d: f32 = self
            .goal_task
            .indices
            .iter()
            .zip(goal)
            .map(|(&i, g)| (state[i] - g).powi(2))
            .sum();
        f64::from(d.sqrt()) < self.space.tolerance
    }
}

/// Refuses an action of the wrong size or with non-finite values.
fn check_action(len: usize, finite: bool) -> Result<(), EnvError> {
    if len != ACTION_DIM {
        return Err(EnvError::WrongLength {
            field: "action",
            got: len,
            expected: ACTION_DIM,
        });
    }
    if !finite {
        return Err(EnvError::NonFinite { field: "action" });
    }
    Ok(())
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

#[cfg(test)]
mod tests;

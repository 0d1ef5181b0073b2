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

#[cfg(feature = "render")]
pub mod frames;
pub mod render;
mod sim;

pub use crate::goal_space::{Coordinate, GoalHeight, GoalRegion, GoalSpace};
use crate::{Action, ActionSpace, EnvError, GoalEnv, Step, Task};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim::{Obj, Sim, EQ_WELD, JNT_BALL, JNT_FREE};
use std::path::{Path, PathBuf};

/// Steps per episode (gymnasium-robotics' `max_episode_steps`).
pub const EPISODE_STEPS: usize = 50;
/// Distance to the goal below which an episode is a success (m).
pub const DISTANCE_THRESHOLD: f64 = 0.05;
const N_SUBSTEPS: usize = 20;
/// Action size of every Fetch task: gripper dx, dy, dz and the fingers.
pub const ACTION_DIM: usize = 4;

/// Which Fetch task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FetchTask {
    Reach,
    Push,
    Slide,
    PickAndPlace,
}

impl FetchTask {
    /// Environment names accepted on command lines.
    pub const NAMES: [&'static str; 4] = [
        "fetch-reach",
        "fetch-push",
        "fetch-slide",
        "fetch-pick-and-place",
    ];

    /// Parses `fetch-reach`, `fetch-push`, `fetch-slide`, `fetch-pick-and-place`.
    pub fn parse(name: &str) -> Result<Self, EnvError> {
        match name {
            "fetch-reach" => Ok(Self::Reach),
            "fetch-push" => Ok(Self::Push),
            "fetch-slide" => Ok(Self::Slide),
            "fetch-pick-and-place" => Ok(Self::PickAndPlace),
            _ => Err(EnvError::UnknownEnv {
                name: name.into(),
                valid: Self::NAMES.join(", "),
            }),
        }
    }

    /// Every task, in the order of [`Self::NAMES`] and [`GoalSpace::BUILTIN`].
    pub const ALL: [Self; 4] = [Self::Reach, Self::Push, Self::Slide, Self::PickAndPlace];

    /// The task of a goal-space name (`pick_and_place` ->
    /// [`Self::PickAndPlace`], whose environment is `fetch-pick-and-place`).
    pub fn of_space(name: &str) -> Result<Self, EnvError> {
        GoalSpace::BUILTIN
            .iter()
            .position(|t| *t == name)
            .map(|k| Self::ALL[k])
            .ok_or_else(|| EnvError::UnknownEnv {
                name: name.into(),
                valid: GoalSpace::BUILTIN.join(", "),
            })
    }

    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Reach => Self::NAMES[0],
            Self::Push => Self::NAMES[1],
            Self::Slide => Self::NAMES[2],
            Self::PickAndPlace => Self::NAMES[3],
        }
    }

    fn params(self) -> Params {
        let arm = |x: f64| {
            vec![
                ("robot0:slide0", vec![x]),
                ("robot0:slide1", vec![0.48]),
                ("robot0:slide2", vec![0.0]),
            ]
        };
        let with_object = |x: f64, obj: [f64; 3]| {
            let mut q = arm(x);
            q.push((
                "object0:joint",
                vec![obj[0], obj[1], obj[2], 1.0, 0.0, 0.0, 0.0],
            ));
            q
        };
        match self {
            Self::Reach => Params {
                xml: "reach.xml",
                has_object: false,
                block_gripper: true,
                gripper_extra_height: 0.2,
                obj_range: 0.15,
                initial_qpos: arm(0.4049),
            },
            Self::Push => Params {
                xml: "push.xml",
                has_object: true,
                block_gripper: true,
                gripper_extra_height: 0.0,
                obj_range: 0.15,
                initial_qpos: with_object(0.405, [1.25, 0.53, 0.4]),
            },
            Self::Slide => Params {
                xml: "slide.xml",
                has_object: true,
                block_gripper: true,
                gripper_extra_height: -0.02,
                obj_range: 0.1,
                initial_qpos: with_object(0.05, [1.7, 1.1, 0.41]),
            },
            Self::PickAndPlace => Params {
                xml: "pick_and_place.xml",
                has_object: true,
                block_gripper: false,
                gripper_extra_height: 0.2,
                obj_range: 0.15,
                initial_qpos: with_object(0.405, [1.25, 0.53, 0.4]),
            },
        }
    }

    /// The task's MJCF file in the asset folder's `fetch/`.
    pub fn model_file(self) -> &'static str {
        self.params().xml
    }

    /// Observation size: 25, or 10 for Reach.
    pub fn obs_dim(self) -> usize {
        if self == Self::Reach {
            10
        } else {
            25
        }
    }

    /// The observation's relative object position, `obs[6..9]` =
    /// `obs[3..6] - obs[0..3]` (none in Reach's 10 coordinates), whose
    /// violation the PQM's validity term measures in centimetres.
    pub fn state_differences(self) -> Vec<crate::StateDifference> {
        if self.obs_dim() == 10 {
            return Vec::new();
        }
        vec![crate::StateDifference {
            at: 6,
            minuend: 3,
            subtrahend: 0,
            len: 3,
            per_unit: 100.0,
        }]
    }

    /// The observation coordinates a goal constrains: the object position
    /// `obs[3..6]`, or the gripper position `obs[0..3]` for Reach.
    pub fn goal_indices(self) -> Vec<usize> {
        self.goal_space().obs_indices()
    }

    /// The task's name as a goal space on the arm (`reach`, `push`,
    /// `slide`, `pick_and_place`): what multi-task checkpoints and goals call it.
    pub fn space_name(self) -> &'static str {
        GoalSpace::BUILTIN[self as usize]
    }

    /// The built-in goal space of the task (gymnasium-robotics' sampling).
    pub fn goal_space(self) -> GoalSpace {
        GoalSpace::builtin(self.space_name()).expect("a built-in goal space per task")
    }
}

struct Params {
    xml: &'static str,
    has_object: bool,
    block_gripper: bool,
    gripper_extra_height: f64,
    obj_range: f64,
    initial_qpos: Vec<(&'static str, Vec<f64>)>,
}

/// Environment variable naming the asset folder (holding `fetch/`).
pub const ASSETS_ENV: &str = "PQM_FETCH_ASSETS";

/// Finds the asset folder: `explicit`, else `$PQM_FETCH_ASSETS`, else the
/// project-local `.deps/assets` (made by `scripts/setup.sh`), looked up
/// from the current directory and from the source tree.
pub fn find_assets(explicit: Option<&Path>) -> Result<PathBuf, EnvError> {
    let mut tried = Vec::new();
    let candidates: Vec<PathBuf> = if let Some(p) = explicit {
        vec![p.to_path_buf()]
    } else if let Some(p) = std::env::var_os(ASSETS_ENV) {
        vec![PathBuf::from(p)]
    } else {
        vec![
            PathBuf::from(".deps/assets"),
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.deps/assets"),
        ]
    };
    for c in candidates {
        if c.join("fetch").join("push.xml").is_file() {
            return Ok(c);
        }
        tried.push(c.display().to_string());
    }
    Err(EnvError::MissingAssets {
        tried: tried.join(", "),
    })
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
    task: FetchTask,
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
    grasped_start_share: f64,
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
    pub fn new(task: FetchTask, assets: &Path) -> Result<Self, EnvError> {
        let mut env = Self::with_goal_space(task, task.goal_space(), assets)?;
        env.goal_task.name = task.name().into();
        Ok(env)
    }

    /// The arm of `model`'s task (its MJCF model, gripper and object)
    /// taking the goals of `space`: one arm serving several tasks (on the
    /// pick-and-place model, gripper free). The space is checked against
    /// the model (an object coordinate needs an object).
    pub fn with_goal_space(
        model: FetchTask,
        space: GoalSpace,
        assets: &Path,
    ) -> Result<Self, EnvError> {
        let task = model;
        let p = task.params();
        space.validate(p.has_object)?;
        let sim = Sim::load(&assets.join("fetch").join(p.xml))?;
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
        let robot_joints = sim
            .joint_names()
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
            .collect();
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
                    path: p.xml.into(),
                    reason: "a weld constraint joins no mocap body".into(),
                });
            }
            welds.push((mocap as usize, body));
        }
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
            grasped_start_share: 0.0,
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
    pub fn fetch_task(&self) -> FetchTask {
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

    /// New episode with gymnasium-robotics' sampling (object at least 0.1 m
    /// from the gripper in the plane; goals on the table, or in the air half
    /// of the time for PickAndPlace; Slide's far goals).
    pub fn reset_f64(&mut self, rng: &mut ChaCha8Rng) -> FetchStep {
        self.sim.reset_data();
        self.sim.set_time(self.initial_time);
        let q0 = self.initial_qpos.clone();
        self.sim.qpos_mut().copy_from_slice(&q0);
        let v0 = self.initial_qvel.clone();
        self.sim.qvel_mut().copy_from_slice(&v0);
        let g = self.initial_gripper_xpos;
        if let Some(q) = self.object_qpos {
            let mut xy = [g[0], g[1]];
            while ((xy[0] - g[0]).powi(2) + (xy[1] - g[1]).powi(2)).sqrt() < 0.1 {
                let r = self.p.obj_range;
                xy = [
                    g[0] + rng.random_range(-r..r),
                    g[1] + rng.random_range(-r..r),
                ];
            }
            self.sim.qpos_mut()[q..q + 2].copy_from_slice(&xy);
        }
        self.sim.forward();
        let goal = self
            .space
            .sample_point(self.initial_gripper_xpos, self.height_offset, rng);
        self.goal = goal;
        self.steps = 0;
        self.observe(None)
    }

    /// A reset (as [`Self::reset_f64`]), then a scripted grasp with the
    /// real dynamics: open the fingers over the object, descend, close, lift
    /// by `lift` metres. The episode's step count starts after it. Returns
    /// the first state; the grasp may slip (the state is a real one either
    /// way), which [`Self::is_holding`] tells.
    pub fn reset_grasped(
        &mut self,
        rng: &mut ChaCha8Rng,
        lift: f64,
    ) -> Result<FetchStep, EnvError> {
        let mut s = self.reset_f64(rng);
        let Some(site) = self.object_site else {
            return Ok(s);
        };
        if self.p.block_gripper {
            return Ok(s);
        }
        let object = self.site_xpos(site);
        // (waypoint, fingers, steps at most, done within): above, down,
        // close (all its steps), lift.
        let above = [object[0], object[1], object[2] + 0.06];
        let at = [object[0], object[1], object[2]];
        let up = [object[0], object[1], object[2] + lift];
        for (target, fingers, max_steps, tolerance) in [
            (above, 1.0, 20, 0.01),
            (at, 1.0, 12, 0.006),
            (at, -1.0, 6, f64::INFINITY),
            (up, -1.0, 12, 0.01),
        ] {
            for k in 0..max_steps {
                let grip = self.site_xpos(self.grip_site);
                let delta: [f64; 3] = std::array::from_fn(|i| target[i] - grip[i]);
                let dist = delta.iter().map(|d| d * d).sum::<f64>().sqrt();
                // Closing runs all its steps; moving stops once there.
                if dist < tolerance && k > 0 {
                    break;
                }
                let a: Vec<f64> = delta
                    .iter()
                    .map(|d| (d / 0.05 * 2.0).clamp(-1.0, 1.0))
                    .chain([fingers])
                    .collect();
                s = self.step_f64(&a)?;
                if s.unstable.is_some() {
                    return Ok(s);
                }
            }
        }
        self.steps = 0;
        Ok(s)
    }

    /// Whether the object sits between the fingers (centred under the grip
    /// site within 1.5 cm, at most 4 cm below it) and off the table: what a
    /// successful grasp leaves.
    pub fn is_holding(&self) -> bool {
        let Some(site) = self.object_site else {
            return false;
        };
        let (o, g) = (self.site_xpos(site), self.site_xpos(self.grip_site));
        let planar = ((o[0] - g[0]).powi(2) + (o[1] - g[1]).powi(2)).sqrt();
        planar < 0.015 && (0.0..0.04).contains(&(g[2] - o[2])) && o[2] > self.height_offset + 0.01
    }

    /// Name, position and velocity of the robot's joints (torso, head,
    /// arm, fingers): what `/joint_states` carries, named as in the Fetch
    /// robot's URDF (`shoulder_pan_joint`, ...: MuJoCo's `robot0:` prefix
    /// dropped). The base's slide joints (`robot0:slide0..2`, which the
    /// tasks never move) are left out, as is the object's free joint.
    pub fn joint_states(&self) -> Vec<(String, f64, f64)> {
        let (qpos, qvel) = (self.sim.qpos(), self.sim.qvel());
        self.sim
            .joint_names()
            .into_iter()
            .enumerate()
            .filter_map(|(j, name)| {
                let (kind, qa, va) = self.sim.joint(j);
                let urdf = name.strip_prefix("robot0:")?;
                // mjJNT_SLIDE = 2, mjJNT_HINGE = 3.
                let robot_joint = (kind == 2 || kind == 3) && !urdf.starts_with("slide");
                robot_joint.then(|| (urdf.to_string(), qpos[qa], qvel[va]))
            })
            .collect()
    }

    /// Simulation time in seconds (what `state().time` holds, without
    /// copying the state).
    pub fn time(&self) -> f64 {
        self.sim.time()
    }

    /// The state to save (qpos, qvel, time, goal, mocap).
    pub fn state(&self) -> FetchState {
        FetchState {
            qpos: self.sim.qpos().to_vec(),
            qvel: self.sim.qvel().to_vec(),
            time: self.sim.time(),
            goal: self.goal.to_vec(),
            mocap_pos: Some(self.sim.mocap_pos().to_vec()),
            mocap_quat: Some(self.sim.mocap_quat().to_vec()),
        }
    }

    /// Starts from a saved state, exactly as a reset that drew it would.
    pub fn set_state(&mut self, s: &FetchState) -> Result<FetchStep, EnvError> {
        let (nq, nv) = self.sim.dims();
        let check = |field: &'static str, v: &[f64], n: usize| -> Result<(), EnvError> {
            if v.len() != n {
                return Err(EnvError::WrongLength {
                    field,
                    got: v.len(),
                    expected: n,
                });
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(EnvError::NonFinite { field });
            }
            Ok(())
        };
        check("qpos", &s.qpos, nq)?;
        check("qvel", &s.qvel, nv)?;
        check("goal", &s.goal, 3)?;
        check("time", &[s.time], 1)?;
        let nm = self.sim.mocap_pos().len();
        if let Some(mp) = &s.mocap_pos {
            check("mocap_pos", mp, nm)?;
        }
        if let Some(mq) = &s.mocap_quat {
            check("mocap_quat", mq, nm / 3 * 4)?;
        }
        self.sim.reset_data();
        self.sim.set_time(s.time);
        self.sim.qpos_mut().copy_from_slice(&s.qpos);
        self.sim.qvel_mut().copy_from_slice(&s.qvel);
        if let Some(mp) = &s.mocap_pos {
            self.sim.mocap_pos_mut().copy_from_slice(mp);
        }
        if let Some(mq) = &s.mocap_quat {
            self.sim.mocap_quat_mut().copy_from_slice(mq);
        }
        self.goal = [s.goal[0], s.goal[1], s.goal[2]];
        self.sim.forward();
        self.steps = 0;
        Ok(self.observe(None))
    }

    /// One control step with a float64 action (dx, dy, dz, gripper),
    /// clipped and scaled in float64 as gymnasium-robotics does a float64
    /// array.
    pub fn step_f64(&mut self, action: &[f64]) -> Result<FetchStep, EnvError> {
        check_action(action.len(), action.iter().all(|a| a.is_finite()))?;
        let a: [f64; ACTION_DIM] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.apply(std::array::from_fn(|i| a[i] * 0.05), a[3])
    }

    /// One control step with a float32 action, as gymnasium-robotics steps
    /// the float32 array a PyTorch policy (or `/pqm/action`) gives it: the
    /// clip (`np.clip` against the float32 action space) and the position
    /// scaling (`pos_ctrl *= 0.05` on the float32 array) happen in float32;
    /// only then do the values meet the float64 mocap and controls.
    pub fn step_f32(&mut self, action: &[f32]) -> Result<FetchStep, EnvError> {
        check_action(action.len(), action.iter().all(|a| a.is_finite()))?;
        let a: [f32; ACTION_DIM] = std::array::from_fn(|i| action[i].clamp(-1.0, 1.0));
        self.apply(
            std::array::from_fn(|i| f64::from(a[i] * 0.05f32)),
            f64::from(a[3]),
        )
    }

    /// The step shared by both precisions: `pos` (already scaled, m) moves
    /// the mocap, `fingers` drives the gripper actuators (none when the
    /// gripper is blocked).
    fn apply(&mut self, pos: [f64; 3], fingers: f64) -> Result<FetchStep, EnvError> {
        let grip = if self.p.block_gripper { 0.0 } else { fingers };
        // ctrl_set_action: the gripper part of the action.
        for (i, &(bias, joint)) in self.actuators.iter().enumerate().take(2) {
            let value = if bias == 0 {
                grip
            } else {
                let q = self.sim.joint(joint).1;
                self.sim.qpos()[q] + grip
            };
            self.sim.ctrl_mut()[i] = value;
        }
        // mocap_set_action: re-seat each welded mocap on its body, then move it.
        for k in 0..self.welds.len() {
            let (m, body) = self.welds[k];
            let mut xp = [0.0; 3];
            let mut xq = [0.0; 4];
            xp.copy_from_slice(&self.sim.xpos()[3 * body..3 * body + 3]);
            xq.copy_from_slice(&self.sim.xquat()[4 * body..4 * body + 4]);
            self.sim.mocap_pos_mut()[3 * m..3 * m + 3].copy_from_slice(&xp);
            self.sim.mocap_quat_mut()[4 * m..4 * m + 4].copy_from_slice(&xq);
        }
        for p in self.sim.mocap_pos_mut().chunks_exact_mut(3) {
            p.iter_mut().zip(pos).for_each(|(x, d)| *x += d);
        }
        for q in self.sim.mocap_quat_mut().chunks_exact_mut(4) {
            q.iter_mut()
                .zip([1.0, 0.0, 1.0, 0.0])
                .for_each(|(x, d)| *x += d);
        }
        let warnings_before = self.sim.warnings();
        let start = std::time::Instant::now();
        self.sim.step(N_SUBSTEPS);
        self.physics += start.elapsed();
        if self.p.block_gripper {
            for q in self.finger_qpos {
                self.sim.qpos_mut()[q] = 0.0;
            }
            // gymnasium-robotics runs mj_forward here. Only its kinematics
            // and com stages feed what follows (the observation, the mocap
            // re-seating; the next mj_step recomputes everything else and
            // its warm start is only written by mj_step), so they suffice:
            // the parity test checks the trajectories stay identical.
            let start = std::time::Instant::now();
            self.sim.kinematics();
            self.callback_physics += start.elapsed();
        }
        self.steps += 1;
        let unstable = if self.sim.warnings() > warnings_before {
            Some(format!(
                "MuJoCo raised {} warning(s) during the step (simulation unstable)",
                self.sim.warnings() - warnings_before
            ))
        } else if self
            .sim
            .qpos()
            .iter()
            .chain(self.sim.qvel())
            .any(|x| !x.is_finite())
        {
            Some("the simulation state became non-finite".into())
        } else {
            None
        };
        Ok(self.observe(unstable))
    }

    /// Seconds spent by `step_f64` so far inside the 20 `mj_step`s, and
    /// inside the blocked-gripper callback's kinematics: the physics the
    /// environment cannot avoid, for benchmarks.
    pub fn physics_seconds(&self) -> (f64, f64) {
        (
            self.physics.as_secs_f64(),
            self.callback_physics.as_secs_f64(),
        )
    }

    fn observe(&mut self, unstable: Option<String>) -> FetchStep {
        let dt = self.dt();
        let grip_pos = self.site_xpos(self.grip_site);
        let velp = |env: &mut Self, site: usize| -> ([f64; 3], [f64; 3]) {
            env.sim.jac_site(site, &mut env.jacp, &mut env.jacr);
            let qvel = env.sim.qvel();
            let nv = qvel.len();
            let mut p = [0.0; 3];
            let mut r = [0.0; 3];
            for i in 0..3 {
                p[i] = (0..nv).map(|k| env.jacp[i * nv + k] * qvel[k]).sum();
                r[i] = (0..nv).map(|k| env.jacr[i * nv + k] * qvel[k]).sum();
            }
            (p, r)
        };
        let (gp, _) = velp(self, self.grip_site);
        let grip_velp = gp.map(|v| v * dt);
        let n = self.robot_joints.len();
        let qpos = self.sim.qpos();
        let qvel = self.sim.qvel();
        let gripper_state = [
            qpos[self.robot_joints[n - 2].0],
            qpos[self.robot_joints[n - 1].0],
        ];
        let gripper_vel = [
            qvel[self.robot_joints[n - 2].1] * dt,
            qvel[self.robot_joints[n - 1].1] * dt,
        ];
        let mut obs = Vec::with_capacity(self.task.obs_dim());
        obs.extend_from_slice(&grip_pos);
        if let Some(o) = self.object_site {
            let object_pos = self.site_xpos(o);
            let mat = &self.sim.site_xmat()[9 * o..9 * o + 9];
            let rot = mat2euler(mat);
            let (op, or) = velp(self, o);
            let object_velp: Vec<f64> =
                op.iter().zip(&grip_velp).map(|(v, g)| v * dt - g).collect();
            let object_velr: Vec<f64> = or.iter().map(|v| v * dt).collect();
            obs.extend_from_slice(&object_pos);
            obs.extend(object_pos.iter().zip(&grip_pos).map(|(o, g)| o - g));
            obs.extend_from_slice(&gripper_state);
            obs.extend_from_slice(&rot);
            obs.extend(object_velp);
            obs.extend(object_velr);
        } else {
            obs.extend_from_slice(&gripper_state);
        }
        obs.extend_from_slice(&grip_velp);
        obs.extend_from_slice(&gripper_vel);
        let achieved = self.space.achieved(&obs);
        let desired = self.space.goal_of(self.goal);
        let d = achieved
            .iter()
            .zip(&desired)
            .map(|(a, g)| (a - g) * (a - g))
            .sum::<f64>()
            .sqrt();
        FetchStep {
            observation: obs,
            achieved_goal: achieved,
            desired_goal: desired,
            reward: match self.reward_type {
                RewardType::Sparse if d > self.space.tolerance => -1.0,
                RewardType::Sparse => 0.0,
                RewardType::Dense => -d,
            },
            is_success: d < self.space.tolerance,
            qpos: self.sim.qpos().to_vec(),
            unstable,
        }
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
    /// Makes [`GoalEnv::reset_for_training`] start this share of training
    /// episodes with the object already held between the fingers, a few
    /// centimetres above the table (the HER paper's exploration aid for
    /// pick-and-place: the learner sees lifted objects long before it
    /// learns to grasp). Tasks whose gripper is blocked or that have no
    /// object ignore it. 0, the default, is the paper's set-up.
    fn set_grasped_start_share(&mut self, share: f64) -> Result<(), EnvError> {
        if !(0.0..=1.0).contains(&share) {
            return Err(EnvError::InvalidParameter {
                name: "grasped_start_share",
                value: share.to_string(),
                expected: "a share in 0.0..=1.0".into(),
            });
        }
        self.grasped_start_share = share;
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
        if self.grasped_start_share > 0.0 && rng.random_bool(self.grasped_start_share) {
            let lift = rng.random_range(0.02..0.10);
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
mod tests {
    use super::*;

    #[test]
    fn tasks_are_named_once_as_environments_and_as_goal_spaces() {
        for task in FetchTask::ALL {
            assert_eq!(FetchTask::parse(task.name()).unwrap(), task);
            assert_eq!(FetchTask::of_space(task.space_name()).unwrap(), task);
        }
        assert_eq!(
            FetchTask::of_space("pick_and_place").unwrap().name(),
            "fetch-pick-and-place"
        );
        assert!(FetchTask::of_space("fetch-push").is_err());
        // The relative object position is a difference block where there is an object.
        assert!(FetchTask::Reach.state_differences().is_empty());
        let d = FetchTask::Push.state_differences();
        assert_eq!(
            (d[0].at, d[0].minuend, d[0].subtrahend, d[0].len),
            (6, 3, 0, 3)
        );
    }
    use rand::SeedableRng;

    fn env(task: FetchTask) -> FetchEnv {
        FetchEnv::new(task, &find_assets(None).expect("run ./scripts/setup.sh")).unwrap()
    }

    #[test]
    fn a_grasped_start_holds_the_object_and_lifts_it_with_the_gripper() {
        let mut e = env(FetchTask::PickAndPlace);
        let mut held = 0;
        for seed in 0..10 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let before = e
                .reset_f64(&mut ChaCha8Rng::seed_from_u64(seed))
                .observation;
            let s = e.reset_grasped(&mut rng, 0.05).unwrap();
            assert!(s.unstable.is_none());
            // The same reset draws, then the grasp: the object was where the
            // plain reset put it, and the episode's step count starts now.
            assert_eq!(e.steps, 0);
            let moved = ((s.observation[3] - before[3]).powi(2)
                + (s.observation[4] - before[4]).powi(2))
            .sqrt();
            assert!(moved < 0.02, "seed {seed}: the object slid {moved} m");
            if e.is_holding() {
                held += 1;
                // Up by 5 cm with the fingers closed: the object follows.
                let z0 = s.observation[5];
                let mut last = s;
                for _ in 0..3 {
                    last = e.step_f64(&[0.0, 0.0, 0.33, -1.0]).unwrap();
                }
                let dz = last.observation[5] - z0;
                assert!(dz > 0.03, "seed {seed}: the held object rose only {dz} m");
            }
        }
        assert!(held >= 9, "{held} of 10 grasps held the object");
        // Push blocks the gripper: nothing to grasp with, a plain reset.
        let mut push = env(FetchTask::Push);
        let plain = push.reset_f64(&mut ChaCha8Rng::seed_from_u64(3));
        let grasped = push
            .reset_grasped(&mut ChaCha8Rng::seed_from_u64(3), 0.05)
            .unwrap();
        assert_eq!(plain.observation, grasped.observation);
        assert!(e.set_grasped_start_share(1.5).is_err());
    }

    fn arm(space: &str) -> FetchEnv {
        let assets = find_assets(None).expect("run ./scripts/setup.sh");
        let space = GoalSpace::builtin(space).unwrap();
        FetchEnv::with_goal_space(FetchTask::PickAndPlace, space, &assets).unwrap()
    }

    #[test]
    fn the_arm_taking_pick_and_place_goals_is_fetch_pick_and_place() {
        let (mut plain, mut one_arm) = (env(FetchTask::PickAndPlace), arm("pick_and_place"));
        let mut r1 = ChaCha8Rng::seed_from_u64(5);
        let mut r2 = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..3 {
            assert_eq!(plain.reset_f64(&mut r1), one_arm.reset_f64(&mut r2));
            for t in 0..10 {
                let a = [0.3, -0.2, 0.1 * t as f64 - 0.5, 0.4];
                assert_eq!(plain.step_f64(&a).unwrap(), one_arm.step_f64(&a).unwrap());
            }
        }
    }

    #[test]
    fn a_goal_is_judged_on_its_own_task_coordinates() {
        let mut reach = arm("reach");
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let first = reach.reset_f64(&mut rng);
        assert_eq!(first.observation.len(), 25, "the arm keeps its object");
        assert_eq!(first.achieved_goal, first.observation[0..3]);
        // The goal point on the gripper: reached for reach, not for
        // pick-and-place (the object lies at least 10 cm away).
        let mut state = reach.state();
        state.goal = first.observation[0..3].to_vec();
        let at = reach.set_state(&state).unwrap();
        assert!(at.is_success && at.desired_goal == at.achieved_goal);
        reach
            .set_goal_space(GoalSpace::builtin("pick_and_place").unwrap())
            .unwrap();
        let now = reach.set_state(&state).unwrap();
        assert!(!now.is_success, "the object is not at the gripper");
        assert_eq!(now.achieved_goal, now.observation[3..6]);
        let s: Vec<f32> = now.observation.iter().map(|&x| x as f32).collect();
        let g: Vec<f32> = now.observation[3..6].iter().map(|&x| x as f32).collect();
        assert!(reach.is_success(&s, &g));
        // A task of one coordinate: the object's height alone.
        let lift = GoalSpace {
            name: "lift".into(),
            coordinates: vec![Coordinate::ObjectZ],
            region: GoalSpace::builtin("pick_and_place").unwrap().region,
            tolerance: 0.02,
        };
        reach.set_goal_space(lift).unwrap();
        let mut table = reach.state();
        table.goal = vec![0.0, 0.0, now.observation[5]];
        let on = reach.set_state(&table).unwrap();
        assert!(on.is_success && on.desired_goal.len() == 1, "{on:?}");
        // Reach's model has no object: an object task is refused.
        let e = FetchEnv::with_goal_space(
            FetchTask::Reach,
            GoalSpace::builtin("push").unwrap(),
            &find_assets(None).unwrap(),
        )
        .err()
        .unwrap()
        .to_string();
        assert!(e.contains("no object"), "{e}");
    }

    #[test]
    fn unknown_env_names_list_the_valid_ones() {
        let err = FetchTask::parse("fetch-juggle").unwrap_err().to_string();
        assert!(
            err.contains("fetch-juggle") && err.contains("fetch-pick-and-place"),
            "{err}"
        );
    }

    #[test]
    fn missing_assets_name_where_they_were_looked_for_and_the_fix() {
        let err = find_assets(Some(Path::new("/nonexistent/assets")))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("/nonexistent/assets") && err.contains("scripts/setup.sh"),
            "{err}"
        );
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("fetch")).unwrap();
        std::fs::write(
            dir.path().join("fetch/push.xml"),
            "<mujoco><worldbody></mujoco>",
        )
        .unwrap();
        let err = FetchEnv::new(FetchTask::Push, dir.path())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("push.xml"), "{err}");
    }

    #[test]
    fn bad_states_and_actions_are_refused_with_the_field_named() {
        let mut e = env(FetchTask::Push);
        let mut state = e.state();
        state.qpos.pop();
        let (nq, _) = e.dims();
        let err = e.set_state(&state).unwrap_err().to_string();
        assert_eq!(err, format!("`qpos` has length {}, expected {nq}", nq - 1));
        let mut state = e.state();
        state.goal = vec![1.0, f64::NAN, 0.4];
        assert!(e
            .set_state(&state)
            .unwrap_err()
            .to_string()
            .contains("`goal` holds NaN"));
        let err = e
            .step_f64(&[0.0, f64::NAN, 0.0, 0.0])
            .unwrap_err()
            .to_string();
        assert!(err.contains("`action` holds NaN"), "{err}");
        assert!(e
            .step_f64(&[0.0; 3])
            .unwrap_err()
            .to_string()
            .contains("expected 4"));
    }

    #[test]
    fn an_unstable_step_is_reported_instead_of_returning_silently() {
        let mut e = env(FetchTask::Push);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        e.reset_f64(&mut rng);
        let mut state = e.state();
        state.qvel.iter_mut().for_each(|v| *v = 1e30);
        e.set_state(&state).unwrap();
        let step = e.step_f64(&[0.0; 4]).unwrap();
        let reason = step.unstable.expect("a 1e30 velocity must be reported");
        assert!(
            reason.contains("unstable") || reason.contains("non-finite"),
            "{reason}"
        );
    }

    #[test]
    fn resets_follow_gymnasium_robotics_sampling_and_the_seed() {
        let mut push = env(FetchTask::Push);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let g0 = push.initial_gripper_xpos;
        for _ in 0..20 {
            let s = push.reset_f64(&mut rng);
            let obj = &s.achieved_goal;
            let planar = ((obj[0] - g0[0]).powi(2) + (obj[1] - g0[1]).powi(2)).sqrt();
            assert!(
                planar >= 0.1 - 1e-9 && planar <= 0.15 * 2f64.sqrt() + 1e-9,
                "object at {planar}"
            );
            assert!(
                (s.desired_goal[2] - push.height_offset).abs() < 1e-12,
                "push goals lie on the table"
            );
            assert_eq!(s.observation.len(), 25);
            let after = push.step_f64(&[0.0, 0.0, 0.0, 1.0]).unwrap();
            assert_eq!(
                (after.observation[9], after.observation[10]),
                (0.0, 0.0),
                "blocked gripper"
            );
        }
        let mut pick = env(FetchTask::PickAndPlace);
        let airborne = (0..100)
            .filter(|_| pick.reset_f64(&mut rng).desired_goal[2] > pick.height_offset + 1e-9)
            .count();
        assert!(
            (30..=70).contains(&airborne),
            "about half the goals in the air, got {airborne}/100"
        );
        let mut slide = env(FetchTask::Slide);
        let far = slide.reset_f64(&mut rng).desired_goal[0] - slide.initial_gripper_xpos[0];
        assert!(
            (0.1..=0.7).contains(&far),
            "slide goals are offset by +0.4 m in x: {far}"
        );
        let mut reach = env(FetchTask::Reach);
        assert_eq!(reach.reset_f64(&mut rng).observation.len(), 10);
        let (mut a, mut b) = (env(FetchTask::Push), env(FetchTask::Push));
        let (mut ra, mut rb) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        assert_eq!(a.reset_f64(&mut ra), b.reset_f64(&mut rb));
        assert_eq!(
            a.step_f64(&[0.3, -0.2, 0.1, 1.0]).unwrap(),
            b.step_f64(&[0.3, -0.2, 0.1, 1.0]).unwrap()
        );
    }

    #[test]
    fn the_hold_action_keeps_the_gripper_where_it_is_and_the_finger_command() {
        let mut e = env(FetchTask::PickAndPlace);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        e.reset(&mut rng);
        let moving = [0.8f32, -0.5, 0.6, -0.7];
        let before = e.step(&Action::Continuous(moving.to_vec())).unwrap().state;
        let hold = e.hold_action(&moving).unwrap();
        assert_eq!(hold, vec![0.0, 0.0, 0.0, -0.7]);
        let mut s = before.clone();
        for _ in 0..10 {
            s = e.step(&Action::Continuous(hold.clone())).unwrap().state;
        }
        let drift: f32 = (0..3)
            .map(|i| (s[i] - before[i]).powi(2))
            .sum::<f32>()
            .sqrt();
        // The policy's motion would have moved it 10 x ~3 cm.
        assert!(drift < 0.01, "gripper drifted {drift} m while held");
    }
}

//! `fetch_sim`: runs one Fetch task and publishes its state.
//!
//! - `clock_mode: lockstep` waits for the action of step k before stepping
//!   (training as fast as the nodes allow); `realtime` steps at `rate_hz`
//!   with the latest action, like a real robot, and holds a zero action
//!   when none came for `action_timeout_s`.
//! - `lanes: N` (lockstep training) runs N episodes side by side on N
//!   simulations, so one lane's DDS round trip overlaps another's physics;
//!   the aimer and `pqm_node` answer each episode's states with its own goal.
//! - `mode: training` resets every `episode_len` steps, samples a goal per
//!   episode, publishes it on `pqm/goal`, and publishes each finished
//!   episode on `pqm/transitions` (sequence-numbered); every `test_every`-th
//!   episode is a greedy test episode (published flagged `test`: scored, never trained on).
//!   `mode: serve` is a live robot: from start-up it steps at `rate_hz`,
//!   holding the arm still and publishing state (episode 0: no goal),
//!   `/clock`, `joint_states` and `/tf`; a goal from `pqm/goal` (its own
//!   tasks only) is pursued from where the arm is (or from a fresh scene,
//!   with `reset_on_goal: true`); `~/reset` gives a new scene. The goal
//!   action `pqm/achieve_goal` takes the same goals, with feedback every
//!   step and a result ([`crate::fetch_sim::goal_server`]).
//! - `/clock` carries the simulator's running time (never going back:
//!   it continues across episodes and resets), and with `use_sim_time`
//!   every stamp fetch_sim writes is that time (wall time otherwise);
//!   `joint_states` the joints (URDF names), `/robot_description` the
//!   URDF, `/tf` and `/tf_static` every link's frame, the gripper and the
//!   object, `pqm/markers` the goal and the object ([`crate::serving::scene`]); with
//!   `camera_hz` > 0, `camera/image_raw` and `camera/camera_info` a
//!   rendered view of the scene ([`crate::fetch_sim::camera`]).

mod actions;
pub mod camera;
mod episodes;
pub mod goal_server;
mod lanes;
pub mod reset_service;
mod sim;
mod standard_goals;
mod teleop;

use crate::runtime::node::{BadParameter, NodeSpec, RosNode};
use crate::runtime::params::Range;
use crate::serving::goal_policy::{goal_params, GoalPolicy, ServedTask};
use crate::serving::scene::SimClock;
use crate::topics;
use anyhow::{Context, Result};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchModel, ACTION_DIM};
use pqm_envs::{GoalEnv, GoalSpace};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::msg::{Action, Goal, State, TransitionBatch};
use pqm_msgs::rosgraph_msgs::Clock;
use pqm_msgs::sensor_msgs::JointState;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim::Sim;
use std::io::Write;
use std::time::{Duration, Instant};

crate::param_enum! {
    /// How the simulator is driven.
    pub enum Mode {
        /// Own goals, resets and transitions.
        Training = "training",
        /// A live robot taking goals from `pqm/goal`.
        Serve = "serve",
    }
}

crate::param_enum! {
    /// When a step is taken.
    pub enum ClockMode {
        /// After the step's action arrived (or timed out).
        Lockstep = "lockstep",
        /// Every `1 / rate_hz` with the latest action.
        Realtime = "realtime",
    }
}

crate::param_enum! {
    /// Where actions come from.
    pub enum PolicySource {
        /// `pqm/action` (pqm_node).
        External = "external",
        /// Uniformly random (plumbing tests).
        Random = "random",
        /// Zero (plumbing tests).
        Zero = "zero",
    }
}

crate::declare_params! {
    /// fetch_sim's own parameters (beside the goal checks' and the camera's).
    pub struct SimParams {
        /// Fetch task to simulate
        env: String = FetchModel::Reach.name(), Range::OneOf(&FetchModel::NAMES);
        /// training: own goals, resets, transitions; serve: goals from pqm/goal
        mode: Mode = Mode::Training, Range::OneOf(Mode::NAMES);
        /// lockstep: wait for each step's action; realtime: step at rate_hz
        /// with the latest action
        clock_mode: ClockMode = ClockMode::Lockstep, Range::OneOf(ClockMode::NAMES);
        /// realtime step rate (Fetch control period 0.04 s = 25 Hz)
        rate_hz: f64 = 25.0, Range::Double(1.0, 1000.0);
        /// realtime: hold a zero action when no action came for this long;
        /// lockstep: give up waiting for a step's action after this long and
        /// apply zero
        action_timeout_s: f64 = 0.5, Range::Double(0.001, 60.0);
        /// steps per episode (training) or per goal (serve)
        episode_len: u32 = pqm_envs::fetch::EPISODE_STEPS as u32, Range::Int(1, 100_000);
        /// training: every n-th episode is a greedy test episode (0: never)
        test_every: u64 = 10u64, Range::Int(0, 1_000_000);
        /// training, pick-and-place: share of the training episodes (never
        /// test ones) that start with the object already held a few cm above
        /// the table, after a scripted grasp (the HER paper's exploration
        /// aid; `pqm train --grasped-start`); 0 = the paper's set-up
        grasped_start_share: f64 = crate::serving::model::learner_preset().grasped_start_share, Range::Double(0.0, 1.0);
        /// training, pick-and-place: the most (m) a grasped start lifts the
        /// object above the table, U(0.02, this) (`pqm train
        /// --grasped-start-max-lift`)
        grasped_start_max_lift: f64 = crate::serving::model::learner_preset().grasped_start_max_lift, Range::Double(pqm_envs::GraspedStarts::MIN_LIFT, pqm_envs::GraspedStarts::HIGHEST_LIFT);
        /// stop after this many episodes (0: run until SIGINT)
        max_episodes: u64 = 0u64, Range::Int(0, i64::MAX);
        /// seed of resets and goals
        seed: u64 = 1u64, Range::Int(0, i64::MAX);
        /// external: actions from pqm/action; random/zero: no policy node
        /// (plumbing tests)
        policy: PolicySource = PolicySource::External, Range::OneOf(PolicySource::NAMES);
        /// serve: a new goal starts from a fresh scene (false: from where the
        /// arm and the object are, as on a real robot; `~/reset` gives a new
        /// scene)
        reset_on_goal: bool = false, Range::Any;
        /// the tasks whose goals the one arm of `env` takes, by name:
        /// built-in (reach, push, slide, pick_and_place) or defined in
        /// task_file; serve: each answered by its own aimer_node (e.g.
        /// reach, push, pick_and_place on fetch-pick-and-place, gripper
        /// free), a goal of any other task refused and counted; training:
        /// one task, whose goals it draws (its transitions name it); empty:
        /// the env's own task, other tasks' goals being other simulators'
        tasks: Vec<String> = Vec::new(), Range::Any;
        /// YAML list of task definitions (name, coordinates, region,
        /// tolerance: params/tasks.yaml) that `tasks` may name beside the
        /// built-in ones
        task_file: String = "", Range::Any;
        /// identity on transitions (default: node name and process id)
        sim_id: String = "", Range::Any;
        /// CSV of finished episodes (episode, test, success, final distance,
        /// steps, wall_s: the episode's seconds, ended_s: seconds from
        /// start-up to its end); empty: none
        stats_file: String = "", Range::Any;
        /// fault injection (tests, drills): every n-th episode's 10th step
        /// is made unstable (joint velocities 1e30); 0: off
        fault_every: u64 = 0u64, Range::Int(0, i64::MAX);
        /// lockstep training: episodes run side by side, each on its own
        /// simulation; while one waits for its action the others step, so
        /// the DDS round trips overlap the physics (more than 1 needs mode
        /// training, clock_mode lockstep, policy external)
        lanes: usize = 1usize, Range::Int(1, 16);
        /// serve: the task of the goals given as geometry_msgs/PointStamped
        /// on /clicked_point (rviz2's Publish Point), in `world` or a frame
        /// /tf_static places in it; empty: off
        clicked_point_task: String = "", Range::Any;
        /// serve: the task of the goals given as geometry_msgs/PoseStamped on
        /// /goal_pose (rviz2's Goal Pose; the position is the goal); empty: off
        goal_pose_task: String = "", Range::Any;
        /// serve: cmd_twist carries geometry_msgs/TwistStamped (false: plain
        /// geometry_msgs/Twist, in base_link), as teleop_twist_keyboard's
        /// `stamped` parameter says
        teleop_stamped: bool = true, Range::Any;
        /// serve: a teleop command moves the idle arm for this long (then it
        /// holds still until the next)
        teleop_timeout_s: f64 = 0.5, Range::Double(0.01, 60.0);
        /// serve: seconds an ended goal's result stays available to the goal
        /// action's `get_result` (rclcpp's default result_timeout, 15 min)
        action_result_keep_s: f64 = 900.0, Range::Double(0.0, 1e9);
        /// folder with fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets)
        assets: String = "", Range::Any;
    }
}

/// The node's declaration.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "fetch_sim",
        about: "MuJoCo Fetch simulation: publishes states, /clock and joint states, applies actions, manages episodes and goals, publishes transitions",
        params: [SimParams::specs(), goal_params(), crate::fetch_sim::camera::params()].concat(),
        topics: vec![&topics::STATE, &topics::ACTION, &topics::GOAL, &topics::TRANSITIONS, &topics::CLOCK, &topics::JOINT_STATES, &topics::TF, &topics::TF_STATIC, &topics::MARKERS, &topics::CAMERA_IMAGE, &topics::CAMERA_INFO, &topics::DIAGNOSTICS, &topics::CLICKED_POINT, &topics::GOAL_POSE, &topics::CMD_TWIST],
    }
}

/// The goal spaces the arm serves (`tasks`, or the env's own task) and the
/// goal checks for them: the same as the aimers', so both accept, clamp or
/// refuse the same goals. An arm of several tasks is the only one: goals of
/// other tasks are refused; a single-task simulator leaves the other
/// built-in tasks to other simulators.
fn served_goals(
    p: &crate::runtime::params::Params,
    sp: &SimParams,
    task: FetchModel,
) -> Result<(Vec<GoalSpace>, GoalPolicy)> {
    let names = &sp.tasks;
    let spaces: Vec<GoalSpace> = if names.is_empty() {
        vec![task.goal_space()]
    } else {
        crate::serving::task_file::resolve_spaces(names, &sp.task_file, task.obs_dim() > 10)?
    };
    pqm_envs::goal_space::check_goal_spaces(&spaces, task.obs_dim() > 10).map_err(|e| {
        BadParameter(format!(
            "parameter `tasks` = {names:?} on env {}: {e}",
            task.name()
        ))
    })?;
    let served: Vec<ServedTask> = spaces.iter().map(ServedTask::of).collect();
    let others = if names.is_empty() {
        GoalPolicy::builtin_others(&served)
    } else {
        Vec::new()
    };
    Ok((spaces, GoalPolicy::from_params(p, served, others)))
}

/// The parameters `run` acts on, typed and checked together.
struct Settings {
    params: SimParams,
    task: FetchModel,
    spaces: Vec<GoalSpace>,
    goals: GoalPolicy,
    assets: std::path::PathBuf,
    action_timeout: Duration,
    period: Duration,
}

impl Settings {
    fn read(p: &crate::runtime::params::Params) -> Result<Self> {
        let params = SimParams::read(p);
        let task = FetchModel::parse(&params.env)?;
        let (spaces, goals) = served_goals(p, &params, task)?;
        let assets =
            find_assets((!params.assets.is_empty()).then(|| std::path::Path::new(&params.assets)))?;
        let settings = Self {
            action_timeout: Duration::from_secs_f64(params.action_timeout_s),
            period: Duration::from_secs_f64(1.0 / params.rate_hz),
            params,
            task,
            spaces,
            goals,
            assets,
        };
        settings.check()?;
        Ok(settings)
    }

    /// Refuses the combinations the simulator cannot run, naming them.
    fn check(&self) -> Result<()> {
        let SimParams {
            lanes,
            mode,
            clock_mode,
            policy,
            ..
        } = self.params;
        let lane_ready = mode == Mode::Training
            && clock_mode == ClockMode::Lockstep
            && policy == PolicySource::External;
        if lanes > 1 && !lane_ready {
            return Err(BadParameter(format!(
                "parameter `lanes` = {lanes}: more than 1 lane needs mode:=training, clock_mode:=lockstep and policy:=external (got mode {}, clock_mode {}, policy {})",
                mode.as_str(),
                clock_mode.as_str(),
                policy.as_str()
            ))
            .into());
        }
        if self.spaces.len() > 1 && mode == Mode::Training {
            return Err(BadParameter(
                "parameter `tasks`: an arm serving several tasks needs mode:=serve (training runs one task per simulator)".into(),
            )
            .into());
        }
        Ok(())
    }

    /// A simulation of the first task's goal space.
    fn new_env(&self) -> Result<FetchEnv> {
        let mut env = FetchEnv::with_goal_space(self.task, self.spaces[0].clone(), &self.assets)?;
        env.set_grasped_starts(pqm_envs::GraspedStarts {
            share: self.params.grasped_start_share,
            max_lift: self.params.grasped_start_max_lift,
        })?;
        Ok(env)
    }
}

/// The `stats_file` (one line per episode), opened with its header.
fn open_stats(path: &str) -> Result<Option<(std::fs::File, Instant)>> {
    if path.is_empty() {
        return Ok(None);
    }
    let mut f = std::fs::File::create(path).with_context(|| format!("stats_file {path}"))?;
    writeln!(
        f,
        "episode,test,success,final_distance,steps,wall_s,ended_s"
    )?;
    Ok(Some((f, Instant::now())))
}

/// The simulator's publishers, schedules and counters for `env`.
fn new_sim(node: &mut RosNode, s: &Settings, env: &FetchEnv) -> Result<Sim> {
    let p = &s.params;
    let sim_id = match p.sim_id.as_str() {
        "" => format!("{}#{}", node.fqn(), std::process::id()),
        id => id.to_string(),
    };
    Ok(Sim {
        state_pub: node.publisher::<State>(&topics::STATE)?,
        goal_pub: node.publisher::<Goal>(&topics::GOAL)?,
        trans_pub: node.publisher::<TransitionBatch>(&topics::TRANSITIONS)?,
        clock_pub: node.publisher::<Clock>(&topics::CLOCK)?,
        joints_pub: node.publisher::<JointState>(&topics::JOINT_STATES)?,
        health: node.health.clone(),
        indices: env.task().indices.clone(),
        training: p.mode == Mode::Training,
        env_name: p.env.clone(),
        task_name: s.spaces[0].name.clone(),
        named_tasks: !p.tasks.is_empty(),
        sim_id,
        episode_len: p.episode_len,
        test_every: p.test_every,
        fault_every: p.fault_every,
        stats: open_stats(&p.stats_file)?,
        id_base: (std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_millis() as u64)
            * 1000,
        count: 0,
        seq: 0,
        steps_run: 0,
        latencies: Vec::new(),
        steady_latencies: Vec::new(),
        mark: None,
        holding: false,
        camera: crate::fetch_sim::camera::Camera::start(node, s.task, &s.assets)?,
        scene: crate::serving::scene::Scene::start(node, env, &Time::default())?,
        clock: SimClock::default(),
        sim_time: node.sim_time(),
        last_action: vec![0.0; ACTION_DIM],
        idle_steps: 0,
    })
}

/// Runs the node until SIGINT/SIGTERM or `max_episodes`.
pub fn run(node: &mut RosNode) -> Result<()> {
    let settings = Settings::read(&node.params)?;
    let env = settings.new_env()?;
    let mut sim = new_sim(node, &settings, &env)?;
    let action_sub = node.subscription::<Action>(&topics::ACTION)?;
    let goal_sub = node.subscription::<Goal>(&topics::GOAL)?;
    let sp = &settings.params;
    let mut rng = ChaCha8Rng::seed_from_u64(sp.seed);
    let loop_started = Instant::now();
    tracing::info!(target: "pqm", env = %sp.env, task = %sim.task_name, mode = sp.mode.as_str(), clock = sp.clock_mode.as_str(), lanes = sp.lanes, sim_id = %sim.sim_id, "simulating");
    if sp.lanes > 1 {
        let mut envs = vec![env];
        for _ in 1..sp.lanes {
            envs.push(settings.new_env()?);
        }
        lanes::run_lanes(
            &mut sim,
            envs,
            &action_sub,
            node,
            &mut rng,
            sp.max_episodes,
            settings.action_timeout,
        )?;
    } else {
        // Serving is a live robot: a scene from start-up, and `~/reset`.
        let mut env = env;
        let teleop = match sp.mode {
            Mode::Training => None,
            Mode::Serve => Some(teleop::Teleop::start(
                node,
                sp.teleop_stamped,
                Duration::from_secs_f64(sp.teleop_timeout_s),
                &env,
            )?),
        };
        let (reset_service, action, standard) = match sp.mode {
            Mode::Training => (None, None, None),
            Mode::Serve => {
                env.reset(&mut rng);
                let keep = Duration::from_secs_f64(sp.action_result_keep_s);
                (
                    Some(crate::fetch_sim::reset_service::ResetService::start(node)?),
                    Some(goal_server::GoalServer::start(node, keep)?),
                    standard_goals::StandardGoals::start(
                        node,
                        &sp.clicked_point_task,
                        &sp.goal_pose_task,
                        &settings.spaces,
                        &env,
                    )?,
                )
            }
        };
        let mut driver = episodes::Driver {
            node,
            settings: &settings,
            sim: &mut sim,
            env,
            rng,
            action_sub: &action_sub,
            goal_sub: &goal_sub,
            reset_service,
            user_goal: None,
            next_goal: None,
            action,
            action_goal: None,
            standard,
            announce: false,
            teleop,
        };
        driver.run()?;
    }
    sim.close(loop_started.elapsed().as_secs_f64());
    Ok(())
}

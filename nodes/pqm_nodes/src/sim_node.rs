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
//!   with `reset_on_goal: true`); `~/reset` gives a new scene.
//! - `/clock` carries the simulator's running time (never going back:
//!   it continues across episodes and resets), and with `use_sim_time`
//!   every stamp fetch_sim writes is that time (wall time otherwise);
//!   `joint_states` the joints (URDF names), `/tf` and `/tf_static` the
//!   frames, `pqm/markers` the goal and the object ([`crate::scene`]); with
//!   `camera_hz` > 0, `camera/image_raw` and `camera/camera_info` a
//!   rendered view of the scene ([`crate::camera`]).

use crate::counters::Counter;
use crate::goal_policy::{goal_params, judge_one, GoalPolicy, ServedTask};
use crate::node::{take_timeout, BadParameter, Health, NodeSpec, RosNode};
use crate::params::{ParamSpec, Range};
use crate::scene::SimClock;
use crate::topics;
use anyhow::{anyhow, Context, Result};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchTask, ACTION_DIM};
use pqm_envs::{Action as EnvAction, GoalEnv, GoalSpace};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::diagnostic_msgs::level;
use pqm_msgs::msg::{Action, Goal, State, TransitionBatch};
use pqm_msgs::rosgraph_msgs::Clock;
use pqm_msgs::sensor_msgs::JointState;
use pqm_msgs::std_msgs::Header;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ros2_client::{ParameterValue as V, Publisher};
use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The node's declaration.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "fetch_sim",
        about: "MuJoCo Fetch simulation: publishes states, /clock and joint states, applies actions, manages episodes and goals, publishes transitions",
        params: [vec![
            ParamSpec::new("env", V::String("fetch-reach".into()), Range::OneOf(&FetchTask::NAMES), "Fetch task to simulate"),
            ParamSpec::new("mode", V::String("training".into()), Range::OneOf(&["training", "serve"]), "training: own goals, resets, transitions; serve: goals from pqm/goal"),
            ParamSpec::new("clock_mode", V::String("lockstep".into()), Range::OneOf(&["lockstep", "realtime"]), "lockstep: wait for each step's action; realtime: step at rate_hz with the latest action"),
            ParamSpec::new("rate_hz", V::Double(25.0), Range::Double(1.0, 1000.0), "realtime step rate (Fetch control period 0.04 s = 25 Hz)"),
            ParamSpec::new("action_timeout_s", V::Double(0.5), Range::Double(0.001, 60.0), "realtime: hold a zero action when no action came for this long; lockstep: give up waiting for a step's action after this long and apply zero"),
            ParamSpec::new("episode_len", V::Integer(50), Range::Int(1, 100_000), "steps per episode (training) or per goal (serve)"),
            ParamSpec::new("test_every", V::Integer(10), Range::Int(0, 1_000_000), "training: every n-th episode is a greedy test episode (0: never)"),
            ParamSpec::new("grasped_start_share", V::Double(0.0), Range::Double(0.0, 1.0), "training, pick-and-place: share of the training episodes (never test ones) that start with the object already held a few cm above the table, after a scripted grasp (the HER paper's exploration aid; `pqm train --grasped-start`); 0 = the paper's set-up"),
            ParamSpec::new("max_episodes", V::Integer(0), Range::Int(0, i64::MAX), "stop after this many episodes (0: run until SIGINT)"),
            ParamSpec::new("seed", V::Integer(1), Range::Int(0, i64::MAX), "seed of resets and goals"),
            ParamSpec::new("policy", V::String("external".into()), Range::OneOf(&["external", "random", "zero"]), "external: actions from pqm/action; random/zero: no policy node (plumbing tests)"),
            ParamSpec::new("reset_on_goal", V::Boolean(false), Range::Any, "serve: a new goal starts from a fresh scene (false: from where the arm and the object are, as on a real robot; `~/reset` gives a new scene)"),
            ParamSpec::new("tasks", V::StringArray(Vec::new()), Range::Any, "the tasks whose goals the one arm of `env` takes, by name: built-in (reach, push, slide, pick_and_place) or defined in task_file; serve: each answered by its own aimer_node (e.g. reach, push, pick_and_place on fetch-pick-and-place, gripper free), a goal of any other task refused and counted; training: one task, whose goals it draws (its transitions name it); empty: the env's own task, other tasks' goals being other simulators'"),
            ParamSpec::new("task_file", V::String(String::new()), Range::Any, "YAML list of task definitions (name, coordinates, region, tolerance: params/tasks.yaml) that `tasks` may name beside the built-in ones"),
            ParamSpec::new("sim_id", V::String(String::new()), Range::Any, "identity on transitions (default: node name and process id)"),
            ParamSpec::new("stats_file", V::String(String::new()), Range::Any, "CSV of finished episodes (episode, test, success, final distance, steps, wall_s: the episode's seconds, ended_s: seconds from start-up to its end); empty: none"),
            ParamSpec::new("fault_every", V::Integer(0), Range::Int(0, i64::MAX), "fault injection (tests, drills): every n-th episode's 10th step is made unstable (joint velocities 1e30); 0: off"),
            ParamSpec::new("lanes", V::Integer(1), Range::Int(1, 16), "lockstep training: episodes run side by side, each on its own simulation; while one waits for its action the others step, so the DDS round trips overlap the physics (more than 1 needs mode training, clock_mode lockstep, policy external)"),
            ParamSpec::new("assets", V::String(String::new()), Range::Any, "folder with fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets)"),
        ], goal_params(), crate::camera::params()].concat(),
        topics: vec![&topics::STATE, &topics::ACTION, &topics::GOAL, &topics::TRANSITIONS, &topics::CLOCK, &topics::JOINT_STATES, &topics::TF, &topics::TF_STATIC, &topics::MARKERS, &topics::CAMERA_IMAGE, &topics::CAMERA_INFO, &topics::DIAGNOSTICS],
    }
}

struct Episode {
    id: u64,
    step: u32,
    test: bool,
    goal: Vec<f32>,
    states: Vec<f32>,
    actions: Vec<f32>,
    state: Vec<f32>,
    started: Instant,
    reached: bool,
    /// The weights version of the latest action applied (pqm_node swaps in
    /// a trainer's weights with the aimers); a cell, so that checking an
    /// action against its episode can note it.
    weights_version: std::cell::Cell<u64>,
}

/// How a step ended.
enum Stepped {
    /// The episode goes on.
    Running,
    /// The episode took its last step.
    Done,
    /// The simulation became unstable: the episode is dropped.
    Unstable,
}

/// What every episode of the simulator shares: its publishers, schedules
/// and counters, whether it runs one episode at a time or several lanes.
struct Sim {
    state_pub: Publisher<State>,
    goal_pub: Publisher<Goal>,
    trans_pub: Publisher<TransitionBatch>,
    clock_pub: Publisher<Clock>,
    joints_pub: Publisher<JointState>,
    health: Arc<Health>,
    indices: Vec<usize>,
    training: bool,
    env_name: String,
    task_name: String,
    /// Whether the arm serves tasks by name (`tasks`): transitions name
    /// the episode's task.
    named_tasks: bool,
    sim_id: String,
    episode_len: u32,
    test_every: u64,
    fault_every: u64,
    /// The `stats_file` and when it was opened.
    stats: Option<(std::fs::File, Instant)>,
    /// Episode ids are unique across restarts: start time in ms, then a count.
    id_base: u64,
    /// Episodes started.
    count: u64,
    /// Transition batches published.
    seq: u64,
    steps_run: u64,
    /// State-to-action latency of every externally driven step.
    latencies: Vec<Duration>,
    /// The same without each episode's first step, whose action also
    /// waits for the aimer's answer to the episode's new goal: the
    /// steady control loop.
    steady_latencies: Vec<Duration>,
    /// The rate is measured from the end of the first episode on, so that
    /// DDS discovery (the first action may wait for it) is not counted.
    mark: Option<(Instant, u64)>,
    /// Whether the last step held still for want of an action.
    holding: bool,
    /// The camera, when `camera_hz` > 0.
    camera: Option<crate::camera::Camera>,
    /// `/tf`, `/tf_static` and the markers.
    scene: crate::scene::Scene,
    /// The running simulated time (`/clock`).
    clock: SimClock,
    /// Whether stamps carry `clock` (`use_sim_time`) or wall time.
    sim_time: bool,
    /// The last action applied: an idle robot holds its fingers as they were.
    last_action: Vec<f32>,
    /// Steps taken while idle (the step of episode-0 states).
    idle_steps: u32,
}

impl Sim {
    /// Records the state-to-action time of step `step` of an episode.
    fn record_latency(&mut self, latency: Duration, step: u32) {
        self.latencies.push(latency);
        if step > 0 {
            self.steady_latencies.push(latency);
        }
    }

    /// The stamp of what is published now: the running simulated time
    /// with `use_sim_time`, else wall time.
    fn stamp(&self) -> Time {
        if self.sim_time {
            self.clock.stamp()
        } else {
            Time::now()
        }
    }

    fn publish_state(&self, ep: &Episode) {
        self.publish_observation(
            ep.id,
            ep.step,
            ep.state.clone(),
            ep.goal.clone(),
            self.training && !ep.test,
        );
    }

    /// A state on `pqm/state`, its achieved goal taken from `observation`.
    fn publish_observation(
        &self,
        episode: u64,
        step: u32,
        observation: Vec<f32>,
        desired_goal: Vec<f32>,
        explore: bool,
    ) {
        let _ = self.state_pub.publish(State {
            header: Header::new(self.stamp(), "world"),
            episode,
            step,
            achieved_goal: self.indices.iter().map(|&i| observation[i]).collect(),
            observation,
            desired_goal,
            explore,
        });
    }

    /// `/clock` and `/joint_states` of the state just published, and the
    /// camera's frame when one is due. They go out once that state's action
    /// is in (or the episode ended), not beside the state: each publication
    /// occupies this participant's event loop, and there they delayed the
    /// state on its way to the nodes that act on it (docs/BENCHMARKS.md, the
    /// ping-pong micro-benchmark).
    fn publish_extras(&mut self, env: &FetchEnv, goal: Option<&[f32]>) {
        let stamp = self.stamp();
        if let Some(camera) = &mut self.camera {
            camera.offer(env, stamp.clone());
        }
        let _ = self.clock_pub.publish(Clock {
            clock: self.clock.stamp(),
        });
        self.scene.publish(env, goal, &stamp);
        let js = env.joint_states();
        let _ = self.joints_pub.publish(JointState {
            header: Header::new(stamp, "world"),
            name: js.iter().map(|j| j.0.clone()).collect(),
            position: js.iter().map(|j| j.1).collect(),
            velocity: js.iter().map(|j| j.2).collect(),
            effort: Vec::new(),
        });
    }

    /// A new scene for the next episode: test episodes (and serving) always
    /// start as the paper's; training ones may start with the object held
    /// (`grasped_start_share`).
    fn reset(&self, env: &mut FetchEnv, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        if self.training && !self.is_test(self.count + 1) {
            env.reset_for_training(rng)
        } else {
            env.reset(rng)
        }
    }

    /// Whether the `ordinal`-th episode (1-based) is a greedy test episode.
    fn is_test(&self, ordinal: u64) -> bool {
        self.training && self.test_every > 0 && ordinal.is_multiple_of(self.test_every)
    }

    /// Starts an episode from `state` towards `goal`: in training, announces
    /// the goal on `pqm/goal`; publishes the first state.
    fn begin(&mut self, state: Vec<f32>, goal: Vec<f32>) -> Episode {
        self.count += 1;
        let test = self.is_test(self.count);
        let ep = Episode {
            id: self.id_base + self.count,
            step: 0,
            test,
            goal,
            states: state.clone(),
            actions: Vec::new(),
            state,
            started: Instant::now(),
            reached: false,
            weights_version: std::cell::Cell::new(0),
        };
        if self.training {
            let _ = self.goal_pub.publish(Goal {
                stamp: self.stamp(),
                task: self.task_name.clone(),
                values: ep.goal.iter().map(|&x| f64::from(x)).collect(),
            });
        }
        self.publish_state(&ep);
        ep
    }

    /// Applies `action` to `ep` (with the fault schedule) and publishes the
    /// new state. `extras`: publish `/clock` and `/joint_states` first.
    fn step(
        &mut self,
        env: &mut FetchEnv,
        ep: &mut Episode,
        action: Vec<f32>,
        extras: bool,
    ) -> Result<Stepped> {
        if extras {
            self.publish_extras(env, Some(&ep.goal));
        }
        // The episode's 1-based count, as its id holds it.
        let ordinal = ep.id - self.id_base;
        if self.fault_every > 0
            && ordinal.is_multiple_of(self.fault_every)
            && ep.step == 10.min(self.episode_len - 1)
        {
            let mut blown = env.state();
            blown.qvel.iter_mut().for_each(|v| *v = 1e30);
            env.set_state(&blown)?;
        }
        let step = env.step(&EnvAction::Continuous(action.clone()))?;
        // The clock follows the simulation whose extras go out (lanes: the first).
        if extras {
            self.clock.advance(env.dt());
        }
        self.last_action.clone_from(&action);
        if let Some(reason) = step.unstable {
            self.health.count(Counter::UnstableEpisodes, 1);
            tracing::warn!(target: "pqm", episode = ep.id, step = ep.step, %reason, "simulation unstable: episode dropped, resetting");
            return Ok(Stepped::Unstable);
        }
        ep.step += 1;
        ep.reached = step.success;
        ep.state = step.state;
        ep.states.extend_from_slice(&ep.state);
        ep.actions.extend_from_slice(&action);
        self.steps_run += 1;
        self.publish_state(ep);
        Ok(if ep.step >= self.episode_len {
            Stepped::Done
        } else {
            Stepped::Running
        })
    }

    /// Ends a finished episode: its record, and in training its
    /// transitions on `pqm/transitions` (test episodes flagged `test`,
    /// with their outcome and weights version: trainers score them and
    /// never train on them).
    fn end(&mut self, env: &FetchEnv, ep: &mut Episode, extras: bool) -> Result<()> {
        if extras {
            self.publish_extras(env, Some(&ep.goal));
        }
        finish(ep, &self.indices, &mut self.stats, &self.health)?;
        self.mark.get_or_insert((Instant::now(), self.steps_run));
        if self.training {
            let msg = TransitionBatch {
                header: Header::new(self.stamp(), "world"),
                sim_id: self.sim_id.clone(),
                seq: self.seq,
                episode: ep.id,
                env: self.env_name.clone(),
                task: if self.named_tasks {
                    self.task_name.clone()
                } else {
                    String::new()
                },
                test: ep.test,
                success: ep.reached,
                weights_version: ep.weights_version.get(),
                state_dim: ep.state.len() as u32,
                action_dim: ACTION_DIM as u32,
                states: std::mem::take(&mut ep.states),
                actions: std::mem::take(&mut ep.actions),
                goal: ep.goal.clone(),
            };
            self.trans_pub
                .publish(msg)
                .map_err(|e| anyhow!("cannot publish transitions: {e:?}"))?;
            self.seq += 1;
            self.health.set(Counter::TransitionsPublished, self.seq);
        }
        Ok(())
    }

    /// A step of the idle robot (serving, no goal): the arm holds still
    /// (fingers as last commanded) and the state goes out as episode 0,
    /// with `/clock`, `joint_states` and `/tf`, as a robot driver's would.
    fn idle_step(&mut self, env: &mut FetchEnv, rng: &mut ChaCha8Rng) -> Result<()> {
        let hold = pqm_envs::fetch::hold_still(&self.last_action);
        let step = env.step(&EnvAction::Continuous(hold))?;
        self.clock.advance(env.dt());
        let observation = match step.unstable {
            Some(reason) => {
                self.health.count(Counter::UnstableEpisodes, 1);
                tracing::warn!(target: "pqm", %reason, "simulation unstable while idle: new scene");
                env.reset(rng).0
            }
            None => step.state,
        };
        self.idle_steps = self.idle_steps.wrapping_add(1);
        self.publish_observation(0, self.idle_steps, observation, Vec::new(), false);
        self.publish_extras(env, None);
        Ok(())
    }

    /// A policy action drove a step: counts it and, after holding still,
    /// says that control is back.
    fn controlled(&mut self) {
        self.health.count(Counter::ControlledSteps, 1);
        if std::mem::take(&mut self.holding) {
            tracing::info!(target: "pqm", "actions again: control resumed");
            self.health.status(level::OK, "ok");
        }
    }

    /// Ends the run: logs its figures, then gives reliable writers a
    /// moment to deliver the last samples.
    fn close(&mut self, wall: f64) {
        self.summary(wall);
        self.health.flush();
        std::thread::sleep(Duration::from_millis(300));
    }

    /// Logs the run's figures: rate, state-to-action latency, episodes.
    fn summary(&mut self, wall: f64) {
        let (rate_steps, rate_wall) = match self.mark {
            Some((at, steps)) if self.steps_run > steps => {
                (self.steps_run - steps, at.elapsed().as_secs_f64())
            }
            _ => (self.steps_run, wall),
        };
        if !self.latencies.is_empty() {
            let q = |lat: &mut Vec<Duration>, p: f64| {
                lat.sort();
                lat.get(((lat.len().max(1) - 1) as f64 * p).round() as usize)
                    .map_or(f64::NAN, |d| d.as_secs_f64() * 1e6)
            };
            let (all, steady) = (&mut self.latencies, &mut self.steady_latencies);
            tracing::info!(target: "pqm", steps = self.steps_run, steps_per_s = format!("{:.1}", rate_steps as f64 / rate_wall), latency_p50_us = format!("{:.0}", q(all, 0.5)), latency_p99_us = format!("{:.0}", q(all, 0.99)), latency_max_us = format!("{:.0}", q(all, 1.0)), steady_p50_us = format!("{:.0}", q(steady, 0.5)), steady_p99_us = format!("{:.0}", q(steady, 0.99)), steady_max_us = format!("{:.0}", q(steady, 1.0)), "state-to-action summary");
        }
        if self.camera.is_some() {
            tracing::info!(target: "pqm", camera_frames = self.health.counter(Counter::CameraFrames), camera_frames_skipped = self.health.counter(Counter::CameraFramesSkipped), "camera summary");
        }
        tracing::info!(target: "pqm", episodes = self.count, transitions_published = self.seq, steps = self.steps_run, wall_s = format!("{wall:.1}"), "stopping");
    }
}

/// The goal spaces the arm serves (`tasks`, or the env's own task) and the
/// goal checks for them: the same as the aimers', so both accept, clamp or
/// refuse the same goals. An arm of several tasks is the only one: goals of
/// other tasks are refused; a single-task simulator leaves the other
/// built-in tasks to other simulators.
fn served_goals(
    p: &crate::params::Params,
    task: FetchTask,
) -> Result<(Vec<GoalSpace>, GoalPolicy)> {
    let names = p.strs("tasks");
    let spaces: Vec<GoalSpace> = if names.is_empty() {
        vec![task.goal_space()]
    } else {
        resolve_spaces(names, p.str("task_file"), task.obs_dim() > 10)?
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

/// The goal spaces `names` name: those of the task file (`task_file`, may
/// be empty), else the built-in ones; an unknown name, or a bad file, stops
/// start-up naming the parameter.
pub fn resolve_spaces(
    names: &[String],
    task_file: &str,
    has_object: bool,
) -> Result<Vec<GoalSpace>> {
    let defined = if task_file.is_empty() {
        Vec::new()
    } else {
        let text = std::fs::read_to_string(task_file).map_err(|e| {
            BadParameter(format!(
                "parameter `task_file` = {task_file}: cannot read it: {e}"
            ))
        })?;
        pqm_envs::goal_space::parse_goal_spaces(&text, has_object)
            .map_err(|e| BadParameter(format!("parameter `task_file` = {task_file}: {e}")))?
    };
    pqm_envs::goal_space::resolve(names, &defined).map_err(|e| {
        BadParameter(format!(
            "parameter `tasks`: {e} (others are defined in task_file)"
        ))
        .into()
    })
}

/// Runs the node until SIGINT/SIGTERM or `max_episodes`.
pub fn run(mut node: RosNode) -> Result<()> {
    let p = node.params.clone();
    let env_name = p.str("env").to_string();
    let task = FetchTask::parse(&env_name)?;
    let (spaces, goals) = served_goals(&p, task)?;
    let task_name = spaces[0].name.clone();
    let assets =
        find_assets((!p.str("assets").is_empty()).then(|| std::path::Path::new(p.str("assets"))))?;
    let training = p.str("mode") == "training";
    let lockstep = p.str("clock_mode") == "lockstep";
    let policy = p.str("policy").to_string();
    let lanes = p.i64("lanes") as usize;
    if lanes > 1 && !(training && lockstep && policy == "external") {
        return Err(BadParameter(format!(
            "parameter `lanes` = {lanes}: more than 1 lane needs mode:=training, clock_mode:=lockstep and policy:=external (got mode {}, clock_mode {}, policy {policy})",
            p.str("mode"),
            p.str("clock_mode")
        ))
        .into());
    }
    let grasped = p.f64("grasped_start_share");
    if spaces.len() > 1 && training {
        return Err(BadParameter(
            "parameter `tasks`: an arm serving several tasks needs mode:=serve (training runs one task per simulator)".into(),
        )
        .into());
    }
    let first_space = spaces[0].clone();
    let new_env = || -> Result<FetchEnv> {
        let mut env = FetchEnv::with_goal_space(task, first_space.clone(), &assets)?;
        env.set_grasped_start_share(grasped)?;
        Ok(env)
    };
    let mut env = new_env()?;
    let max_episodes = p.i64("max_episodes") as u64;
    let timeout = Duration::from_secs_f64(p.f64("action_timeout_s"));
    let period = Duration::from_secs_f64(1.0 / p.f64("rate_hz"));
    let sim_id = if p.str("sim_id").is_empty() {
        format!("{}#{}", node.fqn(), std::process::id())
    } else {
        p.str("sim_id").to_string()
    };
    let stats = match p.str("stats_file") {
        "" => None,
        path => {
            let mut f =
                std::fs::File::create(path).with_context(|| format!("stats_file {path}"))?;
            writeln!(
                f,
                "episode,test,success,final_distance,steps,wall_s,ended_s"
            )?;
            Some((f, Instant::now()))
        }
    };
    let mut sim = Sim {
        state_pub: node.publisher::<State>(&topics::STATE)?,
        goal_pub: node.publisher::<Goal>(&topics::GOAL)?,
        trans_pub: node.publisher::<TransitionBatch>(&topics::TRANSITIONS)?,
        clock_pub: node.publisher::<Clock>(&topics::CLOCK)?,
        joints_pub: node.publisher::<JointState>(&topics::JOINT_STATES)?,
        health: node.health.clone(),
        indices: env.task().indices.clone(),
        training,
        env_name: env_name.clone(),
        task_name: task_name.clone(),
        named_tasks: !p.strs("tasks").is_empty(),
        sim_id: sim_id.clone(),
        episode_len: p.i64("episode_len") as u32,
        test_every: p.i64("test_every") as u64,
        fault_every: p.i64("fault_every") as u64,
        stats,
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
        camera: crate::camera::Camera::start(&mut node, task, &assets)?,
        scene: crate::scene::Scene::start(&mut node, &env, &Time::default())?,
        clock: SimClock::default(),
        sim_time: node.sim_time(),
        last_action: vec![0.0; ACTION_DIM],
        idle_steps: 0,
    };
    let action_sub = node.subscription::<Action>(&topics::ACTION)?;
    let goal_sub = node.subscription::<Goal>(&topics::GOAL)?;
    let health = node.health.clone();
    let shutdown = node.shutdown_flag();
    let mut rng = ChaCha8Rng::seed_from_u64(p.i64("seed") as u64);
    let loop_started = Instant::now();
    tracing::info!(target: "pqm", env = %env_name, task = %task_name, mode = p.str("mode"), clock = p.str("clock_mode"), lanes, %sim_id, "simulating");

    if lanes > 1 {
        let mut envs = vec![env];
        for _ in 1..lanes {
            envs.push(new_env()?);
        }
        run_lanes(
            &mut sim,
            envs,
            &action_sub,
            &node,
            &mut rng,
            max_episodes,
            timeout,
        )?;
        sim.close(loop_started.elapsed().as_secs_f64());
        return Ok(());
    }

    let mut user_goal: Option<(usize, Vec<f32>)> = None;
    // Serving: a goal that replaced the one being pursued, pursued next.
    let mut next_goal: Option<(usize, Vec<f32>)> = None;
    // Serving is a live robot: a scene from start-up, and `~/reset`.
    let reset_service = if training {
        None
    } else {
        env.reset(&mut rng);
        Some(crate::reset_service::ResetService::start(&mut node)?)
    };
    let new_scene = |env: &mut FetchEnv, rng: &mut ChaCha8Rng| -> Result<String> {
        let (state, _) = env.reset(rng);
        let (_, object) = pqm_envs::fetch::frames::gripper_and_object(&state).unwrap_or_default();
        tracing::info!(target: "pqm", ?object, "~/reset: new scene");
        Ok(match object {
            Some(o) => format!(
                "new scene: object at ({:.3}, {:.3}, {:.3})",
                o[0], o[1], o[2]
            ),
            None => "new scene".to_string(),
        })
    };
    'episodes: while node.running() && (max_episodes == 0 || sim.count < max_episodes) {
        // Start an episode.
        let (state, goal): (Vec<f32>, Vec<f32>) = if training {
            sim.reset(&mut env, &mut rng)
        } else {
            // Serve: the goal that ended the last episode, or wait for a
            // goal of our task.
            let g = if let Some(g) = next_goal.take() {
                g
            } else {
                // Idle: hold the arm still at rate_hz until a goal comes.
                let mut next_tick = Instant::now();
                loop {
                    if !node.running() {
                        break 'episodes;
                    }
                    if let Some(service) = &reset_service {
                        service.serve(|| new_scene(&mut env, &mut rng));
                    }
                    let left = next_tick.saturating_duration_since(Instant::now());
                    match take_timeout(&goal_sub, left.min(Duration::from_millis(100))) {
                        Some(Ok((g, _))) => {
                            if let Some(v) = judge_one(&g, &goals, &health) {
                                break v;
                            }
                        }
                        Some(Err(e)) => {
                            health.warn(
                                Counter::GoalsUndecodable,
                                format_args!("undecodable goal: {e:?}"),
                            );
                        }
                        _ => {}
                    }
                    if Instant::now() >= next_tick {
                        sim.idle_step(&mut env, &mut rng)?;
                        next_tick += period;
                    }
                }
            };
            let (k, g) = g;
            if env.goal_space().name != spaces[k].name {
                env.set_goal_space(spaces[k].clone())?;
                sim.indices = spaces[k].obs_indices();
                sim.task_name = spaces[k].name.clone();
            }
            if p.bool("reset_on_goal") {
                env.reset(&mut rng);
            }
            let mut s = env.state();
            let values: Vec<f64> = g.iter().map(|&x| f64::from(x)).collect();
            s.goal = spaces[k].point_of(&values, env.goal()).to_vec();
            let now = env.set_state(&s)?;
            user_goal = Some((k, g.clone()));
            (now.observation.iter().map(|&x| x as f32).collect(), g)
        };
        let mut ep = sim.begin(state, goal);
        let mut published_at = Instant::now();
        let mut last_action: Option<(Vec<f32>, Instant)> = None;
        let mut next_tick = Instant::now() + period;
        loop {
            if !node.running() {
                break 'episodes;
            }
            // `~/reset` during an episode ends it: a new scene, then idle.
            if let Some(service) = &reset_service {
                if service.serve(|| new_scene(&mut env, &mut rng)) {
                    finish(&mut ep, &sim.indices, &mut sim.stats, &health)?;
                    continue 'episodes;
                }
            }
            // A new user goal while serving replaces the current one.
            if !training {
                while let Ok(Some((g, _))) = goal_sub.take() {
                    match judge_one(&g, &goals, &health) {
                        Some(v) if Some(&v) != user_goal.as_ref() => {
                            next_goal = Some(v);
                            tracing::info!(target: "pqm", "new goal: ending episode {}", ep.id);
                            finish(&mut ep, &sim.indices, &mut sim.stats, &health)?;
                            continue 'episodes;
                        }
                        _ => {}
                    }
                }
            }
            let action = match policy.as_str() {
                "random" => (0..ACTION_DIM)
                    .map(|_| rng.random_range(-1.0f32..1.0))
                    .collect(),
                "zero" => vec![0.0; ACTION_DIM],
                _ if lockstep => match wait_action(&action_sub, &ep, timeout, &health, &shutdown) {
                    Some(a) => {
                        sim.record_latency(published_at.elapsed(), ep.step);
                        sim.controlled();
                        a
                    }
                    None => {
                        sim.holding = true;
                        health.status(level::WARN, "holding: no action from pqm_node");
                        vec![0.0; ACTION_DIM]
                    }
                },
                _ => {
                    // Real time: the latest action of this episode.
                    while let Ok(Some((a, _))) = action_sub.take() {
                        if let Some(v) = check_action(&a, &ep, &health) {
                            last_action = Some((v, Instant::now()));
                        }
                    }
                    match &last_action {
                        Some((a, at)) if at.elapsed() <= timeout => {
                            sim.controlled();
                            a.clone()
                        }
                        _ => {
                            health.count(Counter::HeldZeroSteps, 1);
                            if !sim.holding {
                                sim.holding = true;
                                tracing::warn!(target: "pqm", "no action for {:.2} s: holding still (zero action)", timeout.as_secs_f64());
                            }
                            health.status(level::WARN, "holding: no action from pqm_node");
                            vec![0.0; ACTION_DIM]
                        }
                    }
                }
            };
            let stepped = sim.step(&mut env, &mut ep, action, true)?;
            published_at = Instant::now();
            match stepped {
                Stepped::Unstable => continue 'episodes,
                Stepped::Done => break,
                Stepped::Running => {}
            }
            if !lockstep {
                let now = Instant::now();
                if next_tick > now {
                    std::thread::sleep(next_tick - now);
                } else {
                    health.count(Counter::Overruns, 1);
                }
                next_tick += period;
            }
        }
        sim.end(&env, &mut ep, true)?;
    }
    sim.close(loop_started.elapsed().as_secs_f64());
    Ok(())
}

/// One simulation of a multi-lane run and the episode it is in.
struct Lane {
    env: FetchEnv,
    ep: Episode,
    /// When the state awaiting its action went out.
    published_at: Instant,
}

/// Lockstep training with several episodes side by side, one per lane:
/// each lane waits for the action of its own step, and while it waits the
/// others step, so the DDS hops of one lane overlap the physics of
/// another. Actions are matched to lanes by episode and step; a lane whose
/// action does not come within `timeout` applies zero. `/clock` and
/// `/joint_states` follow the first lane.
fn run_lanes(
    sim: &mut Sim,
    envs: Vec<FetchEnv>,
    action_sub: &ros2_client::Subscription<Action>,
    node: &RosNode,
    rng: &mut ChaCha8Rng,
    max_episodes: u64,
    timeout: Duration,
) -> Result<()> {
    let more = |sim: &Sim| max_episodes == 0 || sim.count < max_episodes;
    let mut lanes: Vec<Option<Lane>> = Vec::new();
    for mut env in envs {
        if !more(sim) {
            break;
        }
        let (state, goal) = sim.reset(&mut env, rng);
        let ep = sim.begin(state, goal);
        lanes.push(Some(Lane {
            env,
            ep,
            published_at: Instant::now(),
        }));
    }
    while node.running() && lanes.iter().any(Option::is_some) {
        // The lane an action arrived for, and the action.
        let mut due: Vec<(usize, Vec<f32>)> = Vec::new();
        let oldest = lanes
            .iter()
            .flatten()
            .map(|l| l.published_at)
            .min()
            .expect("a lane is running");
        let wait = (oldest + timeout)
            .saturating_duration_since(Instant::now())
            .min(Duration::from_millis(100));
        match take_timeout(action_sub, wait) {
            Some(Ok((a, _))) => {
                let lane = lanes.iter().position(|l| {
                    l.as_ref()
                        .is_some_and(|l| l.ep.id == a.episode && l.ep.step == a.step)
                });
                match lane {
                    Some(i) => {
                        let l = lanes[i].as_ref().expect("lane");
                        if let Some(v) = check_action(&a, &l.ep, &sim.health) {
                            sim.record_latency(l.published_at.elapsed(), l.ep.step);
                            sim.controlled();
                            due.push((i, v));
                        }
                    }
                    None => sim.health.count(Counter::ActionsStale, 1),
                }
            }
            Some(Err(e)) => sim.health.warn(
                Counter::ActionsUndecodable,
                format_args!("undecodable action: {e:?}"),
            ),
            None => {}
        }
        for (i, slot) in lanes.iter().enumerate() {
            if let Some(l) = slot {
                if l.published_at.elapsed() >= timeout && !due.iter().any(|(j, _)| *j == i) {
                    sim.health.count(Counter::ActionTimeouts, 1);
                    tracing::warn!(target: "pqm", episode = l.ep.id, step = l.ep.step, "no action within {:.2} s: applying zero", timeout.as_secs_f64());
                    sim.holding = true;
                    sim.health
                        .status(level::WARN, "holding: no action from pqm_node");
                    due.push((i, vec![0.0; ACTION_DIM]));
                }
            }
        }
        for (i, action) in due {
            let slot = &mut lanes[i];
            let l = slot.as_mut().expect("lane");
            let stepped = sim.step(&mut l.env, &mut l.ep, action, i == 0)?;
            l.published_at = Instant::now();
            if let Stepped::Running = stepped {
                continue;
            }
            if let Stepped::Done = stepped {
                sim.end(&l.env, &mut l.ep, i == 0)?;
            }
            if more(sim) {
                let (state, goal) = sim.reset(&mut l.env, rng);
                l.ep = sim.begin(state, goal);
                l.published_at = Instant::now();
            } else {
                *slot = None;
            }
        }
    }
    Ok(())
}

/// An action for this episode's current step, checked (else `None`, counted).
fn check_action(a: &Action, ep: &Episode, health: &crate::node::Health) -> Option<Vec<f32>> {
    if a.episode != ep.id {
        health.count(Counter::ActionsStale, 1);
        return None;
    }
    if a.action.len() != ACTION_DIM || a.action.iter().any(|x| !x.is_finite()) {
        health.warn(
            Counter::ActionsRejected,
            format_args!(
                "action rejected: expected {ACTION_DIM} finite values, got {:?}",
                a.action
            ),
        );
        return None;
    }
    ep.weights_version.set(a.weights_version);
    Some(a.action.iter().map(|x| x.clamp(-1.0, 1.0)).collect())
}

/// Lockstep: waits for the action of the current step.
fn wait_action(
    sub: &ros2_client::Subscription<Action>,
    ep: &Episode,
    timeout: Duration,
    health: &crate::node::Health,
    shutdown: &std::sync::atomic::AtomicBool,
) -> Option<Vec<f32>> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if shutdown.load(std::sync::atomic::Ordering::Relaxed) {
            return None;
        }
        if left.is_zero() {
            health.count(Counter::ActionTimeouts, 1);
            tracing::warn!(target: "pqm", episode = ep.id, step = ep.step, "no action within {:.2} s: applying zero", timeout.as_secs_f64());
            return None;
        }
        match take_timeout(sub, left.min(Duration::from_millis(100))) {
            Some(Ok((a, _))) if a.episode == ep.id && a.step == ep.step => {
                if let Some(v) = check_action(&a, ep, health) {
                    return Some(v);
                }
            }
            Some(Ok(_)) => health.count(Counter::ActionsStale, 1),
            Some(Err(e)) => {
                health.warn(
                    Counter::ActionsUndecodable,
                    format_args!("undecodable action: {e:?}"),
                );
            }
            None => {}
        }
    }
}

fn finish(
    ep: &mut Episode,
    indices: &[usize],
    stats: &mut Option<(std::fs::File, Instant)>,
    health: &crate::node::Health,
) -> Result<()> {
    let achieved: Vec<f32> = indices.iter().map(|&i| ep.state[i]).collect();
    let dist = achieved
        .iter()
        .zip(&ep.goal)
        .map(|(a, g)| (a - g).powi(2))
        .sum::<f32>()
        .sqrt();
    health.count(
        if ep.test {
            Counter::TestEpisodes
        } else {
            Counter::Episodes
        },
        1,
    );
    if ep.reached {
        health.count(
            if ep.test {
                Counter::TestSuccesses
            } else {
                Counter::Successes
            },
            1,
        );
    }
    tracing::info!(target: "pqm", episode = ep.id, test = ep.test, success = ep.reached, distance = format!("{dist:.3}"), steps = ep.step, "episode finished");
    if let Some((f, opened)) = stats {
        writeln!(
            f,
            "{},{},{},{:.4},{},{:.3},{:.3}",
            ep.id,
            u8::from(ep.test),
            u8::from(ep.reached),
            dist,
            ep.step,
            ep.started.elapsed().as_secs_f64(),
            opened.elapsed().as_secs_f64()
        )?;
        f.flush()?;
    }
    Ok(())
}

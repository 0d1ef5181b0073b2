//! `fetch_sim`: runs one Fetch task and publishes its state.
//!
//! - `clock_mode: lockstep` waits for the action of step k before stepping
//!   (training as fast as the nodes allow); `realtime` steps at `rate_hz`
//!   with the latest action, like a real robot, and holds a zero action
//!   when none came for `action_timeout_s`.
//! - `mode: training` resets every `episode_len` steps, samples a goal per
//!   episode, publishes it on `pqm/goal`, and publishes each finished
//!   episode on `pqm/transitions` (sequence-numbered); every `test_every`-th
//!   episode is a greedy test episode (not published for training).
//!   `mode: serve` takes goals from `pqm/goal` (its own task only) and
//!   pursues each from a fresh scene (or from where the arm is, with
//!   `reset_on_goal: false`).
//! - `/clock` carries simulation time, `joint_states` the joints.

use crate::goal_policy::{goal_params, judge_one, GoalPolicy};
use crate::node::{take_timeout, NodeSpec, RosNode};
use crate::params::{ParamSpec, Range};
use crate::topics;
use anyhow::{anyhow, Context, Result};
use pqm_envs::fetch::{find_assets, FetchEnv, FetchTask};
use pqm_envs::{Action as EnvAction, GoalEnv};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::diagnostic_msgs::level;
use pqm_msgs::msg::{Action, Goal, State, TransitionBatch};
use pqm_msgs::rosgraph_msgs::Clock;
use pqm_msgs::sensor_msgs::JointState;
use pqm_msgs::std_msgs::Header;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ros2_client::ParameterValue as V;
use std::io::Write;
use std::time::{Duration, Instant};

/// The task name of a Fetch environment (`fetch-pick-and-place` ->
/// `pick_and_place`), as goals and aimers name it.
pub fn task_of_env(env: &str) -> String {
    env.trim_start_matches("fetch-").replace('-', "_")
}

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
            ParamSpec::new("max_episodes", V::Integer(0), Range::Int(0, i64::MAX), "stop after this many episodes (0: run until SIGINT)"),
            ParamSpec::new("seed", V::Integer(1), Range::Int(0, i64::MAX), "seed of resets and goals"),
            ParamSpec::new("policy", V::String("external".into()), Range::OneOf(&["external", "random", "zero"]), "external: actions from pqm/action; random/zero: no policy node (plumbing tests)"),
            ParamSpec::new("reset_on_goal", V::Boolean(true), Range::Any, "serve: a new goal starts from a fresh scene"),
            ParamSpec::new("sim_id", V::String(String::new()), Range::Any, "identity on transitions (default: node name and process id)"),
            ParamSpec::new("stats_file", V::String(String::new()), Range::Any, "CSV of finished episodes (episode, test, success, final distance, steps, wall s); empty: none"),
            ParamSpec::new("fault_every", V::Integer(0), Range::Int(0, i64::MAX), "fault injection (tests, drills): every n-th episode's 10th step is made unstable (joint velocities 1e30); 0: off"),
            ParamSpec::new("assets", V::String(String::new()), Range::Any, "folder with fetch/*.xml (default: $PQM_FETCH_ASSETS, then .deps/assets)"),
        ], goal_params()].concat(),
        topics: vec![&topics::STATE, &topics::ACTION, &topics::GOAL, &topics::TRANSITIONS, &topics::CLOCK, &topics::JOINT_STATES, &topics::DIAGNOSTICS],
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
}

/// Runs the node until SIGINT/SIGTERM or `max_episodes`.
pub fn run(mut node: RosNode) -> Result<()> {
    let p = node.params.clone();
    let env_name = p.str("env").to_string();
    let task = FetchTask::parse(&env_name).map_err(|e| anyhow!("{e}"))?;
    let task_name = task_of_env(&env_name);
    // Serving: the same goal checks as the aimers, so both accept, clamp or
    // refuse the same goals.
    let goals = GoalPolicy::from_params(&p, &task_name, task.goal_indices().len());
    let assets =
        find_assets((!p.str("assets").is_empty()).then(|| std::path::Path::new(p.str("assets"))))
            .map_err(|e| anyhow!("{e}"))?;
    let mut env = FetchEnv::new(task, &assets).map_err(|e| anyhow!("{e}"))?;
    let training = p.str("mode") == "training";
    let lockstep = p.str("clock_mode") == "lockstep";
    let episode_len = p.i64("episode_len") as u32;
    let test_every = p.i64("test_every") as u64;
    let max_episodes = p.i64("max_episodes") as u64;
    let timeout = Duration::from_secs_f64(p.f64("action_timeout_s"));
    let period = Duration::from_secs_f64(1.0 / p.f64("rate_hz"));
    let policy = p.str("policy").to_string();
    let fault_every = p.i64("fault_every") as u64;
    let sim_id = if p.str("sim_id").is_empty() {
        format!("{}#{}", node.fqn(), std::process::id())
    } else {
        p.str("sim_id").to_string()
    };
    let mut stats = match p.str("stats_file") {
        "" => None,
        path => {
            let mut f =
                std::fs::File::create(path).with_context(|| format!("stats_file {path}"))?;
            writeln!(f, "episode,test,success,final_distance,steps,wall_s")?;
            Some(f)
        }
    };
    let state_pub = node.publisher::<State>(&topics::STATE)?;
    let goal_pub = node.publisher::<Goal>(&topics::GOAL)?;
    let trans_pub = node.publisher::<TransitionBatch>(&topics::TRANSITIONS)?;
    let clock_pub = node.publisher::<Clock>(&topics::CLOCK)?;
    let joints_pub = node.publisher::<JointState>(&topics::JOINT_STATES)?;
    let action_sub = node.subscription::<Action>(&topics::ACTION)?;
    let goal_sub = node.subscription::<Goal>(&topics::GOAL)?;
    let health = node.health.clone();
    let shutdown = node.shutdown_flag();
    let indices = env.task().indices.clone();
    let (d, da) = (env.state_dim(), 4usize);
    let mut rng = ChaCha8Rng::seed_from_u64(p.i64("seed") as u64);
    // Episode ids are unique across restarts: start time in ms, then a count.
    let id_base = (std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default()
        .as_millis() as u64)
        * 1000;
    let mut count = 0u64;
    let mut seq = 0u64;
    let mut user_goal: Option<Vec<f32>> = None;
    // State-to-action latency of every externally driven step, and steps run.
    let mut latencies: Vec<Duration> = Vec::new();
    let mut steps_run = 0u64;
    let loop_started = Instant::now();
    // The rate is measured from the end of the first episode on, so that
    // DDS discovery (the first action may wait for it) is not counted.
    let mut mark: Option<(Instant, u64)> = None;
    // Whether the last step held still for want of an action.
    let mut holding = false;
    tracing::info!(target: "pqm", env = %env_name, task = %task_name, mode = p.str("mode"), clock = p.str("clock_mode"), %sim_id, "simulating");

    let sim_time = |env: &FetchEnv| Time::from_nanos((env.time() * 1e9) as u64);
    let publish_state = |env: &FetchEnv, ep: &Episode| {
        let stamp = sim_time(env);
        let achieved: Vec<f32> = indices.iter().map(|&i| ep.state[i]).collect();
        let _ = state_pub.publish(State {
            header: Header::new(stamp, "world"),
            episode: ep.id,
            step: ep.step,
            observation: ep.state.clone(),
            achieved_goal: achieved,
            desired_goal: ep.goal.clone(),
            explore: training && !ep.test,
        });
    };
    // `/clock` and `/joint_states` of the state just published. They go out
    // once that state's action is in (or the episode ended), not beside the
    // state: each publication occupies this participant's event loop, and
    // there they delayed the state on its way to the nodes that act on it
    // (docs/BENCHMARKS.md, the ping-pong micro-benchmark).
    let publish_extras = |env: &FetchEnv| {
        let stamp = sim_time(env);
        let _ = clock_pub.publish(Clock {
            clock: stamp.clone(),
        });
        let js = env.joint_states();
        let _ = joints_pub.publish(JointState {
            header: Header::new(stamp, "world"),
            name: js.iter().map(|j| j.0.clone()).collect(),
            position: js.iter().map(|j| j.1).collect(),
            velocity: js.iter().map(|j| j.2).collect(),
            effort: Vec::new(),
        });
    };

    'episodes: while node.running() && (max_episodes == 0 || count < max_episodes) {
        // Start an episode.
        let (state, goal): (Vec<f32>, Vec<f32>) = if training {
            env.reset(&mut rng)
        } else {
            // Serve: wait for a goal of our task.
            let g = loop {
                if !node.running() {
                    break 'episodes;
                }
                match take_timeout(&goal_sub, Duration::from_millis(100)) {
                    Some(Ok((g, _))) => {
                        if let Some(v) = judge_one(&g, &goals, &health) {
                            break v;
                        }
                    }
                    Some(Err(e)) => {
                        health.warn("goals_undecodable", format_args!("undecodable goal: {e:?}"));
                    }
                    _ => {}
                }
            };
            if p.bool("reset_on_goal") || count == 0 {
                env.reset(&mut rng);
            }
            let mut s = env.state();
            s.goal = g.iter().map(|&x| f64::from(x)).collect();
            let now = env.set_state(&s).map_err(|e| anyhow!("{e}"))?;
            user_goal = Some(g.clone());
            (now.observation.iter().map(|&x| x as f32).collect(), g)
        };
        count += 1;
        let test = training && test_every > 0 && count.is_multiple_of(test_every);
        let mut ep = Episode {
            id: id_base + count,
            step: 0,
            test,
            goal: goal.clone(),
            states: state.clone(),
            actions: Vec::new(),
            state,
            started: Instant::now(),
            reached: false,
        };
        if training {
            let _ = goal_pub.publish(Goal {
                stamp: Time::now(),
                task: task_name.clone(),
                values: goal.iter().map(|&x| f64::from(x)).collect(),
            });
        }
        publish_state(&env, &ep);
        let mut published_at = Instant::now();
        let mut last_action: Option<(Vec<f32>, Instant)> = None;
        let mut next_tick = Instant::now() + period;
        while ep.step < episode_len {
            if !node.running() {
                break 'episodes;
            }
            // A new user goal while serving replaces the current one.
            if !training {
                while let Ok(Some((g, _))) = goal_sub.take() {
                    match judge_one(&g, &goals, &health) {
                        Some(v) if Some(&v) != user_goal.as_ref() => {
                            user_goal = Some(v);
                            tracing::info!(target: "pqm", "new goal: ending episode {}", ep.id);
                            finish(&mut ep, &env, &indices, &mut stats, &health)?;
                            continue 'episodes;
                        }
                        _ => {}
                    }
                }
            }
            let action = match policy.as_str() {
                "random" => (0..da).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
                "zero" => vec![0.0; da],
                _ if lockstep => match wait_action(&action_sub, &ep, timeout, &health, &shutdown) {
                    Some(a) => {
                        latencies.push(published_at.elapsed());
                        controlled(&health, &mut holding);
                        a
                    }
                    None => {
                        holding = true;
                        health.status(level::WARN, "holding: no action from pqm_node");
                        vec![0.0; da]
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
                            controlled(&health, &mut holding);
                            a.clone()
                        }
                        _ => {
                            health.count("held_zero_steps", 1);
                            if !holding {
                                holding = true;
                                tracing::warn!(target: "pqm", "no action for {:.2} s: holding still (zero action)", timeout.as_secs_f64());
                            }
                            health.status(level::WARN, "holding: no action from pqm_node");
                            vec![0.0; da]
                        }
                    }
                }
            };
            publish_extras(&env);
            if fault_every > 0
                && count.is_multiple_of(fault_every)
                && ep.step == 10.min(episode_len - 1)
            {
                let mut blown = env.state();
                blown.qvel.iter_mut().for_each(|v| *v = 1e30);
                env.set_state(&blown).map_err(|e| anyhow!("{e}"))?;
            }
            let step = env
                .step(&EnvAction::Continuous(action.clone()))
                .map_err(|e| anyhow!("{e}"))?;
            if let Some(reason) = step.unstable {
                health.count("unstable_episodes", 1);
                tracing::warn!(target: "pqm", episode = ep.id, step = ep.step, %reason, "simulation unstable: episode dropped, resetting");
                continue 'episodes;
            }
            ep.step += 1;
            ep.reached = step.success;
            ep.state = step.state.clone();
            ep.states.extend_from_slice(&step.state);
            ep.actions.extend_from_slice(&action);
            steps_run += 1;
            publish_state(&env, &ep);
            published_at = Instant::now();
            if !lockstep {
                let now = Instant::now();
                if next_tick > now {
                    std::thread::sleep(next_tick - now);
                } else {
                    health.count("overruns", 1);
                }
                next_tick += period;
            }
        }
        publish_extras(&env);
        finish(&mut ep, &env, &indices, &mut stats, &health)?;
        mark.get_or_insert((Instant::now(), steps_run));
        if training && !ep.test {
            let msg = TransitionBatch {
                header: Header::new(Time::now(), "world"),
                sim_id: sim_id.clone(),
                seq,
                episode: ep.id,
                env: env_name.clone(),
                state_dim: d as u32,
                action_dim: da as u32,
                states: std::mem::take(&mut ep.states),
                actions: std::mem::take(&mut ep.actions),
                goal: ep.goal.clone(),
            };
            trans_pub
                .publish(msg)
                .map_err(|e| anyhow!("cannot publish transitions: {e:?}"))?;
            seq += 1;
            health.set("transitions_published", seq);
        }
    }
    let wall = loop_started.elapsed().as_secs_f64();
    let (rate_steps, rate_wall) = match mark {
        Some((at, steps)) if steps_run > steps => (steps_run - steps, at.elapsed().as_secs_f64()),
        _ => (steps_run, wall),
    };
    if !latencies.is_empty() {
        latencies.sort();
        let q = |p: f64| {
            latencies[((latencies.len() - 1) as f64 * p).round() as usize].as_secs_f64() * 1e6
        };
        tracing::info!(target: "pqm", steps = steps_run, steps_per_s = format!("{:.1}", rate_steps as f64 / rate_wall), latency_p50_us = format!("{:.0}", q(0.5)), latency_p99_us = format!("{:.0}", q(0.99)), latency_max_us = format!("{:.0}", q(1.0)), "state-to-action summary");
    }
    tracing::info!(target: "pqm", episodes = count, transitions_published = seq, steps = steps_run, wall_s = format!("{wall:.1}"), "stopping");
    // Give reliable writers a moment to deliver the last samples.
    std::thread::sleep(Duration::from_millis(300));
    Ok(())
}

/// Counts a step driven by a policy action; after holding still, says
/// that control is back.
fn controlled(health: &crate::node::Health, holding: &mut bool) {
    health.count("controlled_steps", 1);
    if std::mem::take(holding) {
        tracing::info!(target: "pqm", "actions again: control resumed");
        health.status(level::OK, "ok");
    }
}

/// An action for this episode's current step, checked (else `None`, counted).
fn check_action(a: &Action, ep: &Episode, health: &crate::node::Health) -> Option<Vec<f32>> {
    if a.episode != ep.id {
        health.count("actions_stale", 1);
        return None;
    }
    if a.action.len() != 4 || a.action.iter().any(|x| !x.is_finite()) {
        health.warn(
            "actions_rejected",
            format_args!(
                "action rejected: expected 4 finite values, got {:?}",
                a.action
            ),
        );
        return None;
    }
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
            health.count("action_timeouts", 1);
            tracing::warn!(target: "pqm", episode = ep.id, step = ep.step, "no action within {:.2} s: applying zero", timeout.as_secs_f64());
            return None;
        }
        match take_timeout(sub, left.min(Duration::from_millis(100))) {
            Some(Ok((a, _))) if a.episode == ep.id && a.step == ep.step => {
                if let Some(v) = check_action(&a, ep, health) {
                    return Some(v);
                }
            }
            Some(Ok(_)) => health.count("actions_stale", 1),
            Some(Err(e)) => {
                health.warn(
                    "actions_undecodable",
                    format_args!("undecodable action: {e:?}"),
                );
            }
            None => {}
        }
    }
}

fn finish(
    ep: &mut Episode,
    env: &FetchEnv,
    indices: &[usize],
    stats: &mut Option<std::fs::File>,
    health: &crate::node::Health,
) -> Result<()> {
    let achieved: Vec<f32> = indices.iter().map(|&i| ep.state[i]).collect();
    let dist = achieved
        .iter()
        .zip(&ep.goal)
        .map(|(a, g)| (a - g).powi(2))
        .sum::<f32>()
        .sqrt();
    let _ = env;
    health.count(if ep.test { "test_episodes" } else { "episodes" }, 1);
    if ep.reached {
        health.count(
            if ep.test {
                "test_successes"
            } else {
                "successes"
            },
            1,
        );
    }
    tracing::info!(target: "pqm", episode = ep.id, test = ep.test, success = ep.reached, distance = format!("{dist:.3}"), steps = ep.step, "episode finished");
    if let Some(f) = stats {
        writeln!(
            f,
            "{},{},{},{:.4},{},{:.3}",
            ep.id,
            u8::from(ep.test),
            u8::from(ep.reached),
            dist,
            ep.step,
            ep.started.elapsed().as_secs_f64()
        )?;
        f.flush()?;
    }
    Ok(())
}

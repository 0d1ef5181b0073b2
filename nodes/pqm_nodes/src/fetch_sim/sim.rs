//! What every episode of the simulator shares ([`Sim`]: publishers,
//! schedules, counters) and the step logic: begin, step, end, the idle
//! robot's step, and the episode record.

use crate::counters::Counter;
use crate::runtime::node::Health;
use crate::serving::scene::SimClock;
use anyhow::{anyhow, Result};
use pqm_envs::fetch::{FetchEnv, ACTION_DIM};
use pqm_envs::{Action as EnvAction, GoalEnv};
use pqm_msgs::builtin_interfaces::Time;
use pqm_msgs::diagnostic_msgs::level;
use pqm_msgs::msg::{Goal, State, TransitionBatch};
use pqm_msgs::rosgraph_msgs::Clock;
use pqm_msgs::sensor_msgs::JointState;
use pqm_msgs::std_msgs::Header;
use rand_chacha::ChaCha8Rng;
use ros2_client::Publisher;
use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub(super) struct Episode {
    pub(super) id: u64,
    pub(super) step: u32,
    pub(super) test: bool,
    pub(super) goal: Vec<f32>,
    pub(super) states: Vec<f32>,
    pub(super) actions: Vec<f32>,
    pub(super) state: Vec<f32>,
    pub(super) started: Instant,
    pub(super) reached: bool,
    /// The weights version of the latest action applied (pqm_node swaps in
    /// a trainer's weights with the aimers); a cell, so that checking an
    /// action against its episode can note it.
    pub(super) weights_version: std::cell::Cell<u64>,
    /// The metric's estimate of the steps left, from the latest action
    /// applied (the goal action's feedback).
    pub(super) steps_to_go: std::cell::Cell<f32>,
}

impl Episode {
    /// The task's coordinates of the current state (`indices`: where they
    /// are in the observation) and their distance to the goal.
    pub(super) fn achieved(&self, indices: &[usize]) -> (Vec<f32>, f32) {
        let achieved: Vec<f32> = indices.iter().map(|&i| self.state[i]).collect();
        let dist = achieved
            .iter()
            .zip(&self.goal)
            .map(|(a, g)| (a - g).powi(2))
            .sum::<f32>()
            .sqrt();
        (achieved, dist)
    }
}

/// How a step ended.
pub(super) enum Stepped {
    /// The episode goes on.
    Running,
    /// The episode took its last step.
    Done,
    /// The simulation became unstable: the episode is dropped.
    Unstable,
}

/// What every episode of the simulator shares: its publishers, schedules
/// and counters, whether it runs one episode at a time or several lanes.
pub(super) struct Sim {
    pub(super) state_pub: Publisher<State>,
    pub(super) goal_pub: Publisher<Goal>,
    pub(super) trans_pub: Publisher<TransitionBatch>,
    pub(super) clock_pub: Publisher<Clock>,
    pub(super) joints_pub: Publisher<JointState>,
    pub(super) health: Arc<Health>,
    pub(super) indices: Vec<usize>,
    pub(super) training: bool,
    pub(super) env_name: String,
    pub(super) task_name: String,
    /// Whether the arm serves tasks by name (`tasks`): transitions name
    /// the episode's task.
    pub(super) named_tasks: bool,
    pub(super) sim_id: String,
    pub(super) episode_len: u32,
    pub(super) test_every: u64,
    pub(super) fault_every: u64,
    /// The `stats_file` and when it was opened.
    pub(super) stats: Option<(std::fs::File, Instant)>,
    /// Episode ids are unique across restarts: start time in ms, then a count.
    pub(super) id_base: u64,
    /// Episodes started.
    pub(super) count: u64,
    /// Transition batches published.
    pub(super) seq: u64,
    pub(super) steps_run: u64,
    /// State-to-action latency of every externally driven step.
    pub(super) latencies: Vec<Duration>,
    /// The same without each episode's first step, whose action also
    /// waits for the aimer's answer to the episode's new goal: the
    /// steady control loop.
    pub(super) steady_latencies: Vec<Duration>,
    /// The rate is measured from the end of the first episode on, so that
    /// DDS discovery (the first action may wait for it) is not counted.
    pub(super) mark: Option<(Instant, u64)>,
    /// Whether the last step held still for want of an action.
    pub(super) holding: bool,
    /// The camera, when `camera_hz` > 0.
    pub(super) camera: Option<crate::fetch_sim::camera::Camera>,
    /// `/tf`, `/tf_static` and the markers.
    pub(super) scene: crate::serving::scene::Scene,
    /// The running simulated time (`/clock`).
    pub(super) clock: SimClock,
    /// Whether stamps carry `clock` (`use_sim_time`) or wall time.
    pub(super) sim_time: bool,
    /// The last action applied: an idle robot holds its fingers as they were.
    pub(super) last_action: Vec<f32>,
    /// Steps taken while idle (the step of episode-0 states).
    pub(super) idle_steps: u32,
}

impl Sim {
    /// Records the state-to-action time of step `step` of an episode.
    pub(super) fn record_latency(&mut self, latency: Duration, step: u32) {
        self.latencies.push(latency);
        if step > 0 {
            self.steady_latencies.push(latency);
        }
    }

    /// The stamp of what is published now: the running simulated time
    /// with `use_sim_time`, else wall time.
    pub(super) fn stamp(&self) -> Time {
        if self.sim_time {
            self.clock.stamp()
        } else {
            Time::now()
        }
    }

    pub(super) fn publish_state(&self, ep: &Episode) {
        self.publish_observation(
            ep.id,
            ep.step,
            ep.state.clone(),
            ep.goal.clone(),
            self.training && !ep.test,
        );
    }

    /// A state on `pqm/state`, its achieved goal taken from `observation`.
    pub(super) fn publish_observation(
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
    pub(super) fn publish_extras(&mut self, env: &FetchEnv, goal: Option<&[f32]>) {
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
    pub(super) fn reset(&self, env: &mut FetchEnv, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
        if self.training && !self.is_test(self.count + 1) {
            env.reset_for_training(rng)
        } else {
            env.reset(rng)
        }
    }

    /// Whether the `ordinal`-th episode (1-based) is a greedy test episode.
    pub(super) fn is_test(&self, ordinal: u64) -> bool {
        self.training && self.test_every > 0 && ordinal.is_multiple_of(self.test_every)
    }

    /// Starts an episode from `state` towards `goal`: in training (and
    /// for a goal that came through the goal action, `announce`), announces
    /// the goal on `pqm/goal` for the aimers; publishes the first state.
    pub(super) fn begin(&mut self, state: Vec<f32>, goal: Vec<f32>, announce: bool) -> Episode {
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
            steps_to_go: std::cell::Cell::new(f32::NAN),
        };
        if self.training || announce {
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
    pub(super) fn step(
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
    pub(super) fn end(&mut self, env: &FetchEnv, ep: &mut Episode, extras: bool) -> Result<()> {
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
    /// (fingers as last commanded), or its gripper moves at a teleop
    /// `velocity` (m/s, world axes), and the state goes out as episode 0,
    /// with `/clock`, `joint_states` and `/tf`, as a robot driver's would.
    pub(super) fn idle_step(
        &mut self,
        env: &mut FetchEnv,
        rng: &mut ChaCha8Rng,
        velocity: Option<[f64; 3]>,
    ) -> Result<()> {
        let mut action = pqm_envs::fetch::hold_still(&self.last_action);
        if let Some(v) = velocity {
            action[..3].copy_from_slice(&pqm_envs::fetch::action_of_velocity(v, env.dt()));
        }
        let step = env.step(&EnvAction::Continuous(action))?;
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
    pub(super) fn controlled(&mut self) {
        self.health.count(Counter::ControlledSteps, 1);
        if std::mem::take(&mut self.holding) {
            tracing::info!(target: "pqm", "actions again: control resumed");
            self.health.status(level::OK, "ok");
        }
    }

    /// Ends the run: logs its figures, then gives reliable writers a
    /// moment to deliver the last samples.
    pub(super) fn close(&mut self, wall: f64) {
        self.summary(wall);
        self.health.flush();
        std::thread::sleep(Duration::from_millis(300));
    }

    /// Logs the run's figures: rate, state-to-action latency, episodes.
    pub(super) fn summary(&mut self, wall: f64) {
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

pub(super) fn finish(
    ep: &mut Episode,
    indices: &[usize],
    stats: &mut Option<(std::fs::File, Instant)>,
    health: &crate::runtime::node::Health,
) -> Result<()> {
    let (_, dist) = ep.achieved(indices);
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

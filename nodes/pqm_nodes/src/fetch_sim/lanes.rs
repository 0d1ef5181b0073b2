//! Lockstep training on several simulations side by side (`lanes`).

use super::actions::check_action;
use super::sim::{Episode, Sim, Stepped};
use crate::counters::Counter;
use crate::runtime::node::RosNode;
use crate::runtime::take::take_timeout;
use anyhow::Result;
use pqm_envs::fetch::{FetchEnv, ACTION_DIM};
use pqm_msgs::diagnostic_msgs::level;
use pqm_msgs::msg::Action;
use rand_chacha::ChaCha8Rng;
use std::time::{Duration, Instant};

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
pub(super) fn run_lanes(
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
        let ep = sim.begin(state, goal, false);
        lanes.push(Some(Lane {
            env,
            ep,
            published_at: Instant::now(),
        }));
    }
    while node.gate(|| {}) && lanes.iter().any(Option::is_some) {
        let mut due = arrived(sim, &lanes, action_sub, timeout);
        timed_out(sim, &lanes, timeout, &mut due);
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
                l.ep = sim.begin(state, goal, false);
                l.published_at = Instant::now();
            } else {
                *slot = None;
            }
        }
    }
    Ok(())
}

/// The lane an action arrived for within the wait, and the action
/// (checked; stale and undecodable ones counted).
fn arrived(
    sim: &mut Sim,
    lanes: &[Option<Lane>],
    action_sub: &ros2_client::Subscription<Action>,
    timeout: Duration,
) -> Vec<(usize, Vec<f32>)> {
    let mut due = Vec::new();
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
    due
}

/// The lanes whose action did not come within `timeout` apply zero.
fn timed_out(
    sim: &mut Sim,
    lanes: &[Option<Lane>],
    timeout: Duration,
    due: &mut Vec<(usize, Vec<f32>)>,
) {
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
}

//! `pqm_node` (quasi-metric + actor): for each state on `pqm/state` (the
//! newest of each episode) and the aimer's target for it on `pqm/target`
//! (the newest of that episode), publishes the action `a(s, s')`
//! and the estimated steps `f(s, s', a)` on `pqm/action`. Explores (random
//! action with probability `random_eps`, else gaussian noise `noise_eps`)
//! only on states marked `explore` (training episodes). With
//! `hold_at_goal`, a greedy state already at its goal gets the hold action
//! (no gripper motion) so that a pushed object stays there. New weights from
//! `pqm/weights` are swapped in between two control steps, whole or not
//! at all.

use crate::counters::Counter;
use crate::model::{model_params, Assembler, Model};
use crate::node::{take_either, take_timeout, Either, Health, NodeSpec, RosNode};
use crate::params::{ParamSpec, Range};
use crate::topics;
use anyhow::Result;
use pqm_msgs::msg::{Action, State, Target, WeightsChunk};
use pqm_msgs::std_msgs::Header;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ros2_client::{ParameterValue as V, Subscription};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The node's declaration.
pub fn spec() -> NodeSpec {
    let mut params = model_params();
    params.extend([
        ParamSpec::new("random_eps", V::Double(0.3), Range::Double(0.0, 1.0), "training: probability of a uniform random action").dynamic(),
        ParamSpec::new("noise_eps", V::Double(0.2), Range::Double(0.0, 1.0), "training: std of the gaussian action noise").dynamic(),
        ParamSpec::new("target_wait_s", V::Double(0.5), Range::Double(0.0, 60.0), "how long a state waits for the aimer's target of the same step"),
        ParamSpec::new("max_target_lag_steps", V::Integer(0), Range::Int(0, 1000), "after target_wait_s (or at once with act_on_latest_target), accept a target this many steps older than the state (real time: a few; lockstep: 0)"),
        ParamSpec::new("hold_at_goal", V::Boolean(false), Range::Any, "greedy states whose achieved goal is within goal_tolerance_m of their desired goal get no gripper motion (the actor's finger command kept) instead of the actor's action: keeps a pushed object at the goal (ours, not the paper's; `pqm evaluate --hold-at-goal` measures it)").dynamic(),
        ParamSpec::new("goal_tolerance_m", V::Double(pqm_envs::fetch::DISTANCE_THRESHOLD), Range::Double(0.0, 1.0), "hold_at_goal: distance (m) between achieved and desired goal within which the goal holds (Fetch's success threshold)").dynamic(),
        ParamSpec::new("act_on_latest_target", V::Boolean(false), Range::Any, "act at once on the newest target of the episode up to max_target_lag_steps old instead of waiting for this step's: takes the aimer off the control loop's critical path, the action then aims at a target computed from an earlier state (each episode's first step still waits)"),
    ]);
    NodeSpec {
        name: "pqm_node",
        about: "quasi-metric and actor: state + the aimer's target -> action a(s, s') and estimated steps f",
        params,
        topics: vec![&topics::STATE, &topics::TARGET, &topics::ACTION, &topics::WEIGHTS, &topics::DIAGNOSTICS],
    }
}

/// Drains weight chunks and swaps in complete, valid, newer files.
pub fn apply_weights(
    sub: &Subscription<WeightsChunk>,
    asm: &mut Assembler,
    model: &mut Model,
    health: &Health,
) {
    loop {
        let chunk = match sub.take() {
            Ok(Some((c, _))) => c,
            Ok(None) => return,
            Err(e) => {
                health.warn(
                    Counter::WeightsUndecodable,
                    format_args!("undecodable weights chunk: {e:?}"),
                );
                continue;
            }
        };
        match asm.push(chunk) {
            Ok(None) => {}
            Ok(Some((version, bytes))) => match model.apply(version, &bytes) {
                Ok(()) => {
                    health.count(Counter::WeightsSwapped, 1);
                    health.set(Counter::WeightsVersion, version);
                    tracing::info!(target: "pqm", version, "weights swapped");
                }
                Err(e) => {
                    health.warn(
                        Counter::WeightsRefused,
                        format_args!("{e}; keeping version {}", model.version),
                    );
                }
            },
            Err(e) => {
                health.warn(Counter::WeightsRefused, format_args!("{e}"));
            }
        }
    }
}

/// A state's observation, checked against the model's size.
pub fn check_state(s: &State, dim: usize) -> Result<(), BadState> {
    if s.observation.len() != dim {
        return Err(BadState::Size {
            episode: s.episode,
            step: s.step,
            len: s.observation.len(),
            dim,
        });
    }
    if s.observation.iter().any(|x| !x.is_finite()) {
        return Err(BadState::NotFinite {
            episode: s.episode,
            step: s.step,
        });
    }
    Ok(())
}

/// A state a policy cannot act on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadState {
    #[error(
        "state of episode {episode} step {step}: observation has {len} values, expected {dim}"
    )]
    Size {
        episode: u64,
        step: u32,
        len: usize,
        dim: usize,
    },
    #[error("state of episode {episode} step {step}: observation is not finite")]
    NotFinite { episode: u64, step: u32 },
}

/// Runs the node until SIGINT/SIGTERM.
pub fn run(mut node: RosNode) -> Result<()> {
    let p = node.params.clone();
    let mut model = Model::from_params(&p, None)?;
    let (d, da, _) = model.agent().dims();
    let state_sub = node.subscription::<State>(&topics::STATE)?;
    let target_sub = node.subscription::<Target>(&topics::TARGET)?;
    let weights_sub = node.subscription::<WeightsChunk>(&topics::WEIGHTS)?;
    let action_pub = node.publisher::<Action>(&topics::ACTION)?;
    let health = node.health.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(p.i64("seed") as u64 ^ 0xac70);
    let wait = Duration::from_secs_f64(p.f64("target_wait_s"));
    let max_lag = p.i64("max_target_lag_steps") as u32;
    let latest = p.bool("act_on_latest_target");
    let mut asm = Assembler::default();
    // States awaiting their target, the newest per episode, oldest first
    // (a simulator running several lanes interleaves its episodes).
    let mut pending: Vec<(State, Instant)> = Vec::new();
    // The newest target of each recent episode.
    let mut targets: VecDeque<Target> = VecDeque::new();
    let keep_target = |targets: &mut VecDeque<Target>, t: Target| match targets
        .iter_mut()
        .find(|o| o.episode == t.episode)
    {
        Some(o) if o.step <= t.step => *o = t,
        Some(_) => {}
        None => {
            if targets.len() == RECENT_EPISODES {
                targets.pop_front();
            }
            targets.push_back(t);
        }
    };
    let keep_state = |pending: &mut Vec<(State, Instant)>, s: State| {
        // Episode 0: an idle robot (no goal), nothing to act on.
        if s.episode == 0 {
            health.count(Counter::IdleStates, 1);
            return;
        }
        let before = pending.len();
        pending.retain(|(o, _)| o.episode != s.episode);
        health.count(Counter::StatesSkipped, (before - pending.len()) as u64);
        pending.push((s, Instant::now()));
    };
    tracing::info!(target: "pqm", weights_version = model.version, state_dim = d, "serving actions");
    while node.running() {
        apply_weights(&weights_sub, &mut asm, &mut model, &health);
        while let Ok(Some((t, _))) = target_sub.take() {
            keep_target(&mut targets, t);
        }
        if pending.is_empty() {
            match take_timeout(&state_sub, Duration::from_millis(100)) {
                Some(Ok((s, _))) => keep_state(&mut pending, s),
                Some(Err(e)) => {
                    health.warn(
                        Counter::StatesUndecodable,
                        format_args!("undecodable state: {e:?}"),
                    );
                }
                None => continue,
            }
        }
        // Only the newest state of an episode matters.
        while let Ok(Some((s, _))) = state_sub.take() {
            keep_state(&mut pending, s);
        }
        let mut waiting = false;
        let mut i = 0;
        while i < pending.len() {
            let (state, since) = &pending[i];
            if let Err(e) = check_state(state, d) {
                health.warn(Counter::StatesRejected, format_args!("{e}"));
                pending.remove(i);
                continue;
            }
            let fits = |t: &Target, lag: u32| {
                t.episode == state.episode
                    && t.step <= state.step
                    && state.step - t.step <= lag
                    && t.target_state.len() == d
                    && (state.desired_goal.is_empty() || t.goal == state.desired_goal)
            };
            let target = targets.iter().find(|t| t.episode == state.episode);
            let chosen = match target {
                Some(t) if fits(t, 0) => Some(t.clone()),
                Some(t) if (latest || since.elapsed() >= wait) && fits(t, max_lag) => {
                    Some(t.clone())
                }
                _ => None,
            };
            let Some(t) = chosen else {
                if since.elapsed() >= wait {
                    health.count(Counter::StatesWithoutTarget, 1);
                    pending.remove(i);
                } else {
                    waiting = true;
                    i += 1;
                }
                continue;
            };
            let (state, _) = pending.remove(i);
            let mut a = model.fast().act_toward(&state.observation, &t.target_state);
            if state.explore {
                let (re, ne) = (live_f64(&node, "random_eps"), live_f64(&node, "noise_eps"));
                if rng.random_bool(re) {
                    a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
                } else if ne > 0.0 {
                    let noise = rand_distr::Normal::new(0.0f32, ne as f32).expect("finite std");
                    a.iter_mut()
                        .for_each(|x| *x = (*x + rng.sample(noise)).clamp(-1.0, 1.0));
                }
            }
            if !state.explore
                && live_bool(&node, "hold_at_goal")
                && at_goal(&state, live_f64(&node, "goal_tolerance_m"))
            {
                a = pqm_envs::fetch::hold_still(&a);
                health.count(Counter::HeldAtGoal, 1);
            }
            debug_assert_eq!(a.len(), da);
            let steps = model
                .fast()
                .estimate_action(&state.observation, &t.target_state, &a)[0];
            // The state's stamp: the action answers that state.
            let _ = action_pub.publish(Action {
                header: Header::new(state.header.stamp.clone(), "world"),
                episode: state.episode,
                step: state.step,
                action: a,
                steps_to_go: steps,
                weights_version: model.version,
            });
            health.count(Counter::Actions, 1);
        }
        // Wake for the awaited target, or another lane's state.
        if waiting {
            match take_either(&target_sub, &state_sub, Duration::from_millis(20)) {
                Some(Either::First(Ok(t))) => keep_target(&mut targets, t),
                Some(Either::Second(Ok(s))) => keep_state(&mut pending, s),
                Some(Either::First(Err(e)) | Either::Second(Err(e))) => {
                    health.warn(
                        Counter::SamplesUndecodable,
                        format_args!("undecodable sample: {e:?}"),
                    );
                }
                None => {}
            }
        }
    }
    tracing::info!(target: "pqm", "stopping");
    Ok(())
}

/// Episodes whose newest target is kept (more than any simulator's lanes).
const RECENT_EPISODES: usize = 64;

/// Whether the state's achieved goal is within `tolerance` of its desired
/// goal (false when it names none).
fn at_goal(s: &State, tolerance: f64) -> bool {
    !s.desired_goal.is_empty()
        && s.achieved_goal.len() == s.desired_goal.len()
        && f64::from(s.goal_distance()) < tolerance
}

fn live_bool(node: &RosNode, name: &str) -> bool {
    match node.live_param(name) {
        V::Boolean(v) => v,
        _ => node.params.bool(name),
    }
}

fn live_f64(node: &RosNode, name: &str) -> f64 {
    match node.live_param(name) {
        V::Double(v) => v,
        _ => node.params.f64(name),
    }
}

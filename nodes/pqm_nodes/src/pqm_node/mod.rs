//! `pqm_node` (quasi-metric + actor): for each state on `pqm/state` (the
//! newest of each episode) and the aimer's target for it on `pqm/target`
//! (the newest of that episode), publishes the action `a(s, s')`
//! and the estimated steps `f(s, s', a)` on `pqm/action`. Explores (random
//! action with probability `random_eps`, else gaussian noise `noise_eps`)
//! only on states marked `explore` (training episodes). With
//! `hold_at_goal`, a greedy state already at its goal gets the hold action
//! (no gripper motion) so that a pushed object stays there. New weights from
//! `pqm/weights` are swapped in between two control steps, whole or not
//! at all. Each action also goes out as the gripper's velocity on
//! `pqm/cmd_twist` ([`crate::pqm_node::twist_out`]).

pub mod gripper_out;
pub mod twist_out;

use crate::counters::Counter;
use crate::pqm_node::gripper_out::GripperOut;
use crate::pqm_node::twist_out::TwistOut;
use crate::runtime::node::{Health, NodeSpec, RosNode};
use crate::runtime::params::Range;
use crate::runtime::take::{take_either, take_timeout, Either};
use crate::serving::inputs::{apply_weights, check_state};
use crate::serving::model::{learner_preset, model_params, Assembler, Model, NetParams};
use crate::topics;
use anyhow::Result;
use pqm_core::agent::{PolicyAction, RandomOrGaussian};
use pqm_msgs::msg::{Action, State, Target, WeightsChunk};
use pqm_msgs::std_msgs::Header;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ros2_client::{ParameterValue as V, Publisher, Subscription};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

crate::declare_params! {
    /// pqm_node's own parameters (beside the networks' [`NetParams`] and
    /// [`ServedWeights`]).
    pub struct PolicyParams {
        /// training: probability of a uniform random action
        random_eps: f64 = learner_preset().random_eps, Range::Double(0.0, 1.0), dynamic;
        /// training: std of the gaussian action noise
        noise_eps: f64 = learner_preset().noise_eps, Range::Double(0.0, 1.0), dynamic;
        /// how long a state waits for the aimer's target of the same step
        target_wait_s: f64 = 0.5, Range::Double(0.0, 60.0);
        /// after target_wait_s (or at once with act_on_latest_target),
        /// accept a target this many steps older than the state (real time:
        /// a few; lockstep: 0)
        max_target_lag_steps: u32 = 0u32, Range::Int(0, 1000);
        /// greedy states whose achieved goal is within goal_tolerance_m of
        /// their desired goal get no gripper motion (the actor's finger
        /// command kept) instead of the actor's action: keeps a pushed
        /// object at the goal (ours, not the paper's; `pqm evaluate
        /// --hold-at-goal` measures it)
        hold_at_goal: bool = false, Range::Any, dynamic;
        /// hold_at_goal: distance (m) between achieved and desired goal
        /// within which the goal holds (Fetch's success threshold)
        goal_tolerance_m: f64 = pqm_envs::fetch::DISTANCE_THRESHOLD, Range::Double(0.0, 1.0), dynamic;
        /// act at once on the newest target of the episode up to
        /// max_target_lag_steps old instead of waiting for this step's:
        /// takes the aimer off the control loop's critical path, the action
        /// then aims at a target computed from an earlier state (each
        /// episode's first step still waits)
        act_on_latest_target: bool = false, Range::Any;
        /// also publish each action as geometry_msgs/TwistStamped on
        /// pqm/cmd_twist (base_link, the gripper's velocity: MoveIt Servo's
        /// delta_twist_cmds when remapped)
        cmd_twist: bool = true, Range::Any;
        /// the control period the twist's velocity is over (Fetch: 0.04 s)
        control_period_s: f64 = 0.04, Range::Double(0.001, 10.0);
        /// the twist's speed cap (m/s; the direction kept); a full Fetch
        /// step over 0.04 s is 1.25 m/s
        twist_max_speed_m_s: f64 = 0.5, Range::Double(0.0, 100.0), dynamic;
        /// send the finger command as control_msgs/action/GripperCommand
        /// goals to this action (e.g. /gripper_controller/gripper_cmd, a
        /// ros2_control gripper controller's); empty: off
        gripper_action: String = "", Range::Any;
        /// the gap (m) of a fully closed gripper (finger command -1)
        gripper_closed_m: f64 = 0.0, Range::Double(0.0, 1.0);
        /// the gap (m) of a fully open gripper (finger command 1; Fetch's 0.1 m)
        gripper_open_m: f64 = 0.1, Range::Double(0.0, 1.0);
        /// the effort (N) the gripper may use (Fetch's gripper: 35-100 N)
        gripper_max_effort: f64 = 60.0, Range::Double(0.0, 10_000.0);
    }
}

/// The node's declaration.
pub fn spec() -> NodeSpec {
    NodeSpec {
        name: "pqm_node",
        about: "quasi-metric and actor: state + the aimer's target -> action a(s, s') and estimated steps f",
        params: [model_params(), PolicyParams::specs()].concat(),
        topics: vec![&topics::STATE, &topics::TARGET, &topics::ACTION, &topics::PQM_CMD_TWIST, &topics::WEIGHTS, &topics::DIAGNOSTICS],
    }
}

/// The states awaiting their target (the newest per episode, oldest
/// first: a simulator running several lanes interleaves its episodes) and
/// the newest target of each recent episode.
#[derive(Default)]
struct Waiting {
    states: Vec<(State, Instant)>,
    targets: VecDeque<Target>,
}

impl Waiting {
    /// Keeps a target: the newest of its episode.
    fn target(&mut self, t: Target) {
        match self.targets.iter_mut().find(|o| o.episode == t.episode) {
            Some(o) if o.step <= t.step => *o = t,
            Some(_) => {}
            None => {
                if self.targets.len() == RECENT_EPISODES {
                    self.targets.pop_front();
                }
                self.targets.push_back(t);
            }
        }
    }

    /// Keeps a state: the newest of its episode (an idle robot's, episode
    /// 0, has no goal to act on).
    fn state(&mut self, s: State, health: &Health) {
        if s.episode == 0 {
            health.count(Counter::IdleStates, 1);
            return;
        }
        let before = self.states.len();
        self.states.retain(|(o, _)| o.episode != s.episode);
        health.count(Counter::StatesSkipped, (before - self.states.len()) as u64);
        self.states.push((s, Instant::now()));
    }
}

/// What to do with a waiting state.
enum Choice {
    /// Act on it toward this target.
    Act(Target),
    /// Keep waiting for its target.
    Wait,
    /// Give up: its target did not come in time.
    Drop,
}

/// How states are matched with targets (the node's parameters).
struct Matching {
    state_dim: usize,
    /// How long a state waits for the target of its own step.
    wait: Duration,
    /// How many steps older a target may be, after `wait` (or at once
    /// with `latest`).
    max_lag: u32,
    latest: bool,
}

impl Matching {
    fn choose(&self, state: &State, since: Instant, targets: &VecDeque<Target>) -> Choice {
        let fits = |t: &Target, lag: u32| {
            t.episode == state.episode
                && t.step <= state.step
                && state.step - t.step <= lag
                && t.target_state.len() == self.state_dim
                && (state.desired_goal.is_empty() || t.goal == state.desired_goal)
        };
        let waited = since.elapsed() >= self.wait;
        match targets.iter().find(|t| t.episode == state.episode) {
            Some(t) if fits(t, 0) => Choice::Act(t.clone()),
            Some(t) if (self.latest || waited) && fits(t, self.max_lag) => Choice::Act(t.clone()),
            _ if waited => Choice::Drop,
            _ => Choice::Wait,
        }
    }
}

/// The action for `state` toward `t`: the actor's, explored on training
/// states, held still at the goal with `hold_at_goal`.
fn act(node: &RosNode, model: &Model, rng: &mut ChaCha8Rng, state: &State, t: &Target) -> Action {
    let mut a = model.fast().act_toward(&state.observation, &t.target_state);
    if state.explore {
        let how = RandomOrGaussian {
            random_eps: live_f64(node, "random_eps"),
            noise_eps: live_f64(node, "noise_eps"),
        };
        a.explore(&how, rng);
    }
    if !state.explore
        && live_bool(node, "hold_at_goal")
        && at_goal(state, live_f64(node, "goal_tolerance_m"))
    {
        a = pqm_envs::fetch::hold_still(&a);
        node.health.count(Counter::HeldAtGoal, 1);
    }
    let steps = model
        .fast()
        .estimate_action(&state.observation, &t.target_state, &a)[0];
    // The state's stamp: the action answers that state.
    Action {
        header: Header::new(state.header.stamp.clone(), "world"),
        episode: state.episode,
        step: state.step,
        action: a,
        steps_to_go: steps,
        weights_version: model.version,
    }
}

/// Where each action goes: `pqm/action`, then (with their parameters) the
/// twist and gripper commands derived from it.
struct Outputs {
    action: Publisher<Action>,
    twist: Option<TwistOut>,
    gripper: Option<GripperOut>,
}

impl Outputs {
    fn start(node: &mut RosNode, own: &PolicyParams) -> Result<Self> {
        let twist = match own.cmd_twist {
            true => Some(TwistOut::start(
                node,
                own.control_period_s,
                own.twist_max_speed_m_s,
            )?),
            false => None,
        };
        let gripper = match own.gripper_action.as_str() {
            "" => None,
            name => Some(GripperOut::start(
                node,
                name,
                own.gripper_closed_m,
                own.gripper_open_m,
                own.gripper_max_effort,
            )?),
        };
        Ok(Self {
            action: node.publisher::<Action>(&topics::ACTION)?,
            twist,
            gripper,
        })
    }

    /// Publishes the action; the commands after it, so the control loop's
    /// reply goes first.
    fn send(&mut self, node: &RosNode, action: Action) {
        let stamp = action.header.stamp.clone();
        let values = action.action.clone();
        let _ = self.action.publish(action);
        node.health.count(Counter::Actions, 1);
        if let Some(twist) = &mut self.twist {
            twist.set_max_speed(live_f64(node, "twist_max_speed_m_s"));
            twist.publish(&values, &stamp);
        }
        if let Some(gripper) = &mut self.gripper {
            gripper.command(values[3]);
        }
    }
}

/// What one turn of the loop works with: the model, the matching rule, the
/// exploration stream and the outputs.
struct Server {
    model: Model,
    matching: Matching,
    rng: ChaCha8Rng,
    out: Outputs,
}

impl Server {
    /// Acts on every waiting state whose target is there, drops those
    /// whose target did not come; true when some state still waits.
    fn serve_waiting(&mut self, node: &RosNode, w: &mut Waiting) -> bool {
        let health = &node.health;
        let mut waiting = false;
        let mut i = 0;
        while i < w.states.len() {
            let (state, since) = &w.states[i];
            if let Err(e) = check_state(state, self.matching.state_dim) {
                health.warn(Counter::StatesRejected, format_args!("{e}"));
                w.states.remove(i);
                continue;
            }
            match self.matching.choose(state, *since, &w.targets) {
                Choice::Act(t) => {
                    let (state, _) = w.states.remove(i);
                    let action = act(node, &self.model, &mut self.rng, &state, &t);
                    self.out.send(node, action);
                }
                Choice::Wait => {
                    waiting = true;
                    i += 1;
                }
                Choice::Drop => {
                    health.count(Counter::StatesWithoutTarget, 1);
                    w.states.remove(i);
                }
            }
        }
        waiting
    }
}

/// The subscriptions the loop reads.
struct Inputs {
    states: Subscription<State>,
    targets: Subscription<Target>,
    weights: Subscription<WeightsChunk>,
}

impl Inputs {
    /// Takes what arrived: targets, and the states (waiting up to 100 ms
    /// for one when none waits); false when nothing came in time.
    fn take(&self, w: &mut Waiting, health: &Health) -> bool {
        while let Ok(Some((t, _))) = self.targets.take() {
            w.target(t);
        }
        if w.states.is_empty() {
            match take_timeout(&self.states, Duration::from_millis(100)) {
                Some(Ok((s, _))) => w.state(s, health),
                Some(Err(e)) => health.warn(
                    Counter::StatesUndecodable,
                    format_args!("undecodable state: {e:?}"),
                ),
                None => return false,
            }
        }
        // Only the newest state of an episode matters.
        while let Ok(Some((s, _))) = self.states.take() {
            w.state(s, health);
        }
        true
    }

    /// Wakes for the awaited target, or another lane's state (20 ms at most).
    fn wait_for_more(&self, w: &mut Waiting, health: &Health) {
        match take_either(&self.targets, &self.states, Duration::from_millis(20)) {
            Some(Either::First(Ok(t))) => w.target(t),
            Some(Either::Second(Ok(s))) => w.state(s, health),
            Some(Either::First(Err(e)) | Either::Second(Err(e))) => health.warn(
                Counter::SamplesUndecodable,
                format_args!("undecodable sample: {e:?}"),
            ),
            None => {}
        }
    }
}

/// Runs the node until SIGINT/SIGTERM.
pub fn run(node: &mut RosNode) -> Result<()> {
    let p = node.params.clone();
    let model = Model::from_params(&p, None)?;
    let (d, _, _) = model.agent().dims();
    let inputs = Inputs {
        states: node.subscription::<State>(&topics::STATE)?,
        targets: node.subscription::<Target>(&topics::TARGET)?,
        weights: node.subscription::<WeightsChunk>(&topics::WEIGHTS)?,
    };
    let own = PolicyParams::read(&p);
    let mut server = Server {
        matching: Matching {
            state_dim: d,
            wait: Duration::from_secs_f64(own.target_wait_s),
            max_lag: own.max_target_lag_steps,
            latest: own.act_on_latest_target,
        },
        rng: ChaCha8Rng::seed_from_u64(NetParams::read(&p).seed ^ 0xac70),
        out: Outputs::start(node, &own)?,
        model,
    };
    let health = node.health.clone();
    let mut asm = Assembler::default();
    let mut w = Waiting::default();
    tracing::info!(target: "pqm", weights_version = server.model.version, state_dim = d, "serving actions");
    while node.gate(|| {}) {
        apply_weights(&inputs.weights, &mut asm, &mut server.model, &health);
        if !inputs.take(&mut w, &health) {
            continue;
        }
        if server.serve_waiting(node, &mut w) {
            inputs.wait_for_more(&mut w, &health);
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

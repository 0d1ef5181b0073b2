//! Where each step's action comes from and when the step is taken: the
//! simulator's clock (lockstep: wait for the step's action; real time: the
//! latest action, at `rate_hz`) apart from the step logic.

use super::sim::{Episode, Sim};
use super::{ClockMode, PolicySource};
use crate::counters::Counter;
use crate::runtime::take::take_timeout;
use pqm_envs::fetch::ACTION_DIM;
use pqm_msgs::diagnostic_msgs::level;
use pqm_msgs::msg::Action;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use ros2_client::Subscription;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

/// One episode's source of actions.
pub(super) struct ActionSource {
    policy: PolicySource,
    clock: ClockMode,
    timeout: Duration,
    /// Real time: the latest action of this episode and when it came.
    latest: Option<(Vec<f32>, Instant)>,
}

impl ActionSource {
    pub(super) fn new(policy: PolicySource, clock: ClockMode, timeout: Duration) -> Self {
        Self {
            policy,
            clock,
            timeout,
            latest: None,
        }
    }

    /// The action of `ep`'s current step, whose state went out at
    /// `published_at`: random, zero, the step's own (lockstep) or the
    /// latest (real time); zero, holding still, when none came in time.
    pub(super) fn next(
        &mut self,
        sim: &mut Sim,
        ep: &Episode,
        sub: &Subscription<Action>,
        published_at: Instant,
        rng: &mut ChaCha8Rng,
        shutdown: &AtomicBool,
    ) -> Vec<f32> {
        match (self.policy, self.clock) {
            (PolicySource::Random, _) => (0..ACTION_DIM)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect(),
            (PolicySource::Zero, _) => vec![0.0; ACTION_DIM],
            (PolicySource::External, ClockMode::Lockstep) => {
                match wait_action(sub, ep, self.timeout, &sim.health, shutdown) {
                    Some(a) => {
                        sim.record_latency(published_at.elapsed(), ep.step);
                        sim.controlled();
                        a
                    }
                    None => {
                        sim.holding = true;
                        sim.health
                            .status(level::WARN, "holding: no action from pqm_node");
                        vec![0.0; ACTION_DIM]
                    }
                }
            }
            (PolicySource::External, ClockMode::Realtime) => self.latest(sim, ep, sub),
        }
    }

    /// Real time: the latest action of this episode, if recent enough.
    fn latest(&mut self, sim: &mut Sim, ep: &Episode, sub: &Subscription<Action>) -> Vec<f32> {
        while let Ok(Some((a, _))) = sub.take() {
            if let Some(v) = check_action(&a, ep, &sim.health) {
                self.latest = Some((v, Instant::now()));
            }
        }
        match &self.latest {
            Some((a, at)) if at.elapsed() <= self.timeout => {
                sim.controlled();
                a.clone()
            }
            _ => {
                sim.health.count(Counter::HeldZeroSteps, 1);
                if !sim.holding {
                    sim.holding = true;
                    tracing::warn!(target: "pqm", "no action for {:.2} s: holding still (zero action)", self.timeout.as_secs_f64());
                }
                sim.health
                    .status(level::WARN, "holding: no action from pqm_node");
                vec![0.0; ACTION_DIM]
            }
        }
    }
}

impl ActionSource {
    /// Real time, an external policy: until `deadline` (the next tick),
    /// takes the episode's actions as they arrive (the latest is applied
    /// at the tick) and times the one answering the state published at
    /// `published_at`: the serving arm's state-to-action latency, as
    /// lockstep measures it.
    pub(super) fn until_tick(
        &mut self,
        sim: &mut Sim,
        ep: &Episode,
        sub: &Subscription<Action>,
        published_at: Instant,
        deadline: Instant,
    ) {
        if (self.policy, self.clock) != (PolicySource::External, ClockMode::Realtime) {
            return;
        }
        let mut timed = false;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return;
            }
            match take_timeout(sub, left) {
                Some(Ok((a, _))) => {
                    if let Some(v) = check_action(&a, ep, &sim.health) {
                        if !timed && a.step == ep.step {
                            sim.record_latency(published_at.elapsed(), ep.step);
                            timed = true;
                        }
                        self.latest = Some((v, Instant::now()));
                    }
                }
                Some(Err(e)) => sim.health.warn(
                    Counter::ActionsUndecodable,
                    format_args!("undecodable action: {e:?}"),
                ),
                None => return,
            }
        }
    }
}

/// Real time: keeps the step period (counting overruns); lockstep: none.
pub(super) struct Pacer {
    period: Option<Duration>,
    next_tick: Instant,
}

impl Pacer {
    /// A pacer whose first tick is one period from now.
    pub(super) fn start(clock: ClockMode, period: Duration) -> Self {
        Self {
            period: (clock == ClockMode::Realtime).then_some(period),
            next_tick: Instant::now() + period,
        }
    }

    /// When the next tick is due.
    pub(super) fn next_tick(&self) -> Instant {
        self.next_tick
    }

    /// Sleeps until the next tick (real time).
    pub(super) fn wait(&mut self, health: &crate::runtime::node::Health) {
        let Some(period) = self.period else {
            return;
        };
        let now = Instant::now();
        if self.next_tick > now {
            std::thread::sleep(self.next_tick - now);
        } else {
            health.count(Counter::Overruns, 1);
        }
        self.next_tick += period;
    }
}

/// An action for this episode's current step, checked (else `None`, counted).
pub(super) fn check_action(
    a: &Action,
    ep: &Episode,
    health: &crate::runtime::node::Health,
) -> Option<Vec<f32>> {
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
    ep.steps_to_go.set(a.steps_to_go);
    Some(a.action.iter().map(|x| x.clamp(-1.0, 1.0)).collect())
}

/// Lockstep: waits for the action of the current step.
pub(super) fn wait_action(
    sub: &ros2_client::Subscription<Action>,
    ep: &Episode,
    timeout: Duration,
    health: &crate::runtime::node::Health,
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
